/* CPython binding of the portable core (all Python-specific code lives here). */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <limits.h>
#include "emd.h"
#include "derot.h"

#define MAXBUF 20
typedef struct { Py_buffer b[MAXBUF]; int n; } bufset;

static void release_all(bufset *s) { for (int i = 0; i < s->n; ++i) PyBuffer_Release(&s->b[i]); s->n = 0; }

/* Borrow obj's buffer (format one of fmts, ndim dimensions); NULL on error (exception set). */
static Py_buffer *take(bufset *s, PyObject *obj, const char *name, const char *fmts, int ndim, int writable) {
    Py_buffer *v = &s->b[s->n];
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, v, flags) < 0) return NULL;
    s->n++;
    if (v->format == NULL || strlen(v->format) != 1 || strchr(fmts, v->format[0]) == NULL) {
        PyErr_Format(PyExc_ValueError, "%s must have buffer format in '%s'; got '%s'", name, fmts,
                     v->format ? v->format : "B");
        return NULL;
    }
    if (v->ndim != ndim) {
        PyErr_Format(PyExc_ValueError, "%s must have %d dimensions; got %d", name, ndim, v->ndim);
        return NULL;
    }
    return v;
}

static int shape_is(Py_buffer *v, const char *name, Py_ssize_t a, Py_ssize_t b, Py_ssize_t c, Py_ssize_t d) {
    Py_ssize_t want[4] = {a, b, c, d};
    for (int i = 0; i < v->ndim; ++i)
        if (v->shape[i] != want[i]) {
            PyErr_Format(PyExc_ValueError, "%s has size %zd along axis %d; expected %zd", name, v->shape[i], i,
                         want[i]);
            return 0;
        }
    return 1;
}

/* The two EMD entry points share their arguments: f0, f1 float32 C-contiguous (P, H, W), and two
 * writable outputs of format out_fmt with out_ndim dimensions: (P, H-1, W-1), or (P,). */
typedef void (*emd_kernel)(const float *, const float *, size_t, size_t, size_t, void *, void *);

static PyObject *emd_call(PyObject *args, const char *fn, const char *const out_names[2], const char *out_fmt,
                          int out_ndim, emd_kernel kernel) {
    PyObject *o0, *o1, *ou, *ov;
    bufset s = {.n = 0};
    PyObject *ret = NULL;
    if (!PyArg_ParseTuple(args, "OOOO", &o0, &o1, &ou, &ov)) return NULL;
    Py_buffer *b0 = take(&s, o0, "frames0", "f", 3, 0);
    Py_buffer *b1 = b0 ? take(&s, o1, "frames1", "f", 3, 0) : NULL;
    Py_buffer *bu = b1 ? take(&s, ou, out_names[0], out_fmt, out_ndim, 1) : NULL;
    Py_buffer *bv = bu ? take(&s, ov, out_names[1], out_fmt, out_ndim, 1) : NULL;
    if (bv) {
        Py_ssize_t P = b0->shape[0], H = b0->shape[1], W = b0->shape[2];
        if (H < 2 || W < 2) {
            PyErr_Format(PyExc_ValueError, "%s: frames need at least 2 x 2 pixels; got %zd x %zd", fn, H, W);
        } else if (shape_is(b1, "frames1", P, H, W, 0) && shape_is(bu, out_names[0], P, H - 1, W - 1, 0) &&
                   shape_is(bv, out_names[1], P, H - 1, W - 1, 0)) {
            Py_BEGIN_ALLOW_THREADS
            kernel(b0->buf, b1->buf, (size_t)P, (size_t)H, (size_t)W, bu->buf, bv->buf);
            Py_END_ALLOW_THREADS
            ret = Py_None;
            Py_INCREF(ret);
        }
    }
    release_all(&s);
    return ret;
}

static void emd_pairs_kernel(const float *f0, const float *f1, size_t P, size_t H, size_t W, void *u, void *v) {
    ht_emd_pairs_f32(f0, f1, P, H, W, (float *)u, (float *)v);
}

static void emd_integrate_kernel(const float *f0, const float *f1, size_t P, size_t H, size_t W, void *u, void *v) {
    ht_emd_integrate_f32(f0, f1, P, H, W, (double *)u, (double *)v);
}

/* emd_pairs(f0, f1, u, v): u, v float32 (P, H-1, W-1). */
static PyObject *py_emd_pairs(PyObject *self, PyObject *args) {
    static const char *const names[2] = {"u", "v"};
    (void)self;
    return emd_call(args, "emd_pairs", names, "f", 3, emd_pairs_kernel);
}

/* emd_integrate(f0, f1, u_int, v_int): u_int, v_int float64 (P,). */
static PyObject *py_emd_integrate(PyObject *self, PyObject *args) {
    static const char *const names[2] = {"u_int", "v_int"};
    (void)self;
    return emd_call(args, "emd_integrate", names, "d", 1, emd_integrate_kernel);
}

/* ---- the fused derotation kernel (derot.h) ---- */

static int fill_traj(bufset *s, PyObject *ok, PyObject *oq, PyObject *orc, PyObject *oac, ht_trajectory *tr) {
    Py_buffer *bk = take(s, ok, "knots", "d", 1, 0);
    if (!bk) return 0;
    Py_ssize_t n = bk->shape[0];
    if (n < 2) { PyErr_SetString(PyExc_ValueError, "knots must hold at least 2 times"); return 0; }
    Py_buffer *bq = take(s, oq, "quat", "d", 2, 0);
    if (!bq || !shape_is(bq, "quat", n, 4, 0, 0)) return 0;
    Py_buffer *br = take(s, orc, "rate_c", "d", 3, 0);
    if (!br || !shape_is(br, "rate_c", 4, n - 1, 3, 0)) return 0;
    Py_buffer *ba = take(s, oac, "angle_c", "d", 3, 0);
    if (!ba || !shape_is(ba, "angle_c", 5, n - 1, 3, 0)) return 0;
    tr->n = (size_t)n; tr->time_s = bk->buf; tr->quat = bq->buf; tr->rate_c = br->buf; tr->angle_c = ba->buf;
    return 1;
}

/* An optional read-only buffer of ndim dimensions (a, b, c): *out = NULL for None; 0 on error (exception set). */
static int optional(bufset *s, PyObject *o, const char *name, const char *fmts, int ndim, Py_ssize_t a, Py_ssize_t b,
                    Py_ssize_t c, const void **out) {
    *out = NULL;
    if (o == Py_None) return 1;
    Py_buffer *v = take(s, o, name, fmts, ndim, 0);
    if (!v || !shape_is(v, name, a, b, c, 0)) return 0;
    *out = v->buf;
    return 1;
}

/* What both kernels take: frames (T, H, W) float32, covered (T,), row_time_s (T, H), sensor_rows (H,),
 * the camera's geometry (cx, cy, ifov_x, ifov_y), the trajectory (knots, quat, rate_c, angle_c), refs (T, 9)
 * or None and rays (H, W, 3) float32 or None (an equidistant camera). */
typedef struct {
    Py_buffer *frames, *covered, *row_time;
    Py_ssize_t T, H, W;
    ht_trajectory tr;
    ht_camera cam;
    const void *refs;
} scene;

/* 1 with *sc filled, 0 on error (exception set). */
static int take_scene(bufset *s, PyObject *of, PyObject *oc, PyObject *ort, PyObject *osr, const double geom[4],
                      PyObject *const traj[4], PyObject *oref, PyObject *orays, scene *sc) {
    Py_buffer *bf = take(s, of, "frames", "f", 3, 0);
    if (!bf) return 0;
    Py_ssize_t T = bf->shape[0], H = bf->shape[1], W = bf->shape[2];
    if (H < 2 || W < 2) { PyErr_SetString(PyExc_ValueError, "frames must be at least 2 x 2 pixels"); return 0; }
    if (H > INT_MAX / W) { /* the warps index a frame's pixels in int */
        PyErr_Format(PyExc_ValueError, "frames of %zd x %zd pixels are too large (at most %d pixels)", H, W, INT_MAX);
        return 0;
    }
    Py_buffer *bc = take(s, oc, "covered", "?B", 1, 0);
    if (!bc || !shape_is(bc, "covered", T, 0, 0, 0)) return 0;
    Py_buffer *brt = take(s, ort, "row_time_s", "d", 2, 0);
    if (!brt || !shape_is(brt, "row_time_s", T, H, 0, 0)) return 0;
    Py_buffer *bsr = take(s, osr, "sensor_rows", "d", 1, 0);
    if (!bsr || !shape_is(bsr, "sensor_rows", H, 0, 0, 0)) return 0;
    if (!fill_traj(s, traj[0], traj[1], traj[2], traj[3], &sc->tr)) return 0;
    const void *rays;
    if (!optional(s, oref, "refs", "d", 2, T, 9, 0, &sc->refs) || !optional(s, orays, "rays", "f", 3, H, W, 3, &rays))
        return 0;
    ht_camera cam = {(size_t)W, (size_t)H, geom[0], geom[1], geom[2], geom[3], bsr->buf,
                     rays ? HT_EQUIDISTANT : HT_PINHOLE, rays};
    sc->cam = cam;
    sc->frames = bf, sc->covered = bc, sc->row_time = brt;
    sc->T = T, sc->H = H, sc->W = W;
    return 1;
}

/* derot_pairs(frames, mask|None, covered, row_time_s, sensor_rows, cx, cy, ifov_x, ifov_y,
 *             knots, quat, rate_c, angle_c, method, normalize, p0, p1, u_int, v_int, field|None,
 *             halves|None, refs|None, rays|None): rays (H, W, 3) float32 for an equidistant camera */
static PyObject *py_derot_pairs(PyObject *self, PyObject *args) {
    PyObject *of, *om, *oc, *ort, *osr, *ok, *oq, *orc, *oac, *ou, *ov, *ofl, *oh = Py_None, *oref = Py_None;
    PyObject *orays = Py_None, *ort0 = Py_None;
    double cx, cy, ifx, ify;
    int method, normalize;
    Py_ssize_t p0, p1;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOddddOOOOiinnOOO|OOOO", &of, &om, &oc, &ort, &osr, &cx, &cy, &ifx, &ify, &ok, &oq,
                          &orc, &oac, &method, &normalize, &p0, &p1, &ou, &ov, &ofl, &oh, &oref, &orays, &ort0))
        return NULL;
    bufset s = {.n = 0};
    PyObject *ret = NULL;
    scene sc;
    const double geom[4] = {cx, cy, ifx, ify};
    PyObject *const traj[4] = {ok, oq, orc, oac};
    if (!take_scene(&s, of, oc, ort, osr, geom, traj, oref, orays, &sc)) goto done;
    Py_ssize_t T = sc.T, H = sc.H, W = sc.W;
    const unsigned char *mask = NULL;
    if (om != Py_None) {
        Py_buffer *bm = take(&s, om, "mask", "?B", 3, 0);
        if (!bm || !shape_is(bm, "mask", T, H, W, 0)) goto done;
        mask = bm->buf;
    }
    if (p0 < 0 || p1 < p0 || p1 > T - 1) {
        PyErr_Format(PyExc_ValueError, "pairs [%zd, %zd) do not lie in [0, %zd)", p0, p1, T - 1);
        goto done;
    }
    Py_ssize_t P = p1 - p0;
    Py_buffer *bu = take(&s, ou, "u_int", "d", 1, 1);
    if (!bu || !shape_is(bu, "u_int", P, 0, 0, 0)) goto done;
    Py_buffer *bv = take(&s, ov, "v_int", "d", 1, 1);
    if (!bv || !shape_is(bv, "v_int", P, 0, 0, 0)) goto done;
    float *field = NULL;
    if (ofl != Py_None) {
        Py_buffer *bfl = take(&s, ofl, "field", "f", 4, 1);
        if (!bfl || !shape_is(bfl, "field", P, H - 1, W - 1, 2)) goto done;
        field = bfl->buf;
    }
    double *halves = NULL;
    if (oh != Py_None) {
        Py_buffer *bh = take(&s, oh, "halves", "d", 2, 1);
        if (!bh || !shape_is(bh, "halves", P, 4, 0, 0)) goto done;
        halves = bh->buf;
    }
    const void *ref_t;
    if (!optional(&s, ort0, "ref_time_s", "d", 1, T, 0, 0, &ref_t)) goto done;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = ht_derot_pairs_f32(&sc.cam, &sc.tr, sc.frames->buf, mask, sc.covered->buf, sc.row_time->buf, (size_t)p0,
                            (size_t)p1, method, normalize, bu->buf, bv->buf, field, halves, sc.refs, ref_t);
    Py_END_ALLOW_THREADS
    if (rc == -1) { PyErr_NoMemory(); goto done; }
    if (rc != 0) {
        PyErr_Format(PyExc_ValueError,
                     "derot_pairs: bad method %d or normalize %d (halves: L2 or plain only; refs and rays: exact only)", method,
                     normalize);
        goto done;
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    release_all(&s);
    return ret;
}

/* warp_frames(frames, covered, row_time_s, sensor_rows, cx, cy, ifov_x, ifov_y, knots, quat, rate_c,
 *             angle_c, method, f0, f1, ref_time_s, refs|None, rays|None, out, valid): each frame of
 *             [f0, f1) in its reference (see derot.h); out and valid hold f1 - f0 frames */
static PyObject *py_warp_frames(PyObject *self, PyObject *args) {
    PyObject *of, *oc, *ort, *osr, *ok, *oq, *orc, *oac, *ort0, *oref, *orays, *oo, *ov;
    double cx, cy, ifx, ify;
    int method;
    Py_ssize_t f0, f1;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOddddOOOOinnOOOOO", &of, &oc, &ort, &osr, &cx, &cy, &ifx, &ify, &ok, &oq, &orc,
                          &oac, &method, &f0, &f1, &ort0, &oref, &orays, &oo, &ov))
        return NULL;
    bufset s = {.n = 0};
    PyObject *ret = NULL;
    scene sc;
    const double geom[4] = {cx, cy, ifx, ify};
    PyObject *const traj[4] = {ok, oq, orc, oac};
    if (!take_scene(&s, of, oc, ort, osr, geom, traj, oref, orays, &sc)) goto done;
    Py_ssize_t T = sc.T, H = sc.H, W = sc.W;
    if (f0 < 0 || f1 < f0 || f1 > T) {
        PyErr_Format(PyExc_ValueError, "frames [%zd, %zd) do not lie in [0, %zd)", f0, f1, T);
        goto done;
    }
    Py_buffer *bt0 = take(&s, ort0, "ref_time_s", "d", 1, 0);
    if (!bt0 || !shape_is(bt0, "ref_time_s", T, 0, 0, 0)) goto done;
    Py_buffer *bo = take(&s, oo, "out", "f", 3, 1);
    if (!bo || !shape_is(bo, "out", f1 - f0, H, W, 0)) goto done;
    Py_buffer *bv = take(&s, ov, "valid", "?B", 3, 1);
    if (!bv || !shape_is(bv, "valid", f1 - f0, H, W, 0)) goto done;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = ht_warp_frames_f32(&sc.cam, &sc.tr, sc.frames->buf, sc.covered->buf, sc.row_time->buf, bt0->buf, sc.refs,
                            (size_t)f0, (size_t)f1, method, bo->buf, bv->buf);
    Py_END_ALLOW_THREADS
    if (rc == -1) { PyErr_NoMemory(); goto done; }
    if (rc != 0) {
        PyErr_Format(PyExc_ValueError, "warp_frames: bad method %d (refs and rays: exact only)", method);
        goto done;
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    release_all(&s);
    return ret;
}

/* traj_matrices(knots, quat, rate_c, angle_c, t, out): out (m, 3, 3) = R(t), as the kernel computes it. */
static PyObject *py_traj_matrices(PyObject *self, PyObject *args) {
    PyObject *ok, *oq, *orc, *oac, *ot, *oo;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOO", &ok, &oq, &orc, &oac, &ot, &oo)) return NULL;
    bufset s = {.n = 0};
    PyObject *ret = NULL;
    ht_trajectory tr;
    if (!fill_traj(&s, ok, oq, orc, oac, &tr)) goto done;
    Py_buffer *bt = take(&s, ot, "t", "d", 1, 0);
    if (!bt) goto done;
    Py_buffer *bo = take(&s, oo, "out", "d", 3, 1);
    if (!bo || !shape_is(bo, "out", bt->shape[0], 3, 3, 0)) goto done;
    Py_BEGIN_ALLOW_THREADS
    ht_traj_matrices(&tr, bt->buf, (size_t)bt->shape[0], bo->buf);
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    release_all(&s);
    return ret;
}

/* traj_build(x, w, quat, rate_c, angle_c): a trajectory from gyro samples (see derot.h). */
static PyObject *py_traj_build(PyObject *self, PyObject *args) {
    PyObject *ox, *ow, *oq, *orc, *oac;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOO", &ox, &ow, &oq, &orc, &oac)) return NULL;
    bufset s = {.n = 0};
    PyObject *ret = NULL;
    Py_buffer *bx = take(&s, ox, "x", "d", 1, 0);
    if (!bx) goto done;
    Py_ssize_t n = bx->shape[0];
    if (n < 4) { PyErr_Format(PyExc_ValueError, "traj_build needs at least 4 samples; got %zd", n); goto done; }
    Py_buffer *bw = take(&s, ow, "w", "d", 2, 0);
    if (!bw || !shape_is(bw, "w", n, 3, 0, 0)) goto done;
    Py_buffer *bq = take(&s, oq, "quat", "d", 2, 1);
    if (!bq || !shape_is(bq, "quat", n, 4, 0, 0)) goto done;
    Py_buffer *br = take(&s, orc, "rate_c", "d", 3, 1);
    if (!br || !shape_is(br, "rate_c", 4, n - 1, 3, 0)) goto done;
    Py_buffer *ba = take(&s, oac, "angle_c", "d", 3, 1);
    if (!ba || !shape_is(ba, "angle_c", 5, n - 1, 3, 0)) goto done;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = ht_traj_build((size_t)n, bx->buf, bw->buf, bq->buf, br->buf, ba->buf);
    Py_END_ALLOW_THREADS
    if (rc == -1) { PyErr_NoMemory(); goto done; }
    ret = Py_None;
    Py_INCREF(ret);
done:
    release_all(&s);
    return ret;
}

static PyMethodDef methods[] = {
    {"emd_pairs", py_emd_pairs, METH_VARARGS, "EMD field of frame pairs (see emd.h)."},
    {"emd_integrate", py_emd_integrate, METH_VARARGS, "Fused EMD and integration (see emd.h)."},
    {"derot_pairs", py_derot_pairs, METH_VARARGS, "Fused derotation, masked EMD and integration (see derot.h)."},
    {"warp_frames", py_warp_frames, METH_VARARGS, "Frames derotated into their references (see derot.h)."},
    {"traj_build", py_traj_build, METH_VARARGS, "Trajectory from gyro samples (see derot.h)."},
    {"traj_matrices", py_traj_matrices, METH_VARARGS, "Orientation matrices of a trajectory (see derot.h)."},
    {NULL, NULL, 0, NULL},
};


static struct PyModuleDef moduledef = {PyModuleDef_HEAD_INIT, "_emdcore", NULL, -1, methods};

PyMODINIT_FUNC PyInit__emdcore(void) { return PyModule_Create(&moduledef); }
