/*
 * What the compiled decoders share (ibec3_ros.io._native): byte readers, the output of a
 * run (Out), a pass's output cursor (Sink, emit), a run of payloads (Run), and an
 * encoding's decoder (Codec). One source file per encoding defines its Codec; native.c
 * holds the CDR parsing, the run driver (decode_run) and the Python module.
 */
#ifndef IBEC3_NATIVE_H
#define IBEC3_NATIVE_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#define PY_ARRAY_UNIQUE_SYMBOL ibec3_native_ARRAY_API
#ifndef IBEC3_NATIVE_MODULE
#define NO_IMPORT_ARRAY
#endif
#include <numpy/arrayobject.h>
#include <stdint.h>
#include <string.h>

#define INT64_LIMIT 9223372036854775807ULL
#define BASE_LIMIT 0xFFFF

static inline uint16_t le16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static inline uint32_t le32(const uint8_t *p)
{
  return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static inline uint64_t le64(const uint8_t *p) { return (uint64_t)le32(p) | ((uint64_t)le32(p + 4) << 32); }

/*
 * Decoded events. Two forms: the codecs' (t int64 ns, polarity bool), and, with batch,
 * what an EventBatch holds (t float64 s after the first event's time t0, polarity +-1),
 * so that nothing passes over the events again after decoding: on this kind of
 * machine, memory traffic, not computation, bounds the decoders.
 */
typedef struct
{
  PyArrayObject *x, *y, *t, *p, *tt, *te, *counts;
  int batch;
  int64_t n, nt, cap, capt, outside, unknown, on, t0, t_min, t_max;
} Out;

/*
 * A pass's output cursor. The hot loops keep it in a local copy (sink_open, written back
 * by sink_store): stores through char-sized pointers may alias anything, so fields of
 * the heap-allocated Out would be reloaded after every event, while a local whose
 * address never escapes the inlined emit() stays in registers.
 */
typedef struct
{
  uint16_t *x, *y;
  int64_t *t;
  double *tf;
  npy_bool *p;
  int8_t *pb;
  int batch;
  uint64_t W, H;
  int64_t cap, n, outside, on, t0, t_min, t_max;
} Sink;

static inline Sink sink_open(const Out *o, uint64_t W, uint64_t H)
{
  Sink s = {PyArray_DATA(o->x), PyArray_DATA(o->y), PyArray_DATA(o->t), PyArray_DATA(o->t),
            PyArray_DATA(o->p), PyArray_DATA(o->p), o->batch, W, H, o->cap, o->n,
            o->outside, o->on, o->t0, o->t_min, o->t_max};
  return s;
}

static inline void sink_store(const Sink *s, Out *o)
{
  o->n = s->n;
  o->outside = s->outside;
  o->on = s->on;
  o->t0 = s->t0;
  o->t_min = s->t_min;
  o->t_max = s->t_max;
}

/* One event, kept if inside the sensor. Returns 1 when the capacity (a guess) is full:
 * the pass then stops, and its caller counts exactly and starts over. */
static inline __attribute__((always_inline)) int emit(Sink *s, uint64_t x, uint64_t y,
                                                      int64_t t, int p)
{
  if (x >= s->W || y >= s->H) {
    s->outside++;
    return 0;
  }
  if (s->n >= s->cap) return 1;
  int64_t k = s->n++;
  s->x[k] = (uint16_t)x;
  s->y[k] = (uint16_t)y;
  if (s->batch) {
    if (k == 0) s->t0 = t;
    s->tf[k] = (double)(int64_t)((uint64_t)t - (uint64_t)s->t0) * 1e-9;
    s->pb[k] = (int8_t)(2 * p - 1);
    s->on += p;
    s->t_min = t < s->t_min ? t : s->t_min;
    s->t_max = t > s->t_max ? t : s->t_max;
  } else {
    s->t[k] = t;
    s->p[k] = (npy_bool)p;
  }
  return 0;
}

/* Payloads of a run of packets: message buffers, with offset and length of each. */
typedef struct
{
  Py_ssize_t n;
  Py_buffer *views;
  const int64_t *offset, *length;
  const uint64_t *time_base;
} Run;

static inline const uint8_t *payload(const Run *r, Py_ssize_t i)
{
  return (const uint8_t *)r->views[i].buf + r->offset[i];
}

static inline int64_t run_words(const Run *r, int size)
{
  int64_t words = 0;
  for (Py_ssize_t i = 0; i < r->n; i++) words += r->length[i] / size;
  return words;
}

static inline int popcount(unsigned v) { return __builtin_popcount(v); }

/*
 * One encoding's decoder: its pass over a run (0 done, 1 capacity too small, 2 time
 * overflow), its capacity guess, the exact count when the guess was too small (NULL when
 * the guess is exact), and the size of its state (int64 words carried across calls).
 */
typedef struct
{
  int (*pass)(const Run *run, Out *o, int64_t *st, uint64_t W, uint64_t H);
  void (*guess)(const Run *run, int64_t *cap, int64_t *capt);
  void (*count)(const Run *run, int64_t *cap, int64_t *capt);
  int state_size;
} Codec;

/* libcaer and mono: one event per 8-byte word, exactly. */
static inline void eight_byte_guess(const Run *run, int64_t *cap, int64_t *capt)
{
  *cap = run_words(run, 8);
  *capt = 0;
}

extern const Codec LIBCAER_CMP, EVT3, LIBCAER, MONO;

#endif
