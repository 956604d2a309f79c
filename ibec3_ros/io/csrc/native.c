/*
 * Compiled kernels of ibec3_ros.io: CDR parsing of many event messages in one call and
 * the payload state machines (libcaer_cmp, evt3, libcaer, mono).
 *
 * Semantics are exactly those of the numpy decoders in codecs/ and the parsers in
 * cdr.py (see their docstrings); the property tests hold all three (reference, numpy,
 * native) to the same outputs. Everything here reads untrusted bytes: every read is
 * bounds-checked, arithmetic on event times is unsigned or range-checked, and malformed
 * input gives a status code, never a crash. Byte order is read explicitly (little-
 * endian), so the kernels do not depend on the host's.
 */

#define IBEC3_NATIVE_MODULE
#include "native.h"

/* Parse status codes: the index of the reason in cdr.PARSE_REASONS. */
enum { ST_OK = 0, ST_SHORT, ST_ENCAPSULATION, ST_TRUNCATED, ST_STRING, ST_UTF8, ST_TRAILING };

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

/* What a payload decoder returns: named fields (ibec3_ros.io._native.DecodedRun). */
static PyStructSequence_Field DECODED_RUN_FIELDS[] = {
  {"x", "uint16 columns (the first n are events)"},
  {"y", "uint16 rows"},
  {"t", "int64 ns, or with batch float64 s after t0"},
  {"p", "bool polarity, or with batch int8 +-1"},
  {"trigger_t", "int64 ns of the trigger events (the first n_triggers)"},
  {"trigger_edge", "uint8 edge of each trigger"},
  {"packet_counts", "int64 events kept per packet"},
  {"n", "events"},
  {"n_triggers", "trigger events"},
  {"outside", "events outside the sensor, dropped"},
  {"unknown", "words of unknown type"},
  {"t0", "with batch: time of the first event, ns"},
  {"on", "with batch: ON events"},
  {"t_min", "with batch: earliest event time, ns"},
  {"t_max", "with batch: latest event time, ns"},
  {NULL, NULL}};
static PyStructSequence_Desc DECODED_RUN_DESC = {
  "ibec3_ros.io._native.DecodedRun", "Events of a run of payloads.", DECODED_RUN_FIELDS, 15};
static PyTypeObject *DecodedRunType = NULL;

static PyObject *finish_out(Out *o)
{
  PyObject *r = PyStructSequence_New(DecodedRunType);
  if (r == NULL) {
    drop_out(o);
    return NULL;
  }
  PyObject *arrays[7] = {(PyObject *)o->x, (PyObject *)o->y, (PyObject *)o->t,
                         (PyObject *)o->p, (PyObject *)o->tt, (PyObject *)o->te,
                         (PyObject *)o->counts};
  for (int k = 0; k < 7; k++) PyStructSequence_SET_ITEM(r, k, arrays[k]);  /* steals */
  int64_t numbers[8] = {o->n, o->nt, o->outside, o->unknown, o->t0, o->on, o->t_min,
                        o->t_max};
  for (int k = 0; k < 8; k++) {
    PyObject *v = PyLong_FromLongLong((long long)numbers[k]);
    if (v == NULL) {
      Py_DECREF(r);
      return NULL;
    }
    PyStructSequence_SET_ITEM(r, 7 + k, v);
  }
  memset(o, 0, sizeof(*o));
  return r;
}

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
 * parse_dvs(messages, width, height, batch) -> (status, width, height, counts, DecodedRun)
 * The events of all good messages, concatenated, those outside width x height dropped;
 * counts says how many each message kept. t and p as in the payload decoders (Out).
 */
static int dvs_pass(Py_buffer *views, const Py_ssize_t *starts, int64_t *counts, Py_ssize_t n,
                    Out *o, uint64_t W, uint64_t H)
{
  Sink s = sink_open(o, W, H);
  for (Py_ssize_t i = 0; i < n; i++) {
    const uint8_t *b = (const uint8_t *)views[i].buf + starts[i];
    int64_t before = s.n, m = counts[i];
    for (int64_t e = 0; e < m; e++) {
      /* The first event starts 4-aligned (pol at 12); later ones at 2 mod 4, 16 apart,
       * with 2 bytes of padding before their time stamp. */
      const uint8_t *ev = e == 0 ? b : b + 14 + 16 * (e - 1);
      int shift = e == 0 ? 0 : 2;
      int64_t t = (int64_t)(int32_t)le32(ev + 4 + shift) * 1000000000LL +
                  (int64_t)le32(ev + 8 + shift);
      if (emit(&s, le16(ev), le16(ev + 2), t, ev[12 + shift] != 0)) return 1;
    }
    counts[i] = s.n - before;
  }
  sink_store(&s, o);
  return 0;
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
    failed = !open_out(&o, total, 0, 0, batch);
    if (!failed) {
      int pass_result;
      /* The pass touches only buffers held above: another thread (a bag reader) runs. */
      Py_BEGIN_ALLOW_THREADS
      pass_result = dvs_pass(views, starts, PyArray_DATA(ca), n, &o, W, H);
      Py_END_ALLOW_THREADS
      failed = pass_result != 0;
    }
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
  PyObject *events = finish_out(&o);
  if (events == NULL) {
    Py_DECREF(st);
    Py_DECREF(wa);
    Py_DECREF(ha);
    Py_DECREF(ca);
    return NULL;
  }
  return Py_BuildValue("(NNNNN)", st, wa, ha, ca, events);
}

/* ----------------------------------------------------------------------- payloads */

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

/* A codec's pass over buffers and arrays already held, without the GIL (no Python API in
 * a pass), so that a thread reading the next messages runs meanwhile. */
static int unlocked_pass(const Codec *codec, const Run *run, Out *o, int64_t *st, uint64_t W,
                         uint64_t H)
{
  int result;
  Py_BEGIN_ALLOW_THREADS
  result = codec->pass(run, o, st, W, H);
  Py_END_ALLOW_THREADS
  return result;
}

/*
 * decode_<encoding>(messages, index, offset, length, time_base, state, width, height,
 * batch) -> DecodedRun: the payloads of one run (see codecs/ for the meaning of
 * everything). Runs the pass on the capacity guess; if it is too small, restores the
 * state and runs again with the exact count. On failure the state is left as it was.
 */
static PyObject *decode_run(const Codec *codec, PyObject *args)
{
  PyObject *messages;
  PyArrayObject *index, *offset, *length, *time_base, *state;
  Py_ssize_t width, height;
  int batch;
  if (!PyArg_ParseTuple(args, "OO!O!O!O!O!nnp", &messages, &PyArray_Type, &index,
                        &PyArray_Type, &offset, &PyArray_Type, &length, &PyArray_Type,
                        &time_base, &PyArray_Type, &state, &width, &height, &batch))
    return NULL;
  if (PyArray_TYPE(index) != NPY_INT64 || PyArray_TYPE(offset) != NPY_INT64 ||
      PyArray_TYPE(length) != NPY_INT64 || PyArray_TYPE(time_base) != NPY_UINT64 ||
      PyArray_TYPE(state) != NPY_INT64 || !PyArray_ISCARRAY(index) ||
      !PyArray_ISCARRAY(offset) || !PyArray_ISCARRAY(length) ||
      !PyArray_ISCARRAY(time_base) || !PyArray_ISCARRAY(state) ||
      PyArray_SIZE(state) < codec->state_size) {
    PyErr_SetString(PyExc_TypeError, "contiguous int64 index, offset, length, state and "
                                     "uint64 time_base arrays expected");
    return NULL;
  }
  Run run;
  if (!open_run(&run, messages, index, offset, length, time_base)) return NULL;
  int64_t *st = PyArray_DATA(state);
  uint64_t W = width < 0 ? 0 : (uint64_t)width, H = height < 0 ? 0 : (uint64_t)height;
  int64_t saved[8] = {0};
  memcpy(saved, st, sizeof(int64_t) * codec->state_size);
  int64_t cap = 0, capt = 0;
  codec->guess(&run, &cap, &capt);
  Out o;
  int result = open_out(&o, cap, capt, run.n, batch) ? unlocked_pass(codec, &run, &o, st, W, H)
                                                      : -1;
  if (result == 1 && codec->count != NULL) {
    cap = capt = 0;
    Py_BEGIN_ALLOW_THREADS
    codec->count(&run, &cap, &capt);
    Py_END_ALLOW_THREADS
    drop_out(&o);
    memcpy(st, saved, sizeof(int64_t) * codec->state_size);
    result = open_out(&o, cap, capt, run.n, batch) ? unlocked_pass(codec, &run, &o, st, W, H)
                                                  : -1;
  }
  release_run(&run, run.n);
  if (result != 0) {
    drop_out(&o);
    memcpy(st, saved, sizeof(int64_t) * codec->state_size);
    if (result == 2)
      PyErr_SetString(PyExc_OverflowError, "evt3: sensor time beyond int64 nanoseconds");
    else if (result == 1)
      PyErr_SetString(PyExc_RuntimeError, "decoder capacity: internal error");
    return NULL;
  }
  return finish_out(&o);
}

static PyObject *decode_libcaer_cmp(PyObject *self, PyObject *args)
{
  return decode_run(&LIBCAER_CMP, args);
}

static PyObject *decode_evt3(PyObject *self, PyObject *args)
{
  return decode_run(&EVT3, args);
}

static PyObject *decode_libcaer(PyObject *self, PyObject *args)
{
  return decode_run(&LIBCAER, args);
}

static PyObject *decode_mono(PyObject *self, PyObject *args)
{
  return decode_run(&MONO, args);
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
                                    "Compiled kernels of ibec3_ros.io (see io/csrc/).", -1,
                                    METHODS};

PyMODINIT_FUNC PyInit__native(void)
{
  import_array();
  PyObject *module = PyModule_Create(&MODULE);
  if (module == NULL) return NULL;
  DecodedRunType = PyStructSequence_NewType(&DECODED_RUN_DESC);
  if (DecodedRunType == NULL || PyModule_AddObjectRef(module, "DecodedRun",
                                                      (PyObject *)DecodedRunType) < 0) {
    Py_DECREF(module);
    return NULL;
  }
  return module;
}
