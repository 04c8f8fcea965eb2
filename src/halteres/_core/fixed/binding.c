/* CPython binding of the fixed-point core (all Python-specific code lives here). */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include "ht_fixed.h"

#define N_OUT 17 /* int64 fields per result, the order of halteres.fixed.RESULT_FIELDS */

static int get_buf(PyObject *obj, Py_buffer *view, const char *name, const char *fmt, int ndim, int writable) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) return -1;
    /* numpy names int64 'l' where long has 64 bits */
    int same = strcmp(view->format, fmt) == 0 || (fmt[0] == 'q' && strcmp(view->format, "l") == 0 && view->itemsize == 8);
    if (!same || view->ndim != ndim) {
        PyErr_Format(PyExc_ValueError, "%s must be a %d-d buffer of format '%s'; got %d-d '%s'", name, ndim, fmt,
                     view->ndim, view->format);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static void ht_fx_pack_result(const ht_fx_result *r, int64_t *o) {
    o[0] = r->frame;
    o[1] = r->u_sum;
    o[2] = r->v_sum;
    o[3] = r->u_left;
    o[4] = r->u_right;
    o[5] = r->v_left;
    o[6] = r->v_right;
    o[7] = (int64_t)r->u_sq;
    o[8] = (int64_t)r->v_sq;
    o[9] = r->u_l2_q16;
    o[10] = r->v_l2_q16;
    o[11] = r->n_u;
    o[12] = r->n_v;
    o[13] = r->u_px_q16;
    o[14] = r->u_csum;
    o[15] = r->u_ra;
    o[16] = r->u_rb;
}

/* run(config i32[15], kinds u8[E], stamps u32[E], gyro i16[N,3], rownum i32[R], pixels u8[R,W], out i64[P,17])
 * -> (results written, frames dropped, gyro samples refused). Event e is a gyro sample (kind 0) or a
 * row (kind 1); each kind takes the next entry of its arrays. */
static PyObject *py_run(PyObject *self, PyObject *args) {
    PyObject *objs[7];
    Py_buffer b[7];
    static const char *names[7] = {"config", "kinds", "stamps", "gyro", "rownum", "pixels", "out"};
    static const char *fmts[7] = {"i", "B", "I", "h", "i", "B", "q"};
    static const int ndims[7] = {1, 1, 1, 2, 1, 2, 2};
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOO", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4], &objs[5], &objs[6]))
        return NULL;
    int got = 0;
    for (; got < 7; got++)
        if (get_buf(objs[got], &b[got], names[got], fmts[got], ndims[got], got == 6) < 0) break;
    PyObject *ret = NULL;
    if (got == 7) {
        Py_ssize_t E = b[1].shape[0], N = b[3].shape[0], R = b[4].shape[0], P = b[6].shape[0];
        if (b[0].shape[0] != HT_FX_CONFIG_WORDS || b[2].shape[0] != E || b[3].shape[1] != 3 ||
            b[5].shape[0] != R || b[5].shape[1] != HT_FX_W || b[6].shape[1] != N_OUT) {
            PyErr_SetString(PyExc_ValueError, "run: buffer shapes disagree");
        } else {
            ht_fx_state *st = PyMem_Malloc(sizeof *st);
            if (!st) {
                PyErr_NoMemory();
            } else {
                const int32_t *c = b[0].buf;
                ht_fx_config cfg = {{c[0], c[1], c[2]}, c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10], c[11], c[12], c[13], c[14]};
                int rc = ht_fx_init(st, &cfg);
                if (rc != HT_FX_OK) {
                    PyErr_SetString(PyExc_ValueError, "run: configuration out of range (ht_fx_init refused it)");
                } else {
                    const uint8_t *kinds = b[1].buf, *pix = b[5].buf;
                    const uint32_t *stamps = b[2].buf;
                    const int16_t *gyro = b[3].buf;
                    const int32_t *rownum = b[4].buf;
                    int64_t *out = b[6].buf;
                    Py_ssize_t gi = 0, ri = 0, pi = 0, refused = 0, ok = 1;
                    Py_BEGIN_ALLOW_THREADS
                    for (Py_ssize_t e = 0; e < E && ok; e++) {
                        int r;
                        if (kinds[e] == 0 && gi < N) {
                            r = ht_fx_gyro(st, stamps[e], gyro + 3 * gi++);
                        } else if (kinds[e] == 1 && ri < R) {
                            r = ht_fx_row(st, rownum[ri], stamps[e], pix + HT_FX_W * ri);
                            ri++;
                        } else {
                            ok = 0;
                            break;
                        }
                        if (r == HT_FX_ETIME) refused++;
                        if (r == HT_FX_RESULT) {
                            if (pi >= P) { ok = 0; break; }
                            ht_fx_pack_result(&st->result, out + N_OUT * pi++);
                        }
                    }
                    Py_END_ALLOW_THREADS
                    if (!ok)
                        PyErr_SetString(PyExc_ValueError, "run: events ask for more samples, rows or results than given");
                    else
                        ret = Py_BuildValue("nIn", pi, (unsigned)st->frames_bad, refused);
                }
                PyMem_Free(st);
            }
        }
    }
    for (int i = 0; i < got; i++) PyBuffer_Release(&b[i]);
    return ret;
}

static PyObject *py_sincos(PyObject *self, PyObject *args) {
    unsigned long bam;
    int32_t s, c;
    (void)self;
    if (!PyArg_ParseTuple(args, "k", &bam)) return NULL;
    ht_fx_sincos((uint32_t)bam, &s, &c);
    return Py_BuildValue("ii", (int)s, (int)c);
}

static PyObject *py_isqrt64(PyObject *self, PyObject *args) {
    unsigned long long x;
    (void)self;
    if (!PyArg_ParseTuple(args, "K", &x)) return NULL;
    return PyLong_FromUnsignedLong(ht_fx_isqrt64((uint64_t)x));
}

static PyObject *py_sizes(PyObject *self, PyObject *args) {
    (void)self;
    (void)args;
    return Py_BuildValue("{s:n,s:i,s:i,s:i}", "state_bytes", (Py_ssize_t)sizeof(ht_fx_state), "width", HT_FX_W,
                         "height", HT_FX_H, "ring", HT_FX_RING);
}

static PyMethodDef methods[] = {
    {"run", py_run, METH_VARARGS, "Feed an event stream through the fixed-point core."},
    {"sincos", py_sincos, METH_VARARGS, "sin, cos (Q16) of a binary angle."},
    {"isqrt64", py_isqrt64, METH_VARARGS, "floor(sqrt(x)) of a uint64."},
    {"sizes", py_sizes, METH_NOARGS, "Compiled dimensions and the state's size."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moddef = {PyModuleDef_HEAD_INIT, "_fixedcore", "The halteres fixed-point core.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__fixedcore(void) { return PyModule_Create(&moddef); }
