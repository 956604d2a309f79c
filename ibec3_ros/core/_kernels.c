/*
 * Compiled kernels of ibec3_ros.core: bilinear voting of warped events into an image and
 * its adjoint (the pull-back of an image gradient to the events), the inner loops of
 * contrast maximization and of every IWE.
 *
 * Semantics are those of ibec3_ros.core.iwe.BilinearVotes (see its docstring): the
 * image has a one-pixel border on every side; an event at (xw, yw) votes into the four
 * pixels around (xw + 1, yw + 1) with bilinear weights when 0 <= xw + 1 < width + 1 and
 * 0 <= yw + 1 < height + 1, and not at all otherwise. Coordinates are float32 as in
 * numpy; votes are summed in float64. The velocity variants warp on the fly
 * (xw = x + vx dt), so no warped arrays are made.
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

static int f32(PyObject *o, PyArrayObject **out, npy_intp n, const char *what)
{
  if (o == Py_None) {
    *out = NULL;
    return 1;
  }
  if (!PyArray_Check(o) || PyArray_TYPE((PyArrayObject *)o) != NPY_FLOAT32 ||
      !PyArray_ISCARRAY((PyArrayObject *)o) || (n >= 0 && PyArray_SIZE((PyArrayObject *)o) != n)) {
    PyErr_Format(PyExc_TypeError, "%s must be a contiguous float32 array of the events' length",
                 what);
    return 0;
  }
  *out = (PyArrayObject *)o;
  return 1;
}

/* One event: its top-left pixel index in the padded image and bilinear weights, or 0. */
static inline int place(float xw, float yw, npy_intp height, npy_intp width, npy_intp *i00,
                        float *a, float *b)
{
  float xp = xw + 1.0f, yp = yw + 1.0f;
  if (!(xp >= 0.0f && xp < (float)(width + 1) && yp >= 0.0f && yp < (float)(height + 1)))
    return 0;
  npy_intp ix = (npy_intp)xp, iy = (npy_intp)yp;
  *a = xp - (float)ix;
  *b = yp - (float)iy;
  *i00 = iy * (width + 2) + ix;
  return 1;
}

/* Votes into a crop of the padded image: rows y0 .. y0 + hc, columns x0 .. x0 + wc (padded
 * coordinates). Which events vote, and where, is decided on the whole image, so a crop
 * holds exactly the whole image's values there; events outside the crop are skipped. */
static PyObject *vote(PyArrayObject *xa, PyArrayObject *ya, PyArrayObject *dta, float vx,
                      float vy, PyArrayObject *wa, npy_intp height, npy_intp width,
                      npy_intp x0, npy_intp y0, npy_intp hc, npy_intp wc)
{
  npy_intp n = PyArray_SIZE(xa);
  npy_intp dims[2] = {hc, wc};
  PyArrayObject *img = (PyArrayObject *)PyArray_ZEROS(2, dims, NPY_FLOAT64, 0);
  if (img == NULL) return NULL;
  double *im = PyArray_DATA(img);
  const float *x = PyArray_DATA(xa), *y = PyArray_DATA(ya);
  const float *dt = dta ? PyArray_DATA(dta) : NULL, *w = wa ? PyArray_DATA(wa) : NULL;
  const npy_intp stride = width + 2;
  for (npy_intp k = 0; k < n; k++) {
    float xw = x[k], yw = y[k];
    if (dt) {
      xw += vx * dt[k];
      yw += vy * dt[k];
    }
    npy_intp i;
    float a, b;
    if (!place(xw, yw, height, width, &i, &a, &b)) continue;
    npy_intp cy = i / stride - y0, cx = i % stride - x0;
    if (cx < 0 || cx + 1 >= wc || cy < 0 || cy + 1 >= hc) continue;
    i = cy * wc + cx;
    float wk = w ? w[k] : 1.0f;
    float wb = wk * b, wnb = wk - wb;
    float v01 = wnb * a, v11 = wb * a;
    im[i] += (double)(wnb - v01);
    im[i + 1] += (double)v01;
    im[i + wc] += (double)(wb - v11);
    im[i + wc + 1] += (double)v11;
  }
  return (PyObject *)img;
}

/* votes(xw, yw, weights, height, width) -> (height + 2, width + 2) float64 */
static PyObject *votes(PyObject *self, PyObject *args)
{
  PyObject *xo, *yo, *wo;
  Py_ssize_t height, width;
  PyArrayObject *x, *y, *w;
  if (!PyArg_ParseTuple(args, "OOOnn", &xo, &yo, &wo, &height, &width)) return NULL;
  if (!f32(xo, &x, -1, "xw") || x == NULL || !f32(yo, &y, PyArray_SIZE(x), "yw") ||
      y == NULL || !f32(wo, &w, PyArray_SIZE(x), "weights"))
    return NULL;
  return vote(x, y, NULL, 0.0f, 0.0f, w, height, width, 0, 0, height + 2, width + 2);
}

/* votes_velocity(x, y, dt, vx, vy, weights, height, width, x0, y0, hc, wc): the same with
 * xw = x + vx dt, into the crop (x0, y0, hc, wc) of the padded image. */
static PyObject *votes_velocity(PyObject *self, PyObject *args)
{
  PyObject *xo, *yo, *dto, *wo;
  double vx, vy;
  Py_ssize_t height, width, x0, y0, hc, wc;
  PyArrayObject *x, *y, *dt, *w;
  if (!PyArg_ParseTuple(args, "OOOddOnnnnnn", &xo, &yo, &dto, &vx, &vy, &wo, &height, &width,
                        &x0, &y0, &hc, &wc))
    return NULL;
  if (hc < 0 || wc < 0) {
    PyErr_SetString(PyExc_ValueError, "negative crop");
    return NULL;
  }
  if (!f32(xo, &x, -1, "x") || x == NULL || !f32(yo, &y, PyArray_SIZE(x), "y") || y == NULL ||
      !f32(dto, &dt, PyArray_SIZE(x), "dt") || dt == NULL ||
      !f32(wo, &w, PyArray_SIZE(x), "weights"))
    return NULL;
  return vote(x, y, dt, (float)vx, (float)vy, w, height, width, x0, y0, hc, wc);
}

static int grad_image(PyObject *o, PyArrayObject **out, npy_intp *height, npy_intp *width)
{
  if (!PyArray_Check(o) || PyArray_TYPE((PyArrayObject *)o) != NPY_FLOAT32 ||
      PyArray_NDIM((PyArrayObject *)o) != 2 || !PyArray_ISCARRAY((PyArrayObject *)o)) {
    PyErr_SetString(PyExc_TypeError, "the gradient image must be a contiguous 2-D float32 array");
    return 0;
  }
  *out = (PyArrayObject *)o;
  *height = PyArray_DIM(*out, 0) - 2;
  *width = PyArray_DIM(*out, 1) - 2;
  return *height >= 0 && *width >= 0;
}

/* d(sum over the image)/d(warped coordinates) of one event (0 when it did not vote), from
 * the gradient image's crop (x0, y0, hc, wc) of the padded image. */
static inline int pull(const float *g, float xw, float yw, npy_intp height, npy_intp width,
                       npy_intp x0, npy_intp y0, npy_intp hc, npy_intp wc, float wk, float *gx,
                       float *gy)
{
  npy_intp i;
  float a, b;
  if (!place(xw, yw, height, width, &i, &a, &b)) return 0;
  npy_intp cy = i / (width + 2) - y0, cx = i % (width + 2) - x0;
  if (cx < 0 || cx + 1 >= wc || cy < 0 || cy + 1 >= hc) return 0;
  i = cy * wc + cx;
  float g00 = g[i], g10 = g[i + 1], g01 = g[i + wc], g11 = g[i + wc + 1];
  *gx = wk * ((g10 - g00) + b * ((g11 - g01) - (g10 - g00)));
  *gy = wk * ((g01 - g00) + a * ((g11 - g10) - (g01 - g00)));
  return 1;
}

/* pullback(xw, yw, weights, grad) -> (gx, gy) float32 per event */
static PyObject *pullback(PyObject *self, PyObject *args)
{
  PyObject *xo, *yo, *wo, *go;
  PyArrayObject *x, *y, *w, *g;
  npy_intp height, width;
  if (!PyArg_ParseTuple(args, "OOOO", &xo, &yo, &wo, &go)) return NULL;
  if (!f32(xo, &x, -1, "xw") || x == NULL || !f32(yo, &y, PyArray_SIZE(x), "yw") ||
      y == NULL || !f32(wo, &w, PyArray_SIZE(x), "weights") || !grad_image(go, &g, &height, &width))
    return NULL;
  npy_intp n = PyArray_SIZE(x);
  PyArrayObject *gxa = (PyArrayObject *)PyArray_ZEROS(1, &n, NPY_FLOAT32, 0);
  PyArrayObject *gya = (PyArrayObject *)PyArray_ZEROS(1, &n, NPY_FLOAT32, 0);
  if (gxa == NULL || gya == NULL) {
    Py_XDECREF(gxa);
    Py_XDECREF(gya);
    return NULL;
  }
  const float *xd = PyArray_DATA(x), *yd = PyArray_DATA(y), *wd = w ? PyArray_DATA(w) : NULL;
  const float *gd = PyArray_DATA(g);
  float *gx = PyArray_DATA(gxa), *gy = PyArray_DATA(gya);
  for (npy_intp k = 0; k < n; k++)
    pull(gd, xd[k], yd[k], height, width, 0, 0, height + 2, width + 2, wd ? wd[k] : 1.0f, &gx[k],
         &gy[k]);
  return Py_BuildValue("(NN)", gxa, gya);
}

/* pullback_velocity(x, y, dt, vx, vy, weights, grad, height, width, x0, y0) ->
 * (sum dt gx, sum dt gy): the gradient of the objective with respect to the velocity, in
 * one pass; grad is the crop at (x0, y0) of the padded gradient image. */
static PyObject *pullback_velocity(PyObject *self, PyObject *args)
{
  PyObject *xo, *yo, *dto, *wo, *go;
  double vx, vy;
  PyArrayObject *x, *y, *dt, *w, *g;
  Py_ssize_t height, width, x0, y0;
  npy_intp hc, wc;
  if (!PyArg_ParseTuple(args, "OOOddOOnnnn", &xo, &yo, &dto, &vx, &vy, &wo, &go, &height,
                        &width, &x0, &y0))
    return NULL;
  if (!f32(xo, &x, -1, "x") || x == NULL || !f32(yo, &y, PyArray_SIZE(x), "y") || y == NULL ||
      !f32(dto, &dt, PyArray_SIZE(x), "dt") || dt == NULL ||
      !f32(wo, &w, PyArray_SIZE(x), "weights") || !grad_image(go, &g, &hc, &wc))
    return NULL;
  hc += 2;
  wc += 2;
  npy_intp n = PyArray_SIZE(x);
  const float *xd = PyArray_DATA(x), *yd = PyArray_DATA(y), *dtd = PyArray_DATA(dt);
  const float *wd = w ? PyArray_DATA(w) : NULL, *gd = PyArray_DATA(g);
  const float fvx = (float)vx, fvy = (float)vy;
  double sx = 0.0, sy = 0.0;
  for (npy_intp k = 0; k < n; k++) {
    float gx, gy;
    if (pull(gd, xd[k] + fvx * dtd[k], yd[k] + fvy * dtd[k], height, width, x0, y0, hc, wc,
             wd ? wd[k] : 1.0f, &gx, &gy)) {
      sx += (double)(gx * dtd[k]);
      sy += (double)(gy * dtd[k]);
    }
  }
  return Py_BuildValue("(dd)", sx, sy);
}

/* grid_scores(xs, ys, dts, vx, vy, scale, height, width) -> int64 scores, one per velocity:
 * the sum of squared counts of the events warped by that velocity into a count image
 * downsampled by scale (see motion._grid_best: coordinates come offset by 4096 px, so
 * that truncation is floor; out-of-image events do not count). */
static PyObject *grid_scores(PyObject *self, PyObject *args)
{
  PyObject *xo, *yo, *dto, *vxo, *vyo;
  Py_ssize_t scale, height, width;
  PyArrayObject *x, *y, *dt, *vx, *vy;
  if (!PyArg_ParseTuple(args, "OOOOOnnn", &xo, &yo, &dto, &vxo, &vyo, &scale, &height, &width))
    return NULL;
  if (!f32(xo, &x, -1, "xs") || x == NULL || !f32(yo, &y, PyArray_SIZE(x), "ys") || y == NULL ||
      !f32(dto, &dt, PyArray_SIZE(x), "dts") || dt == NULL || !f32(vxo, &vx, -1, "vx") ||
      vx == NULL || !f32(vyo, &vy, PyArray_SIZE(vx), "vy") || vy == NULL)
    return NULL;
  if (scale <= 0 || height < 0 || width < 0) {
    PyErr_SetString(PyExc_ValueError, "scale must be positive, the shape not negative");
    return NULL;
  }
  npy_intp n = PyArray_SIZE(x), nv = PyArray_SIZE(vx);
  const npy_intp hs = height / scale + 1, ws = width / scale + 1, off = 4096 / scale;
  int32_t *counts = PyMem_Calloc((size_t)(hs * ws), sizeof(int32_t));
  npy_intp *touched = PyMem_Malloc((size_t)(n > 0 ? n : 1) * sizeof(npy_intp));
  PyArrayObject *out = (PyArrayObject *)PyArray_ZEROS(1, &nv, NPY_INT64, 0);
  if (counts == NULL || touched == NULL || out == NULL) {
    PyMem_Free(counts);
    PyMem_Free(touched);
    Py_XDECREF(out);
    return PyErr_NoMemory();
  }
  const float *xd = PyArray_DATA(x), *yd = PyArray_DATA(y), *dtd = PyArray_DATA(dt);
  const float *vxd = PyArray_DATA(vx), *vyd = PyArray_DATA(vy);
  const float inv = 1.0f / (float)scale;
  int64_t *scores = PyArray_DATA(out);
  for (npy_intp v = 0; v < nv; v++) {
    int64_t score = 0;
    npy_intp m = 0;
    for (npy_intp k = 0; k < n; k++) {
      npy_intp cx = (npy_intp)((xd[k] + vxd[v] * dtd[k]) * inv) - off;
      npy_intp cy = (npy_intp)((yd[k] + vyd[v] * dtd[k]) * inv) - off;
      if (cx < 0 || cx >= ws || cy < 0 || cy >= hs) continue;
      npy_intp i = cy * ws + cx;
      int32_t c = ++counts[i];
      score += 2 * (int64_t)c - 1;   /* c^2 - (c - 1)^2 */
      touched[m++] = i;
    }
    for (npy_intp j = 0; j < m; j++) counts[touched[j]] = 0;
    scores[v] = score;
  }
  PyMem_Free(counts);
  PyMem_Free(touched);
  return (PyObject *)out;
}

/* Bursts of each pixel's events of one polarity (ibec3_ros.core.events.find_bursts).
 * Events come in time order. burst_links: for every event, the index of its (pixel,
 * polarity) key's previous event (-1: none), and the time since it for every event that
 * has one (in order). burst_leading: from those links, whether each event opens a burst
 * (no previous event, or one more than gap seconds before) and the duration (first to
 * last event) of every burst of two or more events.
 * Only burst_links keeps a state per key, one int32 (a 1280x720 sensor's 1.8 M keys: 7 MB
 * that events reach at random); burst_leading follows the links back to recent events,
 * which are still in cache. */
static int burst_args(PyObject *args, PyArrayObject **x, PyArrayObject **y, PyArrayObject **p,
                      PyArrayObject **t, Py_ssize_t *width, Py_ssize_t *height)
{
  if (!PyArg_ParseTuple(args, "O!O!O!O!nn", &PyArray_Type, x, &PyArray_Type, y,
                        &PyArray_Type, p, &PyArray_Type, t, width, height))
    return 0;
  npy_intp n = PyArray_SIZE(*x);
  if (PyArray_TYPE(*x) != NPY_UINT16 || PyArray_TYPE(*y) != NPY_UINT16 ||
      PyArray_TYPE(*p) != NPY_INT8 || PyArray_TYPE(*t) != NPY_FLOAT64 ||
      !PyArray_ISCARRAY(*x) || !PyArray_ISCARRAY(*y) || !PyArray_ISCARRAY(*p) ||
      !PyArray_ISCARRAY(*t) || PyArray_SIZE(*y) != n || PyArray_SIZE(*p) != n ||
      PyArray_SIZE(*t) != n) {
    PyErr_SetString(PyExc_TypeError, "x, y (uint16), p (int8) and t (float64): contiguous "
                                     "arrays of one length");
    return 0;
  }
  if (n >= INT32_MAX) {
    PyErr_SetString(PyExc_ValueError, "too many events for int32 links");
    return 0;
  }
  if (*width <= 0 || *height <= 0 || *width > 65536 || *height > 65536) {
    PyErr_SetString(PyExc_ValueError, "sensor size out of range");
    return 0;
  }
  const uint16_t *xd = PyArray_DATA(*x), *yd = PyArray_DATA(*y);
  for (npy_intp k = 0; k < n; k++) {
    if (xd[k] >= *width || yd[k] >= *height) {
      PyErr_SetString(PyExc_ValueError, "an event outside the sensor");
      return 0;
    }
  }
  return 1;
}

static PyObject *burst_links(PyObject *self, PyObject *args)
{
  PyArrayObject *x, *y, *p, *t;
  Py_ssize_t width, height;
  if (!burst_args(args, &x, &y, &p, &t, &width, &height)) return NULL;
  npy_intp n = PyArray_SIZE(x), keys = (npy_intp)width * height * 2, m = 0;
  int32_t *last = PyMem_Malloc((size_t)keys * sizeof(int32_t));
  PyArrayObject *prev = (PyArrayObject *)PyArray_EMPTY(1, &n, NPY_INT32, 0);
  PyArrayObject *out = (PyArrayObject *)PyArray_EMPTY(1, &n, NPY_FLOAT64, 0);
  if (last == NULL || prev == NULL || out == NULL) {
    PyMem_Free(last);
    Py_XDECREF(prev);
    Py_XDECREF(out);
    return PyErr_NoMemory();
  }
  memset(last, 0xff, (size_t)keys * sizeof(int32_t));   /* -1: no event yet */
  const uint16_t *xd = PyArray_DATA(x), *yd = PyArray_DATA(y);
  const int8_t *pd = PyArray_DATA(p);
  const double *td = PyArray_DATA(t);
  int32_t *pv = PyArray_DATA(prev);
  double *sd = PyArray_DATA(out);
  for (npy_intp k = 0; k < n; k++) {
    npy_intp key = ((npy_intp)yd[k] * width + xd[k]) * 2 + (pd[k] > 0);
    int32_t before = last[key];
    pv[k] = before;
    if (before >= 0) sd[m++] = td[k] - td[before];
    last[key] = (int32_t)k;
  }
  PyMem_Free(last);
  PyArray_Dims shape = {&m, 1};
  PyObject *resized = PyArray_Resize(out, &shape, 0, NPY_CORDER);
  if (resized == NULL) {
    Py_DECREF(prev);
    Py_DECREF(out);
    return NULL;
  }
  Py_DECREF(resized);
  return Py_BuildValue("NN", prev, out);
}

static PyObject *burst_leading(PyObject *self, PyObject *args)
{
  PyArrayObject *prev, *t;
  double gap;
  if (!PyArg_ParseTuple(args, "O!O!d", &PyArray_Type, &prev, &PyArray_Type, &t, &gap))
    return NULL;
  npy_intp n = PyArray_SIZE(t), m = 0;
  if (PyArray_TYPE(prev) != NPY_INT32 || PyArray_TYPE(t) != NPY_FLOAT64 ||
      !PyArray_ISCARRAY(prev) || !PyArray_ISCARRAY(t) || PyArray_SIZE(prev) != n) {
    PyErr_SetString(PyExc_TypeError, "prev (int32) and t (float64): contiguous arrays of "
                                     "one length");
    return NULL;
  }
  const int32_t *pv = PyArray_DATA(prev);
  for (npy_intp k = 0; k < n; k++) {
    if (pv[k] >= k || pv[k] < -1) {
      PyErr_SetString(PyExc_ValueError, "a link that does not point to an earlier event");
      return NULL;
    }
  }
  int32_t *start = PyMem_Malloc((size_t)(n > 0 ? n : 1) * sizeof(int32_t));
  char *followed = PyMem_Calloc((size_t)(n > 0 ? n : 1), 1);
  PyArrayObject *leading = (PyArrayObject *)PyArray_EMPTY(1, &n, NPY_BOOL, 0);
  PyArrayObject *durations = (PyArrayObject *)PyArray_EMPTY(1, &n, NPY_FLOAT64, 0);
  if (start == NULL || followed == NULL || leading == NULL || durations == NULL) {
    PyMem_Free(start);
    PyMem_Free(followed);
    Py_XDECREF(leading);
    Py_XDECREF(durations);
    return PyErr_NoMemory();
  }
  const double *td = PyArray_DATA(t);
  npy_bool *ld = PyArray_DATA(leading);
  double *dd = PyArray_DATA(durations);
  for (npy_intp k = 0; k < n; k++) {
    int32_t before = pv[k];
    int opens = before < 0 || td[k] - td[before] > gap;
    ld[k] = (npy_bool)opens;
    if (before >= 0) {
      followed[before] = 1;
      /* The previous burst ends at `before`: its duration if it had two events or more. */
      if (opens && start[before] != before) dd[m++] = td[before] - td[start[before]];
    }
    start[k] = opens ? (int32_t)k : start[before];
  }
  /* The bursts still open at the end (their durations' order does not matter: only their
   * median is used). */
  for (npy_intp k = 0; k < n; k++)
    if (!followed[k] && start[k] != k) dd[m++] = td[k] - td[start[k]];
  PyMem_Free(start);
  PyMem_Free(followed);
  PyArray_Dims shape = {&m, 1};
  PyObject *resized = PyArray_Resize(durations, &shape, 0, NPY_CORDER);
  if (resized == NULL) {
    Py_DECREF(leading);
    Py_DECREF(durations);
    return NULL;
  }
  Py_DECREF(resized);
  return Py_BuildValue("NN", leading, durations);
}

/* The paper's grid-model loss and its gradient (ibec3_ros.core.corners._grid_loss, which
 * states the terms): grid (rows, cols, 2) float64, targets the same, weight (rows, cols)
 * float64. Sums run in float64 in index order. */
static int f64(PyObject *o, npy_intp n, const char *what, const double **out)
{
  if (!PyArray_Check(o) || PyArray_TYPE((PyArrayObject *)o) != NPY_FLOAT64 ||
      !PyArray_ISCARRAY((PyArrayObject *)o) || PyArray_SIZE((PyArrayObject *)o) != n) {
    PyErr_Format(PyExc_TypeError, "%s must be a contiguous float64 array of %zd values", what,
                 (Py_ssize_t)n);
    return 0;
  }
  *out = (const double *)PyArray_DATA((PyArrayObject *)o);
  return 1;
}

static PyObject *grid_loss(PyObject *self, PyObject *args)
{
  PyObject *go, *to, *wo;
  Py_ssize_t rows, cols;
  double spacing, w_spacing, w_ortho;
  if (!PyArg_ParseTuple(args, "OnnOOddd", &go, &rows, &cols, &to, &wo, &spacing, &w_spacing,
                        &w_ortho))
    return NULL;
  if (rows < 1 || cols < 1) {
    PyErr_SetString(PyExc_ValueError, "the grid needs a row and a column");
    return NULL;
  }
  const npy_intp n = (npy_intp)rows * cols;
  const double *g, *t, *w;
  if (!f64(go, 2 * n, "grid", &g) || !f64(to, 2 * n, "targets", &t) ||
      !f64(wo, n, "weight", &w))
    return NULL;
  npy_intp dims[1] = {2 * n};
  PyArrayObject *grad_a = (PyArrayObject *)PyArray_ZEROS(1, dims, NPY_FLOAT64, 0);
  double *length = PyMem_Malloc(sizeof(double) * (size_t)(n > 0 ? n : 1));
  if (grad_a == NULL || length == NULL) {
    Py_XDECREF(grad_a);
    PyMem_Free(length);
    return PyErr_NoMemory();
  }
  double *grad = (double *)PyArray_DATA(grad_a);
  const double s2 = spacing * spacing;
  double loss = 0.0;
#define AT(r, c) (2 * ((npy_intp)(r) * cols + (c)))
  for (npy_intp k = 0; k < n; k++) {        /* proximity to the targets */
    const double dx = g[2 * k] - t[2 * k], dy = g[2 * k + 1] - t[2 * k + 1];
    loss += w[k] * (dx * dx + dy * dy) / s2;
    grad[2 * k] += 2 * w[k] * dx / s2;
    grad[2 * k + 1] += 2 * w[k] * dy / s2;
  }
  for (int axis = 0; axis < 2; axis++) {    /* equal spacings along columns, then rows */
    const npy_intp nr = axis == 0 ? rows - 1 : rows, nc = axis == 0 ? cols : cols - 1;
    const npy_intp dr = axis == 0, dc = axis == 1;
    if (nr < 1 || nc < 1)
      continue;
    for (npy_intp r = 0; r < nr; r++)
      for (npy_intp c = 0; c < nc; c++) {
        const double *a = g + AT(r, c), *b = g + AT(r + dr, c + dc);
        length[r * nc + c] = sqrt((b[0] - a[0]) * (b[0] - a[0]) + (b[1] - a[1]) * (b[1] - a[1]))
                             + 1e-9;
      }
    for (npy_intp r = 0; r + dr < nr; r++)
      for (npy_intp c = 0; c + dc < nc; c++) {
        const double l0 = length[r * nc + c], l1 = length[(r + dr) * nc + c + dc];
        const double dl = l1 - l0;
        loss += w_spacing * dl * dl / s2;
        const double gl = 2 * dl * w_spacing / s2;
        /* d loss / d length, then through each length to its two corners */
        const npy_intp steps[2][2] = {{r + dr, c + dc}, {r, c}};
        const double sign[2] = {1.0, -1.0};
        for (int e = 0; e < 2; e++) {
          const npy_intp rr = steps[e][0], cc = steps[e][1];
          const double *a = g + AT(rr, cc), *b = g + AT(rr + dr, cc + dc);
          const double len = length[rr * nc + cc], f = sign[e] * gl / len;
          const double ux = (b[0] - a[0]) * f, uy = (b[1] - a[1]) * f;
          grad[AT(rr + dr, cc + dc)] += ux;
          grad[AT(rr + dr, cc + dc) + 1] += uy;
          grad[AT(rr, cc)] -= ux;
          grad[AT(rr, cc) + 1] -= uy;
        }
      }
  }
  for (npy_intp r = 0; r + 1 < rows; r++)   /* right angles between rows and columns */
    for (npy_intp c = 0; c + 1 < cols; c++) {
      const double *o = g + AT(r, c), *down = g + AT(r + 1, c), *right = g + AT(r, c + 1);
      const double drx = down[0] - o[0], dry = down[1] - o[1];
      const double dcx = right[0] - o[0], dcy = right[1] - o[1];
      const double nr = sqrt(drx * drx + dry * dry) + 1e-9, nc = sqrt(dcx * dcx + dcy * dcy) + 1e-9;
      const double cs = (drx * dcx + dry * dcy) / (nr * nc);
      loss += w_ortho * cs * cs;
      const double gcos = 2 * w_ortho * cs, inv = 1.0 / (nr * nc);
      const double gdrx = gcos * (dcx * inv - cs * drx / (nr * nr));
      const double gdry = gcos * (dcy * inv - cs * dry / (nr * nr));
      const double gdcx = gcos * (drx * inv - cs * dcx / (nc * nc));
      const double gdcy = gcos * (dry * inv - cs * dcy / (nc * nc));
      grad[AT(r + 1, c)] += gdrx;
      grad[AT(r + 1, c) + 1] += gdry;
      grad[AT(r, c)] -= gdrx + gdcx;
      grad[AT(r, c) + 1] -= gdry + gdcy;
      grad[AT(r, c + 1)] += gdcx;
      grad[AT(r, c + 1) + 1] += gdcy;
    }
#undef AT
  PyMem_Free(length);
  return Py_BuildValue("dN", loss, grad_a);
}

static PyMethodDef METHODS[] = {
  {"burst_links", burst_links, METH_VARARGS,
   "The previous event of each event's pixel and polarity, and the time since it."},
  {"burst_leading", burst_leading, METH_VARARGS,
   "Whether each event opens a burst, and the durations of the bursts."},
  {"grid_scores", grid_scores, METH_VARARGS, "Sharpness of a grid of velocities."},
  {"grid_loss", grid_loss, METH_VARARGS, "The grid model's loss and gradient."},
  {"votes", votes, METH_VARARGS, "Bilinear votes of warped events into a padded image."},
  {"votes_velocity", votes_velocity, METH_VARARGS, "Votes of events warped by a velocity."},
  {"pullback", pullback, METH_VARARGS, "Image gradient pulled back to every event."},
  {"pullback_velocity", pullback_velocity, METH_VARARGS,
   "Image gradient pulled back to a velocity."},
  {NULL, NULL, 0, NULL}};

static struct PyModuleDef MODULE = {PyModuleDef_HEAD_INIT, "_kernels",
                                    "Compiled kernels of ibec3_ros.core (see _kernels.c).", -1,
                                    METHODS};

PyMODINIT_FUNC PyInit__kernels(void)
{
  import_array();
  return PyModule_Create(&MODULE);
}
