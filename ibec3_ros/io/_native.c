/*
 * Compiled kernels of ibec3_ros.io: CDR parsing of many event messages in one call and
 * the payload state machines (libcaer_cmp, evt3, libcaer, mono).
 *
 * Semantics are exactly those of the numpy decoders in codecs.py and the parsers in
 * cdr.py (see their docstrings); the property tests hold all three (reference, numpy,
 * native) to the same outputs. Everything here reads untrusted bytes: every read is
 * bounds-checked, arithmetic on event times is unsigned or range-checked, and malformed
 * input gives a status code, never a crash. Byte order is read explicitly (little-
 * endian), so the kernels do not depend on the host's.
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <stdint.h>
#include <string.h>

/* Parse status codes: the index of the reason in cdr.PARSE_REASONS. */
enum { ST_OK = 0, ST_SHORT, ST_ENCAPSULATION, ST_TRUNCATED, ST_STRING, ST_UTF8, ST_TRAILING };

#define INT64_LIMIT 9223372036854775807ULL
#define BASE_LIMIT 0xFFFF

static inline uint16_t le16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static inline uint32_t le32(const uint8_t *p)
{
  return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static inline uint64_t le64(const uint8_t *p) { return (uint64_t)le32(p) | ((uint64_t)le32(p + 4) << 32); }

/* ------------------------------------------------------------------------------- CDR */

typedef struct
{
  const uint8_t *buf;
  Py_ssize_t len;
  Py_ssize_t pos;
  int status;
} Cursor;

static inline void align(Cursor *c, Py_ssize_t size)
{
  Py_ssize_t rel = c->pos - 4;
  c->pos += (size - rel % size) % size;
}

static inline int take(Cursor *c, Py_ssize_t size, const uint8_t **at)
{
  align(c, size);
  if (c->pos + size > c->len) {
    c->status = ST_TRUNCATED;
    return 0;
  }
  *at = c->buf + c->pos;
  c->pos += size;
  return 1;
}

static int take_u32(Cursor *c, uint32_t *v)
{
  const uint8_t *at;
  if (!take(c, 4, &at)) return 0;
  *v = le32(at);
  return 1;
}

static int take_u64(Cursor *c, uint64_t *v)
{
  const uint8_t *at;
  if (!take(c, 8, &at)) return 0;
  *v = le64(at);
  return 1;
}

/* A CDR string: length (with the NUL), bytes. Content must be UTF-8, as cdr.py demands. */
static int take_string(Cursor *c, const uint8_t **start, uint32_t *n)
{
  uint32_t len;
  if (!take_u32(c, &len)) return 0;
  if (len == 0 || (Py_ssize_t)len > c->len - c->pos) {
    c->status = ST_STRING;
    return 0;
  }
  PyObject *text = PyUnicode_DecodeUTF8((const char *)c->buf + c->pos, len - 1, "strict");
  if (text == NULL) {
    PyErr_Clear();
    c->status = ST_UTF8;
    return 0;
  }
  Py_DECREF(text);
  *start = c->buf + c->pos;
  *n = len - 1;
  c->pos += len;
  return 1;
}

static int start_cursor(Cursor *c, const Py_buffer *view)
{
  c->buf = (const uint8_t *)view->buf;
  c->len = view->len;
  c->pos = 4;
  c->status = ST_OK;
  if (c->len < 4) {
    c->status = ST_SHORT;
    return 0;
  }
  if (c->buf[0] != 0 || c->buf[1] != 1) {
    c->status = ST_ENCAPSULATION;
    return 0;
  }
  return 1;
}

static int header(Cursor *c)
{
  uint32_t sec, nsec, n;
  const uint8_t *s;
  return take_u32(c, &sec) && take_u32(c, &nsec) && take_string(c, &s, &n);
}

static const char *ENCODINGS[] = {"libcaer_cmp", "libcaer", "evt3", "mono"};
#define N_ENCODINGS 4

static int encoding_index(const uint8_t *s, uint32_t n)
{
  for (int k = 0; k < N_ENCODINGS; k++) {
    if (strlen(ENCODINGS[k]) == n && memcmp(ENCODINGS[k], s, n) == 0) return k;
  }
  return -1;
}

static PyArrayObject *new_array(Py_ssize_t n, int type)
{
  npy_intp dims[1] = {n};
  return (PyArrayObject *)PyArray_SimpleNew(1, dims, type);
}

/*
 * parse_packets(messages) -> (status, width, height, seq, time_base, encoding, bigendian,
 *                             offset, length)
 * One row per event_camera_msgs/EventPacket message; encoding is the index in
 * ENCODINGS or -1; offset and length locate the payload in the message.
 */
static PyObject *parse_packets(PyObject *self, PyObject *args)
{
  PyObject *seq_obj;
  if (!PyArg_ParseTuple(args, "O", &seq_obj)) return NULL;
  PyObject *items = PySequence_Fast(seq_obj, "messages must be a sequence");
  if (items == NULL) return NULL;
  Py_ssize_t n = PySequence_Fast_GET_SIZE(items);
  PyArrayObject *a[9];
  int types[9] = {NPY_INT8, NPY_INT64, NPY_INT64, NPY_UINT64, NPY_UINT64, NPY_INT8, NPY_BOOL,
                  NPY_INT64, NPY_INT64};
  for (int k = 0; k < 9; k++) {
    a[k] = new_array(n, types[k]);
    if (a[k] == NULL) {
      for (int j = 0; j < k; j++) Py_DECREF(a[j]);
      Py_DECREF(items);
      return NULL;
    }
  }
  int8_t *status = PyArray_DATA(a[0]);
  int64_t *width = PyArray_DATA(a[1]), *height = PyArray_DATA(a[2]);
  uint64_t *seq = PyArray_DATA(a[3]), *time_base = PyArray_DATA(a[4]);
  int8_t *encoding = PyArray_DATA(a[5]);
  npy_bool *bigendian = PyArray_DATA(a[6]);
  int64_t *offset = PyArray_DATA(a[7]), *length = PyArray_DATA(a[8]);
  int failed = 0;
  for (Py_ssize_t i = 0; i < n && !failed; i++) {
    Py_buffer view;
    if (PyObject_GetBuffer(PySequence_Fast_GET_ITEM(items, i), &view, PyBUF_SIMPLE) < 0) {
      failed = 1;
      break;
    }
    Cursor c;
    uint32_t h = 0, w = 0, name_len = 0, payload = 0;
    uint64_t s = 0, base = 0;
    const uint8_t *name = NULL, *flag = NULL;
    width[i] = height[i] = offset[i] = length[i] = 0;
    seq[i] = time_base[i] = 0;
    encoding[i] = -1;
    bigendian[i] = 0;
    if (start_cursor(&c, &view) && header(&c) && take_u32(&c, &h) && take_u32(&c, &w) &&
        take_u64(&c, &s) && take_u64(&c, &base) && take_string(&c, &name, &name_len) &&
        take(&c, 1, &flag) && take_u32(&c, &payload)) {
      if ((Py_ssize_t)payload > c.len - c.pos) {
        c.status = ST_TRUNCATED;
      } else if (c.len - (c.pos + (Py_ssize_t)payload) > 3) {
        c.status = ST_TRAILING;
      } else {
        width[i] = w;
        height[i] = h;
        seq[i] = s;
        time_base[i] = base;
        encoding[i] = (int8_t)encoding_index(name, name_len);
        bigendian[i] = *flag != 0;
        offset[i] = c.pos;
        length[i] = payload;
      }
    }
    status[i] = (int8_t)c.status;
    PyBuffer_Release(&view);
  }
  Py_DECREF(items);
  if (failed) {
    for (int k = 0; k < 9; k++) Py_DECREF(a[k]);
    return NULL;
  }
  PyObject *out = PyTuple_New(9);
  for (int k = 0; k < 9; k++) PyTuple_SET_ITEM(out, k, (PyObject *)a[k]);
  return out;
}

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

static int open_out(Out *o, int64_t cap, int64_t capt, Py_ssize_t packets, int batch)
{
  memset(o, 0, sizeof(*o));
  o->batch = batch;
  o->x = new_array(cap, NPY_UINT16);
  o->y = new_array(cap, NPY_UINT16);
  o->t = new_array(cap, batch ? NPY_FLOAT64 : NPY_INT64);
  o->p = new_array(cap, batch ? NPY_INT8 : NPY_BOOL);
  o->tt = new_array(capt, NPY_INT64);
  o->te = new_array(capt, NPY_UINT8);
  o->counts = new_array(packets, NPY_INT64);
  o->cap = cap;
  o->capt = capt;
  o->t_min = INT64_MAX;
  o->t_max = INT64_MIN;
  return o->x && o->y && o->t && o->p && o->tt && o->te && o->counts;
}

static void drop_out(Out *o)
{
  Py_XDECREF(o->x);
  Py_XDECREF(o->y);
  Py_XDECREF(o->t);
  Py_XDECREF(o->p);
  Py_XDECREF(o->tt);
  Py_XDECREF(o->te);
  Py_XDECREF(o->counts);
  memset(o, 0, sizeof(*o));
}

/* (x, y, t, p, trigger_t, trigger_edge, packet_counts, n, n_triggers, outside, unknown,
 *  t0, on, t_min, t_max) */
static PyObject *finish_out(Out *o)
{
  return Py_BuildValue("(NNNNNNNLLLLLLLL)", o->x, o->y, o->t, o->p, o->tt, o->te, o->counts,
                       (long long)o->n, (long long)o->nt, (long long)o->outside,
                       (long long)o->unknown, (long long)o->t0, (long long)o->on,
                       (long long)o->t_min, (long long)o->t_max);
}

/* The hot loops keep the output cursor and pointers in locals (declared by SINK, written
 * back by SINK_STORE): stores through char-sized pointers may alias anything, so struct
 * fields would be reloaded after every event. EMIT stops the pass (goto full) when the
 * capacity, a guess, is too small; the caller then counts exactly and starts over. */
#define SINK(o)                                                                             \
  uint16_t *xd = PyArray_DATA((o)->x), *yd = PyArray_DATA((o)->y);                          \
  int64_t *td = PyArray_DATA((o)->t);                                                       \
  double *tf = PyArray_DATA((o)->t);                                                        \
  npy_bool *pd = PyArray_DATA((o)->p);                                                      \
  int8_t *pb = PyArray_DATA((o)->p);                                                        \
  const int batch = (o)->batch;                                                             \
  const int64_t cap = (o)->cap;                                                             \
  int64_t n_out = (o)->n, n_outside = (o)->outside, n_on = (o)->on, t0 = (o)->t0;          \
  int64_t t_min = (o)->t_min, t_max = (o)->t_max
#define SINK_STORE(o)                                                                       \
  do {                                                                                      \
    (o)->n = n_out;                                                                         \
    (o)->outside = n_outside;                                                               \
    (o)->on = n_on;                                                                         \
    (o)->t0 = t0;                                                                           \
    (o)->t_min = t_min;                                                                     \
    (o)->t_max = t_max;                                                                     \
  } while (0)
#define EMIT(X, Y, T, P)                                                                    \
  do {                                                                                      \
    uint64_t ex_ = (X), ey_ = (Y);                                                          \
    int64_t et_ = (T);                                                                      \
    int ep_ = (P);                                                                          \
    if (ex_ < W && ey_ < H) {                                                               \
      if (n_out >= cap) goto full;                                                          \
      xd[n_out] = (uint16_t)ex_;                                                            \
      yd[n_out] = (uint16_t)ey_;                                                            \
      if (batch) {                                                                          \
        if (n_out == 0) t0 = et_;                                                           \
        tf[n_out] = (double)(int64_t)((uint64_t)et_ - (uint64_t)t0) * 1e-9;                 \
        pb[n_out] = (int8_t)(2 * ep_ - 1);                                                  \
        n_on += ep_;                                                                        \
        t_min = et_ < t_min ? et_ : t_min;                                                  \
        t_max = et_ > t_max ? et_ : t_max;                                                  \
      } else {                                                                              \
        td[n_out] = et_;                                                                    \
        pd[n_out] = (npy_bool)ep_;                                                          \
      }                                                                                     \
      n_out++;                                                                              \
    } else {                                                                                \
      n_outside++;                                                                          \
    }                                                                                       \
  } while (0)

/* One dvs_msgs/EventArray: validates and returns the event count and where they start. */
static int dvs_layout(Cursor *c, uint32_t *w, uint32_t *h, uint32_t *n, Py_ssize_t *start)
{
  if (!(header(c) && take_u32(c, h) && take_u32(c, w) && take_u32(c, n))) return 0;
  *start = c->pos;
  uint64_t count = *n;
  uint64_t need = count == 0 ? 0 : (count == 1 ? 13 : 14 + 16 * (count - 2) + 15);
  if (need > (uint64_t)(c->len - *start)) {
    c->status = ST_TRUNCATED;
    return 0;
  }
  if ((uint64_t)(c->len - *start) - need > 3) {
    c->status = ST_TRAILING;
    return 0;
  }
  return 1;
}

/*
 * parse_dvs(messages, width, height, batch) -> (status, width, height, counts, x, y, t, p,
 *   n, outside, t0, on, t_min, t_max)
 * The events of all good messages, concatenated, those outside width x height dropped;
 * counts says how many each message kept. t and p as in the payload decoders (Out).
 */
static int dvs_pass(Py_buffer *views, const Py_ssize_t *starts, int64_t *counts, Py_ssize_t n,
                    Out *o, uint64_t W, uint64_t H)
{
  SINK(o);
  for (Py_ssize_t i = 0; i < n; i++) {
    const uint8_t *b = (const uint8_t *)views[i].buf + starts[i];
    int64_t before = n_out, m = counts[i];
    for (int64_t e = 0; e < m; e++) {
      /* The first event starts 4-aligned (pol at 12); later ones at 2 mod 4, 16 apart,
       * with 2 bytes of padding before their time stamp. */
      const uint8_t *ev = e == 0 ? b : b + 14 + 16 * (e - 1);
      int shift = e == 0 ? 0 : 2;
      int64_t t = (int64_t)(int32_t)le32(ev + 4 + shift) * 1000000000LL +
                  (int64_t)le32(ev + 8 + shift);
      EMIT(le16(ev), le16(ev + 2), t, ev[12 + shift] != 0);
    }
    counts[i] = n_out - before;
  }
  SINK_STORE(o);
  return 0;
full:
  return 1;
}

static PyObject *parse_dvs(PyObject *self, PyObject *args)
{
  PyObject *seq_obj;
  Py_ssize_t width, height;
  int batch;
  if (!PyArg_ParseTuple(args, "Onnp", &seq_obj, &width, &height, &batch)) return NULL;
  uint64_t W = width < 0 ? 0 : (uint64_t)width, H = height < 0 ? 0 : (uint64_t)height;
  PyObject *items = PySequence_Fast(seq_obj, "messages must be a sequence");
  if (items == NULL) return NULL;
  Py_ssize_t n = PySequence_Fast_GET_SIZE(items);
  PyArrayObject *st = new_array(n, NPY_INT8), *wa = new_array(n, NPY_INT64),
                *ha = new_array(n, NPY_INT64), *ca = new_array(n, NPY_INT64);
  Py_buffer *views = PyMem_Calloc(n > 0 ? n : 1, sizeof(Py_buffer));
  Py_ssize_t *starts = PyMem_Calloc(n > 0 ? n : 1, sizeof(Py_ssize_t));
  Py_ssize_t got = 0;
  int failed = st == NULL || wa == NULL || ha == NULL || ca == NULL || views == NULL ||
               starts == NULL;
  int64_t total = 0;
  for (Py_ssize_t i = 0; i < n && !failed; i++, got++) {
    if (PyObject_GetBuffer(PySequence_Fast_GET_ITEM(items, i), &views[i], PyBUF_SIMPLE) < 0) {
      failed = 1;
      break;
    }
    Cursor c;
    uint32_t w = 0, h = 0, count = 0;
    int8_t *status = PyArray_DATA(st);
    int64_t *widths = PyArray_DATA(wa), *heights = PyArray_DATA(ha), *counts = PyArray_DATA(ca);
    widths[i] = heights[i] = counts[i] = 0;
    if (start_cursor(&c, &views[i]) && dvs_layout(&c, &w, &h, &count, &starts[i])) {
      widths[i] = w;
      heights[i] = h;
      counts[i] = count;
      total += count;
    }
    status[i] = (int8_t)c.status;
  }
  Out o;
  memset(&o, 0, sizeof(o));
  if (!failed) {
    failed = !open_out(&o, total, 0, 0, batch) ||
             dvs_pass(views, starts, PyArray_DATA(ca), n, &o, W, H) != 0;
  }
  for (Py_ssize_t i = 0; i < got; i++) PyBuffer_Release(&views[i]);
  PyMem_Free(views);
  PyMem_Free(starts);
  Py_DECREF(items);
  if (failed) {
    Py_XDECREF(st);
    Py_XDECREF(wa);
    Py_XDECREF(ha);
    Py_XDECREF(ca);
    drop_out(&o);
    return NULL;
  }
  Py_DECREF(o.tt);
  Py_DECREF(o.te);
  Py_DECREF(o.counts);
  return Py_BuildValue("(NNNNNNNNLLLLLL)", st, wa, ha, ca, o.x, o.y, o.t, o.p, (long long)o.n,
                       (long long)o.outside, (long long)o.t0, (long long)o.on,
                       (long long)o.t_min, (long long)o.t_max);
}

/* ----------------------------------------------------------------------- payloads */

/* Payloads of a run of packets: message buffers, with offset and length of each. */
typedef struct
{
  Py_ssize_t n;
  Py_buffer *views;
  const int64_t *offset, *length;
  const uint64_t *time_base;
} Run;

static void release_run(Run *r, Py_ssize_t got)
{
  for (Py_ssize_t i = 0; i < got; i++) PyBuffer_Release(&r->views[i]);
  PyMem_Free(r->views);
}

/* Checks the arrays and takes a buffer of each message; 0 (exception set) on failure. */
static int open_run(Run *r, PyObject *messages, PyArrayObject *index, PyArrayObject *offset,
                    PyArrayObject *length, PyArrayObject *time_base)
{
  r->n = PyArray_SIZE(index);
  if (PyArray_SIZE(offset) != r->n || PyArray_SIZE(length) != r->n ||
      PyArray_SIZE(time_base) != r->n) {
    PyErr_SetString(PyExc_ValueError, "index, offset, length and time_base differ in size");
    return 0;
  }
  r->views = PyMem_Calloc(r->n > 0 ? r->n : 1, sizeof(Py_buffer));
  if (r->views == NULL) {
    PyErr_NoMemory();
    return 0;
  }
  const int64_t *idx = PyArray_DATA(index);
  r->offset = PyArray_DATA(offset);
  r->length = PyArray_DATA(length);
  r->time_base = PyArray_DATA(time_base);
  Py_ssize_t total = PySequence_Length(messages);
  for (Py_ssize_t i = 0; i < r->n; i++) {
    if (idx[i] < 0 || idx[i] >= total) {
      PyErr_SetString(PyExc_IndexError, "message index out of range");
      release_run(r, i);
      return 0;
    }
    PyObject *item = PySequence_GetItem(messages, idx[i]);
    if (item == NULL || PyObject_GetBuffer(item, &r->views[i], PyBUF_SIMPLE) < 0) {
      Py_XDECREF(item);
      release_run(r, i);
      return 0;
    }
    Py_DECREF(item);
    if (r->offset[i] < 0 || r->length[i] < 0 || r->offset[i] + r->length[i] > r->views[i].len) {
      PyErr_SetString(PyExc_ValueError, "payload outside its message");
      release_run(r, i + 1);
      return 0;
    }
  }
  return 1;
}

static inline const uint8_t *payload(const Run *r, Py_ssize_t i)
{
  return (const uint8_t *)r->views[i].buf + r->offset[i];
}

static int64_t run_words(const Run *r, int size)
{
  int64_t words = 0;
  for (Py_ssize_t i = 0; i < r->n; i++) words += r->length[i] / size;
  return words;
}

static inline int popcount(unsigned v) { return __builtin_popcount(v); }

#define RUN_ARGS "OO!O!O!O!O!nnp"
#define PARSE_RUN(state, size)                                                              \
  PyObject *messages;                                                                       \
  PyArrayObject *index, *offset, *length, *time_base, *state;                               \
  Py_ssize_t width, height;                                                                 \
  int batch;                                                                                \
  if (!PyArg_ParseTuple(args, RUN_ARGS, &messages, &PyArray_Type, &index, &PyArray_Type,     \
                        &offset, &PyArray_Type, &length, &PyArray_Type, &time_base,          \
                        &PyArray_Type, &state, &width, &height, &batch))                    \
    return NULL;                                                                            \
  if (PyArray_TYPE(index) != NPY_INT64 || PyArray_TYPE(offset) != NPY_INT64 ||              \
      PyArray_TYPE(length) != NPY_INT64 || PyArray_TYPE(time_base) != NPY_UINT64 ||         \
      PyArray_TYPE(state) != NPY_INT64 || !PyArray_ISCARRAY(index) ||                       \
      !PyArray_ISCARRAY(offset) || !PyArray_ISCARRAY(length) ||                             \
      !PyArray_ISCARRAY(time_base) || !PyArray_ISCARRAY(state) || PyArray_SIZE(state) < size) { \
    PyErr_SetString(PyExc_TypeError, "contiguous int64 index, offset, length, state and "  \
                                     "uint64 time_base arrays expected");                  \
    return NULL;                                                                            \
  }                                                                                         \
  Run run;                                                                                  \
  if (!open_run(&run, messages, index, offset, length, time_base)) return NULL;             \
  int64_t *st = PyArray_DATA(state);                                                        \
  uint64_t W = width < 0 ? 0 : (uint64_t)width, H = height < 0 ? 0 : (uint64_t)height;     \
  int64_t saved[8] = {0};                                                                   \
  memcpy(saved, st, sizeof(int64_t) * (size));

/* Runs a pass with a capacity guess; if too small, restores the state and runs again with
 * the exact count. A pass returns 0 (done), 1 (capacity too small) or 2 (time overflow). */
#define DECODE_WITH_RETRY(pass, guess, guess_t, count_call, size)                           \
  Out o;                                                                                    \
  int result = open_out(&o, (guess), (guess_t), run.n, batch) ? pass(&run, &o, st, W, H) : -1; \
  if (result == 1) {                                                                        \
    int64_t cap = 0, capt = 0;                                                              \
    count_call;                                                                             \
    drop_out(&o);                                                                           \
    memcpy(st, saved, sizeof(int64_t) * (size));                                            \
    result = open_out(&o, cap, capt, run.n, batch) ? pass(&run, &o, st, W, H) : -1;         \
  }                                                                                         \
  release_run(&run, run.n);                                                                 \
  if (result != 0) {                                                                        \
    drop_out(&o);                                                                           \
    memcpy(st, saved, sizeof(int64_t) * (size));                                            \
    if (result == 2)                                                                        \
      PyErr_SetString(PyExc_OverflowError, "evt3: sensor time beyond int64 nanoseconds");   \
    else if (result == 1)                                                                   \
      PyErr_SetString(PyExc_RuntimeError, "decoder capacity: internal error");             \
    return NULL;                                                                            \
  }                                                                                         \
  return finish_out(&o);

/* libcaer_cmp: state [x, vector base, vector polarity]; time restarts per packet. */
static int libcaer_cmp_pass(const Run *run, Out *o, int64_t *st, uint64_t W, uint64_t H)
{
  uint64_t x = (uint64_t)st[0], base = (uint64_t)st[1];
  int pol = (int)st[2];
  SINK(o);
  int64_t unknown = 0;
  for (Py_ssize_t i = 0; i < run->n; i++) {
    const uint8_t *b = payload(run, i);
    int64_t before = n_out, words = run->length[i] / 2;
    uint64_t high = 0, low = 0, tb = run->time_base[i];
    int64_t t = (int64_t)tb;
    for (int64_t k = 0; k < words; k++) {
      uint16_t w = le16(b + 2 * k);
      unsigned code = w >> 12, rest = w & 0xFFF;
      /* Real streams: TIME_LOW ADDR_X ADDR_Y per event, most often (see evt3_pass). */
      if (code == 3) {
        EMIT(x, rest & 0x7FF, t, (rest >> 11) & 1);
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
            if (rest & (1u << bit)) EMIT(x, base + bit, t, pol);
          }
          base = base + 8 > BASE_LIMIT ? BASE_LIMIT : base + 8;
          break;
        default: unknown++;
      }
    }
    ((int64_t *)PyArray_DATA(o->counts))[i] = n_out - before;
  }
  SINK_STORE(o);
  o->unknown = unknown;
  st[0] = (int64_t)x;
  st[1] = (int64_t)base;
  st[2] = pol;
  return 0;
full:
  return 1;
}

static void libcaer_cmp_count(const Run *run, int64_t *cap)
{
  for (Py_ssize_t i = 0; i < run->n; i++) {
    const uint8_t *b = payload(run, i);
    for (int64_t k = 0; k + 1 < run->length[i]; k += 2) {
      uint16_t w = le16(b + k);
      unsigned code = w >> 12;
      *cap += code == 3 ? 1 : (code == 5 ? popcount(w & 0xFF) : 0);
    }
  }
}

/* decode_libcaer_cmp(messages, index, offset, length, time_base, state, width, height,
 * batch): the payloads of one run (see _codecs.py for the meaning of everything). */
static PyObject *decode_libcaer_cmp(PyObject *self, PyObject *args)
{
  PARSE_RUN(state, 3)
  /* Without vector words, at most one event per word. */
  DECODE_WITH_RETRY(libcaer_cmp_pass, run_words(&run, 2) + 1, 0,
                    libcaer_cmp_count(&run, &cap), 3)
}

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
  SINK(o);
  int64_t unknown = 0, nt = 0;
  for (Py_ssize_t i = 0; i < run->n; i++) {
    const uint8_t *b = payload(run, i);
    int64_t before = n_out, k = 0, words = run->length[i] / 2;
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
        EMIT(rest & 0x7FF, y, t, (rest >> 11) & 1);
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
            if (rest & (1u << bit)) EMIT(base + bit, y, t, pol);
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
          if (nt >= capt) goto full;
          ttd[nt] = t;
          ted[nt] = rest & 1;
          nt++;
          break;
        case 1: case 9: case 11: case 12: case 13: unknown++; break;
        default: break; /* 7, 14, 15: CONTINUED and OTHERS, ignored as the reference does */
      }
    }
    ((int64_t *)PyArray_DATA(o->counts))[i] = n_out - before;
  }
  SINK_STORE(o);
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
full:
  return 1;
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

/* decode_evt3(messages, index, offset, length, time_base, state, width, height, batch).
 * Raises OverflowError for sensor times beyond int64 ns (the state is left as it was). */
static PyObject *decode_evt3(PyObject *self, PyObject *args)
{
  PARSE_RUN(state, 7)
  int64_t words = run_words(&run, 2);
  DECODE_WITH_RETRY(evt3_pass, words + 1, words / 16 + 16, evt3_count(&run, &cap, &capt), 7)
}

/* libcaer: 8-byte records {u32 data, i32 timestamp us}; rollover at 2^31 us. */
static int libcaer_pass(const Run *run, Out *o, int64_t *st, uint64_t W, uint64_t H)
{
  SINK(o);
  for (Py_ssize_t i = 0; i < run->n; i++) {
    const uint8_t *b = payload(run, i);
    int64_t before = n_out, roll = 0, records = run->length[i] / 8;
    int32_t last = 0;
    for (int64_t k = 0; k < records; k++) {
      uint32_t data = le32(b + 8 * k);
      int32_t ts = (int32_t)le32(b + 8 * k + 4);
      if (k > 0 && ts < last) roll++;
      last = ts;
      /* time_base was checked against (records + 1) * 2^31 us: this cannot overflow. */
      int64_t t = (int64_t)run->time_base[i] + ((int64_t)ts + roll * 2147483648LL) * 1000;
      EMIT((data >> 17) & 0x7FFF, (data >> 2) & 0x7FFF, t, (data >> 1) & 1);
    }
    ((int64_t *)PyArray_DATA(o->counts))[i] = n_out - before;
  }
  SINK_STORE(o);
  return 0;
full:
  return 1;
}

static PyObject *decode_libcaer(PyObject *self, PyObject *args)
{
  PARSE_RUN(state, 1)
  DECODE_WITH_RETRY(libcaer_pass, run_words(&run, 8), 0, (void)0, 1)
}

/* mono: 64-bit words: dt ns bits 0-31, x 32-47, y 48-62, polarity 63. */
static int mono_pass(const Run *run, Out *o, int64_t *st, uint64_t W, uint64_t H)
{
  SINK(o);
  for (Py_ssize_t i = 0; i < run->n; i++) {
    const uint8_t *b = payload(run, i);
    int64_t before = n_out, words = run->length[i] / 8;
    for (int64_t k = 0; k < words; k++) {
      uint64_t w = le64(b + 8 * k);
      int64_t t = (int64_t)(run->time_base[i] + (w & 0xFFFFFFFFULL));
      EMIT((w >> 32) & 0xFFFF, (w >> 48) & 0x7FFF, t, (int)(w >> 63));
    }
    ((int64_t *)PyArray_DATA(o->counts))[i] = n_out - before;
  }
  SINK_STORE(o);
  return 0;
full:
  return 1;
}

static PyObject *decode_mono(PyObject *self, PyObject *args)
{
  PARSE_RUN(state, 1)
  DECODE_WITH_RETRY(mono_pass, run_words(&run, 8), 0, (void)0, 1)
}

static PyMethodDef METHODS[] = {
  {"parse_packets", parse_packets, METH_VARARGS, "Parse many EventPacket messages."},
  {"parse_dvs", parse_dvs, METH_VARARGS, "Parse many dvs_msgs/EventArray messages."},
  {"decode_libcaer_cmp", decode_libcaer_cmp, METH_VARARGS, "Decode libcaer_cmp payloads."},
  {"decode_evt3", decode_evt3, METH_VARARGS, "Decode evt3 payloads."},
  {"decode_libcaer", decode_libcaer, METH_VARARGS, "Decode libcaer payloads."},
  {"decode_mono", decode_mono, METH_VARARGS, "Decode mono payloads."},
  {NULL, NULL, 0, NULL}};

static struct PyModuleDef MODULE = {PyModuleDef_HEAD_INIT, "_native",
                                    "Compiled kernels of ibec3_ros.io (see _native.c).", -1,
                                    METHODS};

PyMODINIT_FUNC PyInit__native(void)
{
  import_array();
  return PyModule_Create(&MODULE);
}
