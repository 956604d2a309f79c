#include "native.h"

/* libcaer: 8-byte records {u32 data, i32 timestamp us}; rollover at 2^31 us. */
static int libcaer_pass(const Run *run, Out *o, int64_t *st, uint64_t W, uint64_t H)
{
  (void)st;
  Sink s = sink_open(o, W, H);
  for (Py_ssize_t i = 0; i < run->n; i++) {
    const uint8_t *b = payload(run, i);
    int64_t before = s.n, roll = 0, records = run->length[i] / 8;
    int32_t last = 0;
    for (int64_t k = 0; k < records; k++) {
      uint32_t data = le32(b + 8 * k);
      int32_t ts = (int32_t)le32(b + 8 * k + 4);
      if (k > 0 && ts < last) roll++;
      last = ts;
      /* time_base was checked against (records + 1) * 2^31 us: this cannot overflow. */
      int64_t t = (int64_t)run->time_base[i] + ((int64_t)ts + roll * 2147483648LL) * 1000;
      if (emit(&s, (data >> 17) & 0x7FFF, (data >> 2) & 0x7FFF, t, (data >> 1) & 1))
        return 1;
    }
    ((int64_t *)PyArray_DATA(o->counts))[i] = s.n - before;
  }
  sink_store(&s, o);
  return 0;
}

const Codec LIBCAER = {libcaer_pass, eight_byte_guess, NULL, 1};
