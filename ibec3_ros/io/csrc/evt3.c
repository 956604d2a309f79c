#include "native.h"

/* evt3: state [y, vector base, vector polarity, time high (12 bits), rollovers, time low,
 * valid time]; all of it runs on across packets. */
static int evt3_pass(const Run *run, Out *o, int64_t *st, uint64_t W, uint64_t H)
{
  uint64_t y = (uint64_t)st[0], base = (uint64_t)st[1], high = (uint64_t)st[3],
           roll = (uint64_t)st[4], low = (uint64_t)st[5];
  int pol = (int)st[2], valid = (int)st[6];
  /* (roll << 24 | 0xFFFFFF) * 1000 must stay an int64. */
  const uint64_t roll_limit = (INT64_LIMIT / 1000) >> 24;
  const int64_t capt = o->capt;
  int64_t *ttd = PyArray_DATA(o->tt);
  uint8_t *ted = PyArray_DATA(o->te);
  Sink s = sink_open(o, W, H);
  int64_t unknown = 0, nt = 0;
  for (Py_ssize_t i = 0; i < run->n; i++) {
    const uint8_t *b = payload(run, i);
    int64_t before = s.n, k = 0, words = run->length[i] / 2;
    if (!valid) {
      /* As the reference decoder: nothing counts before a TIME_LOW that follows a
       * TIME_HIGH within the same packet. */
      int seen_high = 0;
      for (; k < words; k++) {
        uint16_t w = le16(b + 2 * k);
        unsigned code = w >> 12, rest = w & 0xFFF;
        if (code == 8) {
          if (rest < high && high - rest > 10) roll++;
          high = rest;
          seen_high = 1;
        } else if (code == 6) {
          low = rest;
          if (seen_high) {
            valid = 1;
            k++;
            break;
          }
        }
      }
      if (roll > roll_limit) return 2;
    }
    int64_t t = (int64_t)(((roll << 24) | (high << 12) | low) * 1000ULL);
    for (; k < words && valid; k++) {
      uint16_t w = le16(b + 2 * k);
      unsigned code = w >> 12, rest = w & 0xFFF;
      /* The common words first, most frequent first (on real streams, LOW Y X with a
       * HIGH now and then, an if-chain predicts better than the switch's jump table). */
      if (code == 2) {
        if (emit(&s, rest & 0x7FF, y, t, (rest >> 11) & 1)) return 1;
        continue;
      }
      if (code == 0) {
        y = rest & 0x7FF;
        continue;
      }
      if (code == 6) {
        low = rest;
        t = (int64_t)(((roll << 24) | (high << 12) | low) * 1000ULL);
        continue;
      }
      switch (code) {
        case 3:
          base = rest & 0x7FF;
          pol = (rest >> 11) & 1;
          break;
        case 4:
        case 5: {
          int bits = code == 4 ? 12 : 8;
          for (int bit = 0; bit < bits; bit++) {
            if ((rest & (1u << bit)) && emit(&s, base + bit, y, t, pol)) return 1;
          }
          base = base + bits > BASE_LIMIT ? BASE_LIMIT : base + bits;
          break;
        }
        case 8:
          if (rest < high && high - rest > 10) roll++;
          high = rest;
          if (roll > roll_limit) return 2;
          t = (int64_t)(((roll << 24) | (high << 12) | low) * 1000ULL);
          break;
        case 10:
          if (nt >= capt) return 1;
          ttd[nt] = t;
          ted[nt] = rest & 1;
          nt++;
          break;
        case 1: case 9: case 11: case 12: case 13: unknown++; break;
        default: break; /* 7, 14, 15: CONTINUED and OTHERS, ignored as the reference does */
      }
    }
    ((int64_t *)PyArray_DATA(o->counts))[i] = s.n - before;
  }
  sink_store(&s, o);
  o->nt = nt;
  o->unknown = unknown;
  st[0] = (int64_t)y;
  st[1] = (int64_t)base;
  st[2] = pol;
  st[3] = (int64_t)high;
  st[4] = (int64_t)roll;
  st[5] = (int64_t)low;
  st[6] = valid;
  return 0;
}

static void evt3_count(const Run *run, int64_t *cap, int64_t *capt)
{
  for (Py_ssize_t i = 0; i < run->n; i++) {
    const uint8_t *b = payload(run, i);
    for (int64_t k = 0; k + 1 < run->length[i]; k += 2) {
      uint16_t w = le16(b + k);
      switch (w >> 12) {
        case 2: *cap += 1; break;
        case 4: *cap += popcount(w & 0xFFF); break;
        case 5: *cap += popcount(w & 0xFF); break;
        case 10: *capt += 1; break;
      }
    }
  }
}

static void evt3_guess(const Run *run, int64_t *cap, int64_t *capt)
{
  int64_t words = run_words(run, 2);
  *cap = words + 1;
  *capt = words / 16 + 16;
}

/* Raises OverflowError for sensor times beyond int64 ns (the state is left as it was). */
const Codec EVT3 = {evt3_pass, evt3_guess, evt3_count, 7};
