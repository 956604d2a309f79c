#include "native.h"

/* libcaer_cmp: state [x, vector base, vector polarity]; time restarts per packet. */
static int libcaer_cmp_pass(const Run *run, Out *o, int64_t *st, uint64_t W, uint64_t H)
{
  uint64_t x = (uint64_t)st[0], base = (uint64_t)st[1];
  int pol = (int)st[2];
  Sink s = sink_open(o, W, H);
  int64_t unknown = 0;
  for (Py_ssize_t i = 0; i < run->n; i++) {
    const uint8_t *b = payload(run, i);
    int64_t before = s.n, words = run->length[i] / 2;
    uint64_t high = 0, low = 0, tb = run->time_base[i];
    int64_t t = (int64_t)tb;
    for (int64_t k = 0; k < words; k++) {
      uint16_t w = le16(b + 2 * k);
      unsigned code = w >> 12, rest = w & 0xFFF;
      /* Real streams: TIME_LOW ADDR_X ADDR_Y per event, most often (see evt3_pass). */
      if (code == 3) {
        if (emit(&s, x, rest & 0x7FF, t, (rest >> 11) & 1)) return 1;
        continue;
      }
      if (code == 2) {
        x = rest & 0x7FF;
        continue;
      }
      if (code == 1) {
        low = rest;
        t = (int64_t)(tb + ((high << 12) | low) * 1000ULL);
        continue;
      }
      switch (code) {
        case 0:
          high = rest;
          t = (int64_t)(tb + ((high << 12) | low) * 1000ULL);
          break;
        case 4:
          base = rest & 0x7FF;
          pol = (rest >> 11) & 1;
          break;
        case 5:
          for (int bit = 0; bit < 8; bit++) {
            if ((rest & (1u << bit)) && emit(&s, x, base + bit, t, pol)) return 1;
          }
          base = base + 8 > BASE_LIMIT ? BASE_LIMIT : base + 8;
          break;
        default: unknown++;
      }
    }
    ((int64_t *)PyArray_DATA(o->counts))[i] = s.n - before;
  }
  sink_store(&s, o);
  o->unknown = unknown;
  st[0] = (int64_t)x;
  st[1] = (int64_t)base;
  st[2] = pol;
  return 0;
}

/* Without vector words, at most one event per word. */
static void libcaer_cmp_guess(const Run *run, int64_t *cap, int64_t *capt)
{
  *cap = run_words(run, 2) + 1;
  *capt = 0;
}

static void libcaer_cmp_count(const Run *run, int64_t *cap, int64_t *capt)
{
  (void)capt;
  for (Py_ssize_t i = 0; i < run->n; i++) {
    const uint8_t *b = payload(run, i);
    for (int64_t k = 0; k + 1 < run->length[i]; k += 2) {
      uint16_t w = le16(b + k);
      unsigned code = w >> 12;
      *cap += code == 3 ? 1 : (code == 5 ? popcount(w & 0xFF) : 0);
    }
  }
}

const Codec LIBCAER_CMP = {libcaer_cmp_pass, libcaer_cmp_guess, libcaer_cmp_count, 3};
