/* CPython binding of the portable core (all Python-specific code lives here). */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include "emd.h"

static int get_buf(PyObject *obj, Py_buffer *view, const char *name, const char *fmt, int writable) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) return -1;
    if (strcmp(view->format, fmt) != 0) {
        PyErr_Format(PyExc_ValueError, "%s must have buffer format '%s'; got '%s'", name, fmt, view->format);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* emd_pairs(f0, f1, u, v): f0, f1 float32 C-contiguous (P, H, W); u, v float32 (P, H-1, W-1). */
static PyObject *py_emd_pairs(PyObject *self, PyObject *args) {
    PyObject *o0, *o1, *ou, *ov;
    Py_buffer b0, b1, bu, bv;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOO", &o0, &o1, &ou, &ov)) return NULL;
    if (get_buf(o0, &b0, "frames0", "f", 0) < 0) return NULL;
    if (get_buf(o1, &b1, "frames1", "f", 0) < 0) { PyBuffer_Release(&b0); return NULL; }
    if (get_buf(ou, &bu, "u", "f", 1) < 0) { PyBuffer_Release(&b0); PyBuffer_Release(&b1); return NULL; }
    if (get_buf(ov, &bv, "v", "f", 1) < 0) {
        PyBuffer_Release(&b0); PyBuffer_Release(&b1); PyBuffer_Release(&bu); return NULL;
    }
    PyObject *ret = NULL;
    if (b0.ndim != 3 || b1.ndim != 3 || bu.ndim != 3 || bv.ndim != 3) {
        PyErr_SetString(PyExc_ValueError, "emd_pairs expects 3-dimensional buffers");
    } else {
        Py_ssize_t P = b0.shape[0], H = b0.shape[1], W = b0.shape[2];
        if (b1.shape[0] != P || b1.shape[1] != H || b1.shape[2] != W || H < 2 || W < 2 ||
            bu.shape[0] != P || bu.shape[1] != H - 1 || bu.shape[2] != W - 1 ||
            bv.shape[0] != P || bv.shape[1] != H - 1 || bv.shape[2] != W - 1) {
            PyErr_SetString(PyExc_ValueError, "emd_pairs: buffer shapes disagree");
        } else {
            Py_BEGIN_ALLOW_THREADS
            ht_emd_pairs_f32(b0.buf, b1.buf, (size_t)P, (size_t)H, (size_t)W, bu.buf, bv.buf);
            Py_END_ALLOW_THREADS
            ret = Py_None;
            Py_INCREF(ret);
        }
    }
    PyBuffer_Release(&b0); PyBuffer_Release(&b1); PyBuffer_Release(&bu); PyBuffer_Release(&bv);
    return ret;
}

/* emd_integrate(f0, f1, u_int, v_int): u_int, v_int float64 (P,). */
static PyObject *py_emd_integrate(PyObject *self, PyObject *args) {
    PyObject *o0, *o1, *ou, *ov;
    Py_buffer b0, b1, bu, bv;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOO", &o0, &o1, &ou, &ov)) return NULL;
    if (get_buf(o0, &b0, "frames0", "f", 0) < 0) return NULL;
    if (get_buf(o1, &b1, "frames1", "f", 0) < 0) { PyBuffer_Release(&b0); return NULL; }
    if (get_buf(ou, &bu, "u_int", "d", 1) < 0) { PyBuffer_Release(&b0); PyBuffer_Release(&b1); return NULL; }
    if (get_buf(ov, &bv, "v_int", "d", 1) < 0) {
        PyBuffer_Release(&b0); PyBuffer_Release(&b1); PyBuffer_Release(&bu); return NULL;
    }
    PyObject *ret = NULL;
    if (b0.ndim != 3 || b1.ndim != 3 || bu.ndim != 1 || bv.ndim != 1) {
        PyErr_SetString(PyExc_ValueError, "emd_integrate expects (P, H, W) frames and (P,) outputs");
    } else {
        Py_ssize_t P = b0.shape[0], H = b0.shape[1], W = b0.shape[2];
        if (b1.shape[0] != P || b1.shape[1] != H || b1.shape[2] != W || H < 2 || W < 2 ||
            bu.shape[0] != P || bv.shape[0] != P) {
            PyErr_SetString(PyExc_ValueError, "emd_integrate: buffer shapes disagree");
        } else {
            Py_BEGIN_ALLOW_THREADS
            ht_emd_integrate_f32(b0.buf, b1.buf, (size_t)P, (size_t)H, (size_t)W, bu.buf, bv.buf);
            Py_END_ALLOW_THREADS
            ret = Py_None;
            Py_INCREF(ret);
        }
    }
    PyBuffer_Release(&b0); PyBuffer_Release(&b1); PyBuffer_Release(&bu); PyBuffer_Release(&bv);
    return ret;
}

static PyMethodDef methods[] = {
    {"emd_pairs", py_emd_pairs, METH_VARARGS, "EMD field of frame pairs (see emd.h)."},
    {"emd_integrate", py_emd_integrate, METH_VARARGS, "Fused EMD and integration (see emd.h)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moduledef = {PyModuleDef_HEAD_INIT, "_emdcore", NULL, -1, methods};

PyMODINIT_FUNC PyInit__emdcore(void) { return PyModule_Create(&moduledef); }
