/* The kernel's epilogue in one pass (optional: gltfbake.kernel falls back to numpy, with the
 * same bytes, when this module is not built).
 *
 * The BLAS products give each block's result as three planes [3, frames, vertices]; the output
 * is [frames, vertices, 3].  numpy interleaves them with three strided copies (and normalises
 * normals in four more passes); here each output element is written once.  Built without
 * floating-point contraction (-ffp-contract=off), so every operation rounds as numpy's
 * separate ufuncs do: (x*x + y*y) + z*z, max with tiny, sqrt, divide.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

static int is_float32(const Py_buffer *b) {
    return b->itemsize == 4 && b->format != NULL && (strcmp(b->format, "f") == 0 || strcmp(b->format, "<f") == 0
                                                     || strcmp(b->format, "=f") == 0);
}

/* src: C-contiguous float32 [3, fc, vb]; dst: writable float32 [fc, vb, 3], any strides. */
static int get_pair(PyObject *args, Py_buffer *src, Py_buffer *dst, float *tiny, int with_tiny) {
    PyObject *s, *d;
    if (with_tiny) {
        if (!PyArg_ParseTuple(args, "OOf", &s, &d, tiny)) return -1;
    } else if (!PyArg_ParseTuple(args, "OO", &s, &d)) {
        return -1;
    }
    if (PyObject_GetBuffer(s, src, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    if (PyObject_GetBuffer(d, dst, PyBUF_STRIDES | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(src);
        return -1;
    }
    if (!is_float32(src) || !is_float32(dst) || src->ndim != 3 || dst->ndim != 3 || src->shape[0] != 3
        || dst->shape[2] != 3 || src->shape[1] != dst->shape[0] || src->shape[2] != dst->shape[1]) {
        PyBuffer_Release(src);
        PyBuffer_Release(dst);
        PyErr_SetString(PyExc_ValueError, "expected float32 src [3, F, V] (C order) and dst [F, V, 3]");
        return -1;
    }
    return 0;
}

static PyObject *put(PyObject *self, PyObject *args) {
    Py_buffer src, dst;
    float tiny;
    if (get_pair(args, &src, &dst, &tiny, 0) < 0) return NULL;
    const Py_ssize_t fc = dst.shape[0], vb = dst.shape[1];
    const Py_ssize_t s0 = dst.strides[0], s1 = dst.strides[1], s2 = dst.strides[2];
    const float *x = (const float *)src.buf, *y = x + fc * vb, *z = y + fc * vb;
    char *base = (char *)dst.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t f = 0; f < fc; f++) {
        char *row = base + f * s0;
        const Py_ssize_t o = f * vb;
        for (Py_ssize_t v = 0; v < vb; v++) {
            char *p = row + v * s1;
            *(float *)p = x[o + v];
            *(float *)(p + s2) = y[o + v];
            *(float *)(p + 2 * s2) = z[o + v];
        }
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&src);
    PyBuffer_Release(&dst);
    Py_RETURN_NONE;
}

static PyObject *put_unit(PyObject *self, PyObject *args) {
    Py_buffer src, dst;
    float tiny;
    if (get_pair(args, &src, &dst, &tiny, 1) < 0) return NULL;
    const Py_ssize_t fc = dst.shape[0], vb = dst.shape[1];
    const Py_ssize_t s0 = dst.strides[0], s1 = dst.strides[1], s2 = dst.strides[2];
    const float *x = (const float *)src.buf, *y = x + fc * vb, *z = y + fc * vb;
    char *base = (char *)dst.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t f = 0; f < fc; f++) {
        char *row = base + f * s0;
        const Py_ssize_t o = f * vb;
        for (Py_ssize_t v = 0; v < vb; v++) {
            const float a = x[o + v], b = y[o + v], c = z[o + v];
            float l = a * a;
            l = l + b * b;
            l = l + c * c;
            l = (l < tiny) ? tiny : l; /* as np.maximum: NaN stays NaN; a zero normal stays zero */
            l = sqrtf(l);
            char *p = row + v * s1;
            *(float *)p = a / l;
            *(float *)(p + s2) = b / l;
            *(float *)(p + 2 * s2) = c / l;
        }
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&src);
    PyBuffer_Release(&dst);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"put", put, METH_VARARGS, "put(src [3, F, V] float32, dst [F, V, 3] float32): dst[f, v, r] = src[r, f, v]"},
    {"put_unit", put_unit, METH_VARARGS,
     "put_unit(src, dst, tiny): the same with each (x, y, z) divided by sqrt(max(x*x + y*y + z*z, tiny))"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_interleave", NULL, -1, methods};

PyMODINIT_FUNC PyInit__interleave(void) { return PyModule_Create(&module); }
