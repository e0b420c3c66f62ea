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
#include <stdint.h>
#include <string.h>
#ifdef __SSE2__
#include <emmintrin.h>
#endif

static int is_float32(const Py_buffer *b) {
    return b->itemsize == 4 && b->format != NULL && (strcmp(b->format, "f") == 0 || strcmp(b->format, "<f") == 0
                                                     || strcmp(b->format, "=f") == 0);
}

/* The bytes [lo, hi) a strided buffer can touch. */
static void extent(const Py_buffer *b, uintptr_t *lo, uintptr_t *hi) {
    intptr_t first = 0, last = 0;
    for (int i = 0; i < b->ndim; i++) {
        if (b->shape[i] == 0) {
            *lo = *hi = (uintptr_t)b->buf;
            return;
        }
        intptr_t span = (intptr_t)(b->shape[i] - 1) * (b->strides ? b->strides[i] : 0);
        if (span < 0) first += span; else last += span;
    }
    *lo = (uintptr_t)b->buf + first;
    *hi = (uintptr_t)b->buf + last + b->itemsize;
}

/* Every float is read and written as an aligned float (and streamed in 16-byte stores once
 * aligned), and the output must not overwrite input still to be read: both are checked, not
 * assumed, since a caller can hand any buffers over. */
static int aligned_apart(const Py_buffer *src, const Py_buffer *dst) {
    if (((uintptr_t)src->buf & 3) || ((uintptr_t)dst->buf & 3)) return 0;
    for (int i = 0; i < dst->ndim; i++)
        if (dst->strides && (dst->strides[i] & 3)) return 0;
    uintptr_t slo, shi, dlo, dhi;
    extent(src, &slo, &shi);
    extent(dst, &dlo, &dhi);
    return shi <= dlo || dhi <= slo || slo == shi || dlo == dhi;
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
    if (!aligned_apart(src, dst)) {
        PyBuffer_Release(src);
        PyBuffer_Release(dst);
        PyErr_SetString(PyExc_ValueError, "src and dst must be 4-byte aligned float32 buffers that do not overlap");
        return -1;
    }
    return 0;
}

/* Whether none of p[0..n) is inf or NaN (exponent bits all set); an OR of integer tests, which
 * the compiler vectorises where a float reduction would stay in order. */
static int all_finite(const float *p, Py_ssize_t n) {
    uint32_t bad = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        uint32_t u;
        memcpy(&u, p + i, sizeof u);
        bad |= (u & 0x7f800000u) == 0x7f800000u;
    }
    return !bad;
}

/* One frame's row: dst[v, r] = src_r[v] for v < n; the common case (a row of an [F, V, 3]
 * C-ordered array: 3 floats, 4 bytes apart) gets a plain loop. */
static void store_row(char *row, Py_ssize_t s1, Py_ssize_t s2, const float *x, const float *y, const float *z,
                      Py_ssize_t n) {
    if (s1 == 12 && s2 == 4) {
        float *o = (float *)row;
        Py_ssize_t v = 0;
#ifdef __SSE2__
        /* Streaming stores, 4 vertices (3 vectors) at a time once 16-byte aligned: the output is
         * written once and not read back here, so its lines need not be read in first. */
        for (; v < n && ((uintptr_t)(o + 3 * v) & 15); v++) {
            o[3 * v] = x[v];
            o[3 * v + 1] = y[v];
            o[3 * v + 2] = z[v];
        }
        for (; v + 4 <= n; v += 4) {
            const __m128 X = _mm_loadu_ps(x + v), Y = _mm_loadu_ps(y + v), Z = _mm_loadu_ps(z + v);
            const __m128 t0 = _mm_unpacklo_ps(X, Y), t1 = _mm_unpackhi_ps(X, Y); /* x0 y0 x1 y1, x2 y2 x3 y3 */
            const __m128 m = _mm_shuffle_ps(Z, t0, _MM_SHUFFLE(2, 2, 0, 0));      /* z0 z0 x1 x1 */
            const __m128 p = _mm_shuffle_ps(t0, Z, _MM_SHUFFLE(1, 1, 3, 3));      /* y1 y1 z1 z1 */
            const __m128 q = _mm_shuffle_ps(Z, t1, _MM_SHUFFLE(2, 2, 2, 2));      /* z2 z2 x3 x3 */
            const __m128 r = _mm_shuffle_ps(t1, Z, _MM_SHUFFLE(3, 3, 3, 3));      /* y3 y3 z3 z3 */
            _mm_stream_ps(o + 3 * v, _mm_shuffle_ps(t0, m, _MM_SHUFFLE(2, 0, 1, 0)));     /* x0 y0 z0 x1 */
            _mm_stream_ps(o + 3 * v + 4, _mm_shuffle_ps(p, t1, _MM_SHUFFLE(1, 0, 2, 0))); /* y1 z1 x2 y2 */
            _mm_stream_ps(o + 3 * v + 8, _mm_shuffle_ps(q, r, _MM_SHUFFLE(2, 0, 2, 0)));  /* z2 x3 y3 z3 */
        }
#endif
        for (; v < n; v++) {
            o[3 * v] = x[v];
            o[3 * v + 1] = y[v];
            o[3 * v + 2] = z[v];
        }
        return;
    }
    for (Py_ssize_t v = 0; v < n; v++) {
        char *p = row + v * s1;
        *(float *)p = x[v];
        *(float *)(p + s2) = y[v];
        *(float *)(p + 2 * s2) = z[v];
    }
}

#define RUN 256 /* vertices at a time; normals are first normalised into contiguous scratch
                     * rows, a loop that vectorises */

/* put (unit 0) and put_unit (unit 1): one pass over the block, row by row. */
static PyObject *interleave(PyObject *args, int unit) {
    Py_buffer src, dst;
    float tiny = 0.0f;
    if (get_pair(args, &src, &dst, &tiny, unit) < 0) return NULL;
    const Py_ssize_t fc = dst.shape[0], vb = dst.shape[1];
    const float *x = (const float *)src.buf, *y = x + fc * vb, *z = y + fc * vb;
    int finite; /* of the input: a unit vector is finite where its input is */
    Py_BEGIN_ALLOW_THREADS
    finite = all_finite(x, 3 * fc * vb);
    float ux[RUN], uy[RUN], uz[RUN];
    for (Py_ssize_t f = 0; f < fc; f++) {
        char *row = (char *)dst.buf + f * dst.strides[0];
        for (Py_ssize_t v0 = 0; v0 < vb; v0 += RUN) {
            const Py_ssize_t n = vb - v0 < RUN ? vb - v0 : RUN;
            const float *a = x + f * vb + v0, *b = y + f * vb + v0, *c = z + f * vb + v0;
            if (unit) {
                for (Py_ssize_t i = 0; i < n; i++) {
                    float l = a[i] * a[i];
                    l = l + b[i] * b[i];
                    l = l + c[i] * c[i];
                    l = (l < tiny) ? tiny : l; /* as np.maximum: NaN stays NaN; a zero normal stays zero */
                    l = sqrtf(l);
                    ux[i] = a[i] / l;
                    uy[i] = b[i] / l;
                    uz[i] = c[i] / l;
                }
                a = ux, b = uy, c = uz;
            }
            store_row(row + v0 * dst.strides[1], dst.strides[1], dst.strides[2], a, b, c, n);
        }
    }
#ifdef __SSE2__
    _mm_sfence(); /* streaming stores are weakly ordered: done before another thread looks */
#endif
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&src);
    PyBuffer_Release(&dst);
    return PyBool_FromLong(finite);
}

static PyObject *put(PyObject *self, PyObject *args) { return interleave(args, 0); }

static PyObject *put_unit(PyObject *self, PyObject *args) { return interleave(args, 1); }

static PyMethodDef methods[] = {
    {"put", put, METH_VARARGS,
     "put(src [3, F, V] float32, dst [F, V, 3] float32): dst[f, v, r] = src[r, f, v]; True if src is all finite"},
    {"put_unit", put_unit, METH_VARARGS,
     "put_unit(src, dst, tiny): the same with each (x, y, z) divided by sqrt(max(x*x + y*y + z*z, tiny))"
     "; True if src is all finite"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_interleave", NULL, -1, methods};

PyMODINIT_FUNC PyInit__interleave(void) { return PyModule_Create(&module); }
