#include "native.h"

/* mono: 64-bit words: dt ns bits 0-31, x 32-47, y 48-62, polarity 63. */
static int mono_pass(const Run *run, Out *o, int64_t *st, uint64_t W, uint64_t H)
{
  (void)st;
  Sink s = sink_open(o, W, H);
  for (Py_ssize_t i = 0; i < run->n; i++) {
    const uint8_t *b = payload(run, i);
    int64_t before = s.n, words = run->length[i] / 8;
    for (int64_t k = 0; k < words; k++) {
      uint64_t w = le64(b + 8 * k);
      int64_t t = (int64_t)(run->time_base[i] + (w & 0xFFFFFFFFULL));
      if (emit(&s, (w >> 32) & 0xFFFF, (w >> 48) & 0x7FFF, t, (int)(w >> 63))) return 1;
    }
    ((int64_t *)PyArray_DATA(o->counts))[i] = s.n - before;
  }
  sink_store(&s, o);
  return 0;
}

const Codec MONO = {mono_pass, eight_byte_guess, NULL, 1};
