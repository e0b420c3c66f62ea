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
#include "_ryu.h"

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

/* Whether two buffers share no byte. */
static int apart(const Py_buffer *a, const Py_buffer *b) {
    uintptr_t alo, ahi, blo, bhi;
    extent(a, &alo, &ahi);
    extent(b, &blo, &bhi);
    return ahi <= blo || bhi <= alo || alo == ahi || blo == bhi;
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

/* Dual-quaternion skinning's epilogue (gltfbake/dqs.py, _apply and the scatter after it): for
 * each frame f and vertex k of a group, normalise the blended dual quaternion, make its dual
 * part orthogonal to its real part, and apply it to the vertex's point (and unit normal),
 * writing out_pos[f, idx[k]].  Every operation in the order the numpy path does them, without
 * contraction: the same float32 bytes.
 *
 * A frame's vertices are worked DQ_RUN at a time into contiguous scratch rows, a loop of
 * independent lanes the compiler vectorises (IEEE add, multiply, divide and square root give
 * the same bits four or eight lanes wide as one), then scattered to their rows of the output. */
#define DQ_RUN 256

typedef struct {
    const float *b[8]; /* the blend's eight planes at this frame and run */
    const float *p[3], *n[3]; /* the points' (and normals') three planes */
} dq_in;

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__) && defined(__GLIBC__)
#define DQ_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define DQ_CLONES
#endif

/* One run of n <= DQ_RUN vertices: positions into o[0..2], unit normals into o[3..5] (when
 * the run has normals). */
DQ_CLONES static void dq_run(const dq_in *in, Py_ssize_t n, int has_n, float (*restrict o)[DQ_RUN]) {
    const float *restrict B0 = in->b[0], *restrict B1 = in->b[1], *restrict B2 = in->b[2], *restrict B3 = in->b[3];
    const float *restrict B4 = in->b[4], *restrict B5 = in->b[5], *restrict B6 = in->b[6], *restrict B7 = in->b[7];
    const float *restrict PX = in->p[0], *restrict PY = in->p[1], *restrict PZ = in->p[2];
    float *restrict ox = o[0], *restrict oy = o[1], *restrict oz = o[2];
    float *restrict qx = o[6], *restrict qy = o[7], *restrict qz = o[8], *restrict qw = o[9];
    for (Py_ssize_t i = 0; i < n; i++) {
        float x = B0[i], y = B1[i], z = B2[i], w = B3[i];
        float dx = B4[i], dy = B5[i], dz = B6[i], dw = B7[i];
        const float inv = 1.0f / sqrtf(((x * x + y * y) + z * z) + w * w);
        x *= inv, y *= inv, z *= inv, w *= inv, dx *= inv, dy *= inv, dz *= inv, dw *= inv;
        const float dot = ((x * dx + y * dy) + z * dz) + w * dw;
        dx -= dot * x, dy -= dot * y, dz -= dot * z, dw -= dot * w;
        const float tx = (w * dx - dw * x) + (y * dz - z * dy);
        const float ty = (w * dy - dw * y) + (z * dx - x * dz);
        const float tz = (w * dz - dw * z) + (x * dy - y * dx);
        const float px = PX[i], py = PY[i], pz = PZ[i];
        const float cx = y * pz - z * py, cy = z * px - x * pz, cz = x * py - y * px;
        float rx = px + 2.0f * (w * cx + (y * cz - z * cy));
        float ry = py + 2.0f * (w * cy + (z * cx - x * cz));
        float rz = pz + 2.0f * (w * cz + (x * cy - y * cx));
        ox[i] = rx + 2.0f * tx, oy[i] = ry + 2.0f * ty, oz[i] = rz + 2.0f * tz;
        qx[i] = x, qy[i] = y, qz[i] = z, qw[i] = w; /* the normalised rotation, for the normals */
    }
    if (!has_n) return;
    const float *restrict NX = in->n[0], *restrict NY = in->n[1], *restrict NZ = in->n[2];
    float *restrict mx_ = o[3], *restrict my_ = o[4], *restrict mz_ = o[5];
    for (Py_ssize_t i = 0; i < n; i++) {
        const float x = qx[i], y = qy[i], z = qz[i], w = qw[i];
        const float nx = NX[i], ny = NY[i], nz = NZ[i];
        const float cx = y * nz - z * ny, cy = z * nx - x * nz, cz = x * ny - y * nx;
        const float mx = nx + 2.0f * (w * cx + (y * cz - z * cy));
        const float my = ny + 2.0f * (w * cy + (z * cx - x * cz));
        const float mz = nz + 2.0f * (w * cz + (x * cy - y * cx));
        const float l = sqrtf((mx * mx + my * my) + mz * mz);
        const float len = l + (float)(l == 0.0f); /* a zero normal divides by 1 (l + 0 is l itself) */
        mx_[i] = mx / len, my_[i] = my / len, mz_[i] = mz / len;
    }
}

/* Scatter a run's three rows to out[f, idx[k], :]; the common case (idx consecutive, a C-ordered
 * output) is the kernel's interleaving store. */
static void dq_scatter(char *frame, Py_ssize_t s1, Py_ssize_t s2, const Py_ssize_t *idx, const float *x,
                       const float *y, const float *z, Py_ssize_t n) {
    if (n > 0 && idx[n - 1] - idx[0] == n - 1) { /* idx is increasing: a consecutive run */
        store_row(frame + idx[0] * s1, s1, s2, x, y, z, n);
        return;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        char *row = frame + idx[i] * s1;
        *(float *)row = x[i];
        *(float *)(row + s2) = y[i];
        *(float *)(row + 2 * s2) = z[i];
    }
}

static void release_all(Py_buffer **bufs, int count) {
    for (int i = 0; i < count; i++) PyBuffer_Release(bufs[i]);
}

/* Dual-quaternion skinning of whole groups (gltfbake/dqs.py, _Call.task): for groups g of one
 * primitive over one span of frames, each vertex's blend is the sum over the group's joints
 * u = 0, 1, ... in that order of table[c, f, column + u] * weight[u, k] (a float32 multiply and
 * an add each, as the numpy path's loop), then normalised and applied by dq_run and scattered
 * by dq_scatter, as before.  A group's joints are few (its vertices name them), so the blend is a short loop over
 * u of a loop over the run's vertices that the compiler vectorises; one call does what was a
 * matrix product and a call per group.
 *
 * table: float32 [8, F, C], any strides; groups: int64 [G, 5] (column, U, first vertex in idx,
 * vertices n, first weight); weights: float32 [W], a group's [U, n] row-major from its first;
 * idx: intp [Vt], each group's output rows, increasing; rest_p / rest_n: float32 [3, Vt] in idx's
 * order, or None: read from the output (after a linear first pass, the task's own cells);
 * out_pos / out_nrm: float32 [F, V, 3], any strides (out_nrm None: no normals). */
typedef struct {
    Py_buffer t, g, w, ix, rp, rn, pos, nrm;
    int has_rp, has_rn, has_n;
} dq_groups_args;

static int dq_groups_ok(const dq_groups_args *a) {
    const Py_buffer *t = &a->t, *g = &a->g;
    int ok = is_float32(t) && t->ndim == 3 && t->shape[0] == 8 && is_float32(&a->w) && a->w.ndim == 1
             && g->ndim == 2 && g->shape[1] == 5 && g->itemsize == 8 && a->ix.ndim == 1
             && a->ix.itemsize == (Py_ssize_t)sizeof(Py_ssize_t) && is_float32(&a->pos) && a->pos.ndim == 3
             && a->pos.shape[0] == t->shape[1] && a->pos.shape[2] == 3;
    for (int i = 0; ok && i < 3; i++) ok = (t->strides[i] & 3) == 0 && (a->pos.strides[i] & 3) == 0;
    /* the groups' rows and idx are read again while the output is written: apart from it too */
    ok = ok && aligned_apart(t, &a->pos) && aligned_apart(&a->w, &a->pos) && aligned_apart(g, &a->pos)
         && aligned_apart(&a->ix, &a->pos);
    const Py_ssize_t Vt = ok ? a->ix.shape[0] : 0;
    if (ok && a->has_rp)
        ok = is_float32(&a->rp) && a->rp.ndim == 2 && a->rp.shape[0] == 3 && a->rp.shape[1] == Vt
             && aligned_apart(&a->rp, &a->pos);
    if (ok && a->has_n) {
        ok = is_float32(&a->nrm) && a->nrm.ndim == 3 && a->nrm.shape[0] == t->shape[1] && a->nrm.shape[2] == 3
             && aligned_apart(t, &a->nrm) && aligned_apart(&a->w, &a->nrm) && aligned_apart(&a->pos, &a->nrm)
             && aligned_apart(g, &a->nrm) && aligned_apart(&a->ix, &a->nrm);
        for (int i = 0; ok && i < 3; i++) ok = (a->nrm.strides[i] & 3) == 0;
        if (ok && a->has_rp) ok = aligned_apart(&a->rp, &a->nrm);
        if (ok && a->has_rn)
            ok = is_float32(&a->rn) && a->rn.ndim == 2 && a->rn.shape[0] == 3 && a->rn.shape[1] == Vt
                 && aligned_apart(&a->rn, &a->nrm) && aligned_apart(&a->rn, &a->pos);
    }
    /* normals from the rest pose come with rest points: rest points alone mean no normals here */
    ok = ok && (a->has_n || !a->has_rn) && !(a->has_n && a->has_rp && !a->has_rn);
    const int64_t *G = ok ? (const int64_t *)g->buf : NULL;
    const Py_ssize_t *idx = (const Py_ssize_t *)a->ix.buf;
    const Py_ssize_t rows = ok ? a->pos.shape[1] : 0, nrows = ok && a->has_n ? a->nrm.shape[1] : 0;
    for (Py_ssize_t r = 0; ok && r < g->shape[0]; r++) {
        const int64_t col = G[5 * r], U = G[5 * r + 1], v0 = G[5 * r + 2], n = G[5 * r + 3], w0 = G[5 * r + 4];
        /* (each bound in a form that cannot overflow, whatever a caller's int64s) */
        ok = col >= 0 && col <= t->shape[2] && U >= 1 && U <= t->shape[2] - col && v0 >= 0 && v0 <= Vt && n >= 0
             && n <= Vt - v0 && w0 >= 0 && w0 <= a->w.shape[0] && (n == 0 || U <= (a->w.shape[0] - w0) / n);
        for (int64_t k = v0; ok && k < v0 + n; k++) {
            ok = idx[k] >= 0 && idx[k] < rows && (!a->has_n || idx[k] < nrows) && (k == v0 || idx[k] > idx[k - 1]);
        }
    }
    return ok;
}

/* Gather a run's three planes from out[f, idx[k], :] (the linear first pass's result). */
static void dq_gather(const char *frame, Py_ssize_t s1, Py_ssize_t s2, const Py_ssize_t *idx, float *x, float *y,
                      float *z, Py_ssize_t n) {
    for (Py_ssize_t i = 0; i < n; i++) {
        const char *row = frame + idx[i] * s1;
        x[i] = *(const float *)row, y[i] = *(const float *)(row + s2), z[i] = *(const float *)(row + 2 * s2);
    }
}

DQ_CLONES static void dq_blend(const char *tab, Py_ssize_t ts0, Py_ssize_t ts2, const float *W, Py_ssize_t n,
                               Py_ssize_t U, Py_ssize_t k0, Py_ssize_t m, float (*restrict bl)[DQ_RUN]) {
    for (int c = 0; c < 8; c++) {
        float *restrict acc = bl[c];
        const char *row = tab + c * ts0;
        const float t0 = *(const float *)row;
        const float *restrict w = W + k0;
        for (Py_ssize_t i = 0; i < m; i++) acc[i] = t0 * w[i];
        for (Py_ssize_t u = 1; u < U; u++) {
            const float tu = *(const float *)(row + u * ts2);
            const float *restrict wu = W + u * n + k0;
            for (Py_ssize_t i = 0; i < m; i++) acc[i] = acc[i] + tu * wu[i];
        }
    }
}

static int dq_groups_run(const dq_groups_args *a) {
    const Py_ssize_t F = a->t.shape[1], G = a->g.shape[0], Vt = a->ix.shape[0];
    const int64_t *Gr = (const int64_t *)a->g.buf;
    const Py_ssize_t *idx = (const Py_ssize_t *)a->ix.buf;
    const float *Wt = (const float *)a->w.buf;
    const float *RP = a->has_rp ? (const float *)a->rp.buf : NULL, *RN = a->has_rn ? (const float *)a->rn.buf : NULL;
    float bl[8][DQ_RUN], pts[6][DQ_RUN], o[10][DQ_RUN];
    int finite = 1;
    dq_in in;
    for (Py_ssize_t r = 0; r < G; r++) {
        const Py_ssize_t col = Gr[5 * r], U = Gr[5 * r + 1], v0 = Gr[5 * r + 2], n = Gr[5 * r + 3];
        const float *W = Wt + Gr[5 * r + 4];
        for (Py_ssize_t f = 0; f < F; f++) {
            const char *tab = (const char *)a->t.buf + f * a->t.strides[1] + col * a->t.strides[2];
            char *pf = (char *)a->pos.buf + f * a->pos.strides[0];
            char *nf = a->has_n ? (char *)a->nrm.buf + f * a->nrm.strides[0] : NULL;
            for (Py_ssize_t k0 = 0; k0 < n; k0 += DQ_RUN) {
                const Py_ssize_t m = n - k0 < DQ_RUN ? n - k0 : DQ_RUN;
                const Py_ssize_t *ik = idx + v0 + k0;
                dq_blend(tab, a->t.strides[0], a->t.strides[2], W, n, U, k0, m, bl);
                for (int c = 0; c < 8; c++) in.b[c] = bl[c];
                if (RP) {
                    for (int c = 0; c < 3; c++) in.p[c] = RP + c * Vt + v0 + k0;
                } else {
                    dq_gather(pf, a->pos.strides[1], a->pos.strides[2], ik, pts[0], pts[1], pts[2], m);
                    for (int c = 0; c < 3; c++) in.p[c] = pts[c];
                }
                if (a->has_n) {
                    if (RN) {
                        for (int c = 0; c < 3; c++) in.n[c] = RN + c * Vt + v0 + k0;
                    } else {
                        dq_gather(nf, a->nrm.strides[1], a->nrm.strides[2], ik, pts[3], pts[4], pts[5], m);
                        for (int c = 0; c < 3; c++) in.n[c] = pts[3 + c];
                    }
                }
                dq_run(&in, m, a->has_n, o);
                finite &= all_finite(o[0], m) & all_finite(o[1], m) & all_finite(o[2], m);
                dq_scatter(pf, a->pos.strides[1], a->pos.strides[2], ik, o[0], o[1], o[2], m);
                if (a->has_n) {
                    finite &= all_finite(o[3], m) & all_finite(o[4], m) & all_finite(o[5], m);
                    dq_scatter(nf, a->nrm.strides[1], a->nrm.strides[2], ik, o[3], o[4], o[5], m);
                }
            }
        }
    }
#ifdef __SSE2__
    _mm_sfence(); /* store_row's streaming stores are weakly ordered: done before another thread looks */
#endif
    return finite;
}

static PyObject *dqs_groups(PyObject *self, PyObject *args) {
    PyObject *ot, *og, *ow, *oi, *orp, *orn, *opos, *onrm;
    if (!PyArg_ParseTuple(args, "OOOOOOOO", &ot, &og, &ow, &oi, &orp, &orn, &opos, &onrm)) return NULL;
    dq_groups_args a;
    a.has_rp = orp != Py_None, a.has_rn = orn != Py_None, a.has_n = onrm != Py_None;
    Py_buffer *held[8];
    int count = 0;
    struct { PyObject *o; Py_buffer *buf; int flags; int want; } want[8] = {
        {ot, &a.t, PyBUF_STRIDES | PyBUF_FORMAT, 1}, {og, &a.g, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT, 1},
        {ow, &a.w, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT, 1}, {oi, &a.ix, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT, 1},
        {opos, &a.pos, PyBUF_STRIDES | PyBUF_FORMAT | PyBUF_WRITABLE, 1},
        {orp, &a.rp, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT, a.has_rp}, {orn, &a.rn, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT, a.has_rn},
        {onrm, &a.nrm, PyBUF_STRIDES | PyBUF_FORMAT | PyBUF_WRITABLE, a.has_n}};
    for (int i = 0; i < 8; i++) {
        if (!want[i].want) continue;
        if (PyObject_GetBuffer(want[i].o, want[i].buf, want[i].flags) < 0) {
            release_all(held, count);
            return NULL;
        }
        held[count++] = want[i].buf;
    }
    if (!dq_groups_ok(&a)) {
        release_all(held, count);
        PyErr_SetString(PyExc_ValueError, "dqs_groups: expected float32 table [8, F, C], int64 groups [G, 5] in "
                        "range, float32 weights, intp idx increasing per group and in range, float32 rest [3, Vt] "
                        "or None, out [F, V, 3], aligned and apart");
        return NULL;
    }
    int finite;
    Py_BEGIN_ALLOW_THREADS
    finite = dq_groups_run(&a);
    Py_END_ALLOW_THREADS
    release_all(held, count);
    return PyBool_FromLong(finite);
}

/* The preview rasteriser's inner loop (gltfbake/render/raster.py, _draw and _Buffers.resolve):
 * triangles in increasing order, every pixel of each one's box tested with the numpy path's
 * arithmetic (float64, the same operations in the same order, no contraction), a pixel taken
 * where the depth is strictly nearer: the nearest triangle wins, the lower one on a tie, a NaN
 * or infinite depth never.  q: [3 corners, 3 axes, T] float64; inv [T]: 1 / twice the signed
 * area; box [4, T] int64 (x0, x1, y0, y1, inside the picture); ids [T] int64 increasing;
 * depth [P] float64, owner [P] int64 and bary [P, 2] float64 (or None) the buffers, P = width
 * x height. */
static PyObject *raster(PyObject *self, PyObject *args) {
    PyObject *oq, *oi, *ob, *oid, *od, *oo, *oy;
    Py_ssize_t width;
    if (!PyArg_ParseTuple(args, "OOOOnOOO", &oq, &oi, &ob, &oid, &width, &od, &oo, &oy)) return NULL;
    Py_buffer q, inv, box, ids, depth, owner, bary;
    Py_buffer *held[7];
    int count = 0;
    const int has_b = oy != Py_None;
    struct { PyObject *o; Py_buffer *buf; int flags; } want[7] = {
        {oq, &q, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT}, {oi, &inv, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT},
        {ob, &box, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT}, {oid, &ids, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT},
        {od, &depth, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE},
        {oo, &owner, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE},
        {oy, &bary, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE}};
    for (int i = 0; i < (has_b ? 7 : 6); i++) {
        if (PyObject_GetBuffer(want[i].o, want[i].buf, want[i].flags) < 0) {
            release_all(held, count);
            return NULL;
        }
        held[count++] = want[i].buf;
    }
    const Py_ssize_t T = q.ndim == 3 ? q.shape[2] : -1, P = depth.ndim == 1 ? depth.shape[0] : -1;
    int ok = T >= 0 && q.shape[0] == 3 && q.shape[1] == 3 && q.itemsize == 8 && inv.ndim == 1 && inv.shape[0] == T
             && inv.itemsize == 8 && box.ndim == 2 && box.shape[0] == 4 && box.shape[1] == T && box.itemsize == 8
             && ids.ndim == 1 && ids.shape[0] == T && ids.itemsize == 8 && P >= 0 && depth.itemsize == 8
             && owner.ndim == 1 && owner.shape[0] == P && owner.itemsize == 8 && width > 0 && P % width == 0
             && (!has_b || (bary.ndim == 2 && bary.shape[0] == P && bary.shape[1] == 2 && bary.itemsize == 8));
    ok = ok && q.format && strcmp(q.format, "d") == 0 && inv.format && strcmp(inv.format, "d") == 0
         && depth.format && strcmp(depth.format, "d") == 0 && (!has_b || (bary.format && strcmp(bary.format, "d") == 0));
    const int64_t *B = (const int64_t *)box.buf, *I = (const int64_t *)ids.buf;
    const Py_ssize_t height = ok ? P / width : 0;
    for (Py_ssize_t t = 0; ok && t < T; t++) {
        if (B[t] < 0 || B[T + t] >= width || B[2 * T + t] < 0 || B[3 * T + t] >= height) ok = 0;
        if (t && I[t] <= I[t - 1]) ok = 0;
    }
    if (!ok) {
        release_all(held, count);
        PyErr_SetString(PyExc_ValueError, "raster: expected float64 q [3, 3, T], inv [T], int64 box [4, T] inside "
                        "the picture, int64 ids [T] increasing, depth/owner [P] (and bary [P, 2])");
        return NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    const double *Q = (const double *)q.buf, *V = (const double *)inv.buf;
    double *D = (double *)depth.buf, *Y = has_b ? (double *)bary.buf : NULL;
    int64_t *O = (int64_t *)owner.buf;
    for (Py_ssize_t t = 0; t < T; t++) {
        const double ax = Q[t], ay = Q[T + t], az = Q[2 * T + t];
        const double bx = Q[3 * T + t], by = Q[4 * T + t], bz = Q[5 * T + t];
        const double cx_ = Q[6 * T + t], cy_ = Q[7 * T + t], cz = Q[8 * T + t];
        const double iv = V[t];
        for (int64_t py = B[2 * T + t]; py <= B[3 * T + t]; py++) {
            const double cy = (double)py + 0.5;
            for (int64_t px = B[t]; px <= B[T + t]; px++) {
                const double cx = (double)px + 0.5;
                const double w0 = ((bx - cx) * (cy_ - cy) - (by - cy) * (cx_ - cx)) * iv;
                const double w1 = ((cx_ - cx) * (ay - cy) - (cy_ - cy) * (ax - cx)) * iv;
                const double w2 = 1.0 - w0 - w1;
                if (!(w0 >= 0 && w1 >= 0 && w2 >= 0)) continue;
                const double z = w0 * az + w1 * bz + w2 * cz;
                const Py_ssize_t k = py * width + px;
                if (z < D[k]) {
                    D[k] = z;
                    O[k] = I[t];
                    if (Y) Y[2 * k] = w0, Y[2 * k + 1] = w1;
                }
            }
        }
    }
    Py_END_ALLOW_THREADS
    release_all(held, count);
    Py_RETURN_NONE;
}

/* A buffer of float32 rows [n, V, 3] whose rows may be any distance apart but each of whose
 * rows is V packed (x, y, z): what a chunk of frames, or a slice [:, c] of [f, C, V, 3], is.
 * On failure the buffer is released (b->obj NULL) and an exception set. */
static int rows_of(PyObject *o, Py_buffer *b, int writable, Py_ssize_t n, Py_ssize_t v) {
    if (PyObject_GetBuffer(o, b, PyBUF_STRIDES | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0) {
        b->obj = NULL;
        return -1;
    }
    if (!is_float32(b) || b->ndim != 3 || b->shape[2] != 3 || (n >= 0 && b->shape[0] != n)
        || (v >= 0 && b->shape[1] != v) || ((uintptr_t)b->buf & 3) || (b->strides[0] & 3)
        || (b->shape[1] > 1 && b->strides[1] != 12) || b->strides[2] != 4) {
        PyBuffer_Release(b);
        PyErr_SetString(PyExc_ValueError, "expected float32 rows [n, V, 3], each row packed");
        return -1;
    }
    return 0;
}

/* A C-contiguous buffer of ``size`` bytes of ``kind``: BASE a float32 [V, 3] (read only), F32
 * float32s, I64 8-byte integers, U8 bytes (writable); each aligned for its items. */
enum { BASE, F32, I64, U8 };

static int kind_ok(const Py_buffer *b, int kind) {
    if (kind == BASE || kind == F32) return is_float32(b) && !((uintptr_t)b->buf & 3);
    if (kind == I64)
        return b->itemsize == 8 && b->format != NULL && strchr("qlQL", b->format[strlen(b->format) - 1]) != NULL
               && !((uintptr_t)b->buf & 7);
    return b->itemsize == 1;
}

static int bytes_of(PyObject *o, Py_buffer *b, Py_ssize_t size, int kind) {
    if (PyObject_GetBuffer(o, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (kind == BASE ? 0 : PyBUF_WRITABLE)) < 0) {
        b->obj = NULL;
        return -1;
    }
    if (b->len != size || !kind_ok(b, kind)) {
        PyBuffer_Release(b);
        PyErr_SetString(PyExc_ValueError, "a buffer of delta_stats has the wrong size or type");
        return -1;
    }
    return 0;
}

/* Vertex v of a row (row_stats's loop, one vertex at a time). */
static inline void vertex_stats(const float *s, const float *base, float *out, Py_ssize_t v, float *l, float *h,
                                uint32_t *neg0, uint32_t *nan, int64_t *moving) {
    float x[3];
    for (int r = 0; r < 3; r++) {
        x[r] = base ? s[3 * v + r] - base[3 * v + r] : s[3 * v + r];
        if (out) out[3 * v + r] = x[r];
        uint32_t u;
        memcpy(&u, &x[r], 4);
        *neg0 |= u == 0x80000000u;
        *nan |= x[r] != x[r];
        l[r] = x[r] < l[r] ? x[r] : l[r];
        h[r] = x[r] > h[r] ? x[r] : h[r];
    }
    *moving += (x[0] != 0.0f) | (x[1] != 0.0f) | (x[2] != 0.0f);
}

/* One row: its (x, y, z) minus base's if given, stored into out if given; the count of
 * vertices with a component != 0, per-component min and max, and flags: 1 if a component is
 * -0.0 (the sign bit alone), 2 if one is NaN.  (Where neither flag is set the bounds are exact
 * whatever the order of the comparisons: no two distinct floats compare equal.) */
static void row_stats(const float *s, const float *base, float *out, Py_ssize_t n, int64_t *count, float *lo,
                      float *hi, uint8_t *flags) {
    float l[3] = {INFINITY, INFINITY, INFINITY}, h[3] = {-INFINITY, -INFINITY, -INFINITY};
    int64_t moving = 0;
    uint32_t neg0 = 0, nan = 0;
    Py_ssize_t v = 0;
#ifdef __SSE2__
    /* Four vertices (three vectors, x0 y0 z0 x1 | y1 z1 x2 y2 | z2 x3 y3 z3) at a time: each lane
     * keeps the bounds of one component, folded by component after the loop.  out is written
     * once and read back only when the file is written: streaming stores, from the first vertex
     * at a 16-byte boundary of out (the ones before it one at a time). */
    Py_ssize_t first = 0;
    while (out && first < 3 && first < n && ((uintptr_t)(out + 3 * first) & 15)) first++;
    if (out && ((uintptr_t)(out + 3 * first) & 15)) first = n; /* (out not 4-byte aligned: one at a time) */
    for (; v < first; v++) vertex_stats(s, base, out, v, l, h, &neg0, &nan, &moving);
    const __m128 inf = _mm_set1_ps(INFINITY), ninf = _mm_set1_ps(-INFINITY), zero = _mm_setzero_ps();
    __m128 la = inf, lb = inf, lc = inf, ha = ninf, hb = ninf, hc = ninf;
    const __m128i sign = _mm_set1_epi32((int)0x80000000u);
    __m128i odd = _mm_setzero_si128(), bad = _mm_setzero_si128();
    for (; v + 4 <= n; v += 4) {
        __m128 a = _mm_loadu_ps(s + 3 * v), b = _mm_loadu_ps(s + 3 * v + 4), c = _mm_loadu_ps(s + 3 * v + 8);
        if (base) {
            a = _mm_sub_ps(a, _mm_loadu_ps(base + 3 * v));
            b = _mm_sub_ps(b, _mm_loadu_ps(base + 3 * v + 4));
            c = _mm_sub_ps(c, _mm_loadu_ps(base + 3 * v + 8));
        }
        if (out) {
            _mm_stream_ps(out + 3 * v, a);
            _mm_stream_ps(out + 3 * v + 4, b);
            _mm_stream_ps(out + 3 * v + 8, c);
        }
        la = _mm_min_ps(la, a), lb = _mm_min_ps(lb, b), lc = _mm_min_ps(lc, c);
        ha = _mm_max_ps(ha, a), hb = _mm_max_ps(hb, b), hc = _mm_max_ps(hc, c);
        const __m128i ia = _mm_castps_si128(a), ib = _mm_castps_si128(b), ic = _mm_castps_si128(c);
        odd = _mm_or_si128(odd, _mm_or_si128(_mm_cmpeq_epi32(ia, sign),
                                             _mm_or_si128(_mm_cmpeq_epi32(ib, sign), _mm_cmpeq_epi32(ic, sign))));
        bad = _mm_or_si128(bad, _mm_castps_si128(_mm_or_ps(_mm_cmpunord_ps(a, a),
                                                           _mm_or_ps(_mm_cmpunord_ps(b, b), _mm_cmpunord_ps(c, c)))));
        /* a lane is zero where its float is +-0.0: bits 0..11 of the twelve lanes, three a vertex */
        unsigned m = (unsigned)_mm_movemask_ps(_mm_cmpneq_ps(a, zero))
                     | (unsigned)_mm_movemask_ps(_mm_cmpneq_ps(b, zero)) << 4
                     | (unsigned)_mm_movemask_ps(_mm_cmpneq_ps(c, zero)) << 8;
        m = (m | m >> 1 | m >> 2) & 0x249u; /* bit 3i: vertex i moves */
        moving += (m & 1) + (m >> 3 & 1) + (m >> 6 & 1) + (m >> 9 & 1);
    }
    if (out) _mm_sfence();
    {
        float A[4], B[4], C[4];
        /* lane components: a = x y z x, b = y z x y, c = z x y z */
        _mm_storeu_ps(A, la), _mm_storeu_ps(B, lb), _mm_storeu_ps(C, lc);
        const float lx[4] = {A[0], A[3], B[2], C[1]}, ly[4] = {A[1], B[0], B[3], C[2]}, lz[4] = {A[2], B[1], C[0], C[3]};
        _mm_storeu_ps(A, ha), _mm_storeu_ps(B, hb), _mm_storeu_ps(C, hc);
        const float hx[4] = {A[0], A[3], B[2], C[1]}, hy[4] = {A[1], B[0], B[3], C[2]}, hz[4] = {A[2], B[1], C[0], C[3]};
        for (int i = 0; i < 4; i++) {
            l[0] = lx[i] < l[0] ? lx[i] : l[0], l[1] = ly[i] < l[1] ? ly[i] : l[1], l[2] = lz[i] < l[2] ? lz[i] : l[2];
            h[0] = hx[i] > h[0] ? hx[i] : h[0], h[1] = hy[i] > h[1] ? hy[i] : h[1], h[2] = hz[i] > h[2] ? hz[i] : h[2];
        }
        neg0 |= _mm_movemask_epi8(odd) != 0;
        nan |= _mm_movemask_epi8(bad) != 0;
    }
#endif
    for (; v < n; v++) vertex_stats(s, base, out, v, l, h, &neg0, &nan, &moving);
    *count = moving;
    lo[0] = l[0], lo[1] = l[1], lo[2] = l[2];
    hi[0] = h[0], hi[1] = h[1], hi[2] = h[2];
    *flags = (uint8_t)(neg0 | (nan << 1));
}

/* delta_stats(src [n, V, 3], base [V, 3] or None, out [n, V, 3] or None, counts int64 [n],
 * lo float32 [n, 3], hi float32 [n, 3], flags uint8 [n]): row_stats of every row. */
static PyObject *delta_stats(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *so, *bo, *oo, *co, *lo_o, *hi_o, *fo, *result = NULL;
    if (!PyArg_ParseTuple(args, "OOOOOOO", &so, &bo, &oo, &co, &lo_o, &hi_o, &fo)) return NULL;
    Py_buffer src = {0}, base = {0}, out = {0}, cnt = {0}, lo = {0}, hi = {0}, fl = {0};
    if (rows_of(so, &src, 0, -1, -1) < 0) return NULL;
    Py_ssize_t n = src.shape[0], v = src.shape[1];
    if (bo != Py_None && bytes_of(bo, &base, v * 12, BASE) < 0) goto done;
    if (oo != Py_None) {
        if (rows_of(oo, &out, 1, n, v) < 0) goto done;
        uintptr_t slo, shi, olo, ohi;
        extent(&src, &slo, &shi);
        extent(&out, &olo, &ohi);
        if (!(shi <= olo || ohi <= slo || slo == shi)) {
            PyErr_SetString(PyExc_ValueError, "out must not overlap src");
            goto done;
        }
    }
    if (bytes_of(co, &cnt, n * 8, I64) < 0 || bytes_of(lo_o, &lo, n * 12, F32) < 0 || bytes_of(hi_o, &hi, n * 12, F32) < 0
        || bytes_of(fo, &fl, n, U8) < 0)
        goto done;
    {   /* every buffer written apart from every other one and from what is read */
        const Py_buffer *all[7] = {&src, &base, &out, &cnt, &lo, &hi, &fl};
        for (int i = 2; i < 7; i++)
            for (int j = 0; j < i; j++)
                if (all[i]->obj && all[j]->obj && !apart(all[j], all[i])) {
                    PyErr_SetString(PyExc_ValueError, "delta_stats's buffers must not overlap");
                    goto done;
                }
    }
    /* Without the GIL only for large calls: a writer's thread that lets it go for a chunk of one
     * small primitive (0.1 ms) waits for it again behind the bake's threads (up to the switch
     * interval, 5 ms) */
    PyThreadState *save = n * v >= (1 << 20) ? PyEval_SaveThread() : NULL;
    for (Py_ssize_t k = 0; k < n; k++)
        row_stats((const float *)((const char *)src.buf + k * src.strides[0]), base.obj ? (const float *)base.buf : NULL,
                  out.obj ? (float *)((char *)out.buf + k * out.strides[0]) : NULL, v, (int64_t *)cnt.buf + k,
                  (float *)lo.buf + 3 * k, (float *)hi.buf + 3 * k, (uint8_t *)fl.buf + k);
    if (save) PyEval_RestoreThread(save);
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&fl);
    PyBuffer_Release(&hi);
    PyBuffer_Release(&lo);
    PyBuffer_Release(&cnt);
    PyBuffer_Release(&out);
    PyBuffer_Release(&base);
    PyBuffer_Release(&src);
    return result;
}

/* Python's repr of a finite double (what json.dumps writes for it): the shortest digits that
 * read back as it (Ryu's, the closest of them to it, as Python's dtoa mode 0 gives), in fixed
 * notation unless the decimal point is 4 or more places left of them or more than 16 right of
 * the first ("1e-05", "1.5e+16", "123.0").  Writes at most 25 bytes; returns how many. */
static int py_repr(double f, char *out) {
    uint64_t bits;
    memcpy(&bits, &f, 8);
    const uint64_t mant = bits & ((1ull << DOUBLE_MANTISSA_BITS) - 1);
    const uint32_t ex = (uint32_t)(bits >> DOUBLE_MANTISSA_BITS) & 0x7ffu;
    char *p = out;
    if (bits >> 63) *p++ = '-';
    if (ex == 0 && mant == 0) {
        memcpy(p, "0.0", 3);
        return (int)(p - out) + 3;
    }
    floating_decimal_64 v;
    if (!d2d_small_int(mant, ex, &v)) v = d2d(mant, ex);
    while (v.mantissa % 10 == 0) { /* (a small integer's trailing zeros) */
        v.mantissa /= 10;
        v.exponent++;
    }
    char digits[20];
    int n = 0;
    for (uint64_t m = v.mantissa; m; m /= 10) digits[19 - n++] = (char)('0' + m % 10);
    const char *d = digits + 20 - n;
    const int decpt = n + v.exponent;
    if (decpt <= -4 || decpt > 16) {
        *p++ = d[0];
        if (n > 1) {
            *p++ = '.';
            memcpy(p, d + 1, (size_t)(n - 1));
            p += n - 1;
        }
        int e = decpt - 1;
        *p++ = 'e';
        *p++ = e < 0 ? '-' : '+';
        e = e < 0 ? -e : e;
        if (e >= 100) *p++ = (char)('0' + e / 100);
        *p++ = (char)('0' + e / 10 % 10);
        *p++ = (char)('0' + e % 10);
    } else if (decpt <= 0) {
        *p++ = '0';
        *p++ = '.';
        memset(p, '0', (size_t)-decpt);
        p += -decpt;
        memcpy(p, d, (size_t)n);
        p += n;
    } else if (decpt >= n) {
        memcpy(p, d, (size_t)n);
        p += n;
        memset(p, '0', (size_t)(decpt - n));
        p += decpt - n;
        memcpy(p, ".0", 2);
        p += 2;
    } else {
        memcpy(p, d, (size_t)decpt);
        p += decpt;
        *p++ = '.';
        memcpy(p, d + decpt, (size_t)(n - decpt));
        p += n - decpt;
    }
    return (int)(p - out);
}

static char *put_floats(char *p, const float *x, Py_ssize_t w) {
    *p++ = '[';
    for (Py_ssize_t i = 0; i < w; i++) {
        if (i) *p++ = ',';
        p += py_repr((double)x[i], p);
    }
    *p++ = ']';
    return p;
}

/* bounds_json(lo [n, w] float32, hi [n, w] float32, first, a, b, c, d): the n strings
 * a + str(first + k) + b + repr-list(hi[k]) + c + repr-list(lo[k]) + d, as "%d" and "%r" would
 * make them (lists of w floats, finite: a ValueError otherwise). */
static PyObject *bounds_json(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *lo_o, *hi_o, *result = NULL;
    Py_ssize_t first, na, nb, nc, nd;
    const char *a, *b, *c, *d;
    if (!PyArg_ParseTuple(args, "OOns#s#s#s#", &lo_o, &hi_o, &first, &a, &na, &b, &nb, &c, &nc, &d, &nd)) return NULL;
    Py_buffer lo = {0}, hi = {0};
    if (PyObject_GetBuffer(lo_o, &lo, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (PyObject_GetBuffer(hi_o, &hi, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&lo);
        return NULL;
    }
    if (!is_float32(&lo) || !is_float32(&hi) || lo.ndim != 2 || hi.ndim != 2 || lo.shape[0] != hi.shape[0]
        || lo.shape[1] != hi.shape[1] || ((uintptr_t)lo.buf & 3) || ((uintptr_t)hi.buf & 3)) {
        PyErr_SetString(PyExc_ValueError, "expected float32 lo and hi [n, w], C order");
        goto done;
    }
    const Py_ssize_t n = lo.shape[0], w = lo.shape[1];
    if (n == 0) {
        result = PyList_New(0);
        goto done;
    }
    /* (sizes that cannot overflow: the accessor numbers and one string's bytes) */
    if (first < 0 || first > PY_SSIZE_T_MAX - n || w > (PY_SSIZE_T_MAX / 4 - na - nb - nc - nd - 32) / 60) {
        PyErr_SetString(PyExc_ValueError, "bounds_json: accessor numbers or widths out of range");
        goto done;
    }
    if (!all_finite((const float *)lo.buf, n * w) || !all_finite((const float *)hi.buf, n * w)) {
        PyErr_SetString(PyExc_ValueError, "bounds_json takes finite bounds");
        goto done;
    }
    const Py_ssize_t cap = na + nb + nc + nd + 24 + 2 * (w * 26 + 2);
    char *buf = PyMem_Malloc((size_t)cap);
    if (!buf) {
        PyErr_NoMemory();
        goto done;
    }
    PyObject *list = PyList_New(n);
    if (list) {
        for (Py_ssize_t k = 0; k < n; k++) {
            char *p = buf;
            memcpy(p, a, (size_t)na);
            p += na;
            p += sprintf(p, "%zd", first + k);
            memcpy(p, b, (size_t)nb);
            p = put_floats(p + nb, (const float *)hi.buf + k * w, w);
            memcpy(p, c, (size_t)nc);
            p = put_floats(p + nc, (const float *)lo.buf + k * w, w);
            memcpy(p, d, (size_t)nd);
            p += nd;
            PyObject *str = PyUnicode_DecodeASCII(buf, p - buf, NULL);
            if (!str) {
                Py_CLEAR(list);
                break;
            }
            PyList_SET_ITEM(list, k, str);
        }
    }
    PyMem_Free(buf);
    result = list;
done:
    PyBuffer_Release(&lo);
    PyBuffer_Release(&hi);
    return result;
}

/* touch(buffer): a zero written into each 4 KB page of a writable buffer, without the GIL, so
 * that its fresh pages are faulted in here (on the caller's thread) and not where it is filled. */
static PyObject *touch(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *o;
    if (!PyArg_ParseTuple(args, "O", &o)) return NULL;
    Py_buffer b;
    if (PyObject_GetBuffer(o, &b, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) return NULL;
    Py_BEGIN_ALLOW_THREADS
    volatile char *p = (volatile char *)b.buf;
    const Py_ssize_t first = (Py_ssize_t)(-(uintptr_t)b.buf & 4095u);
    if (b.len) p[0] = 0;
    for (Py_ssize_t i = first; i < b.len; i += 4096) p[i] = 0;
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&b);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"dqs_groups", dqs_groups, METH_VARARGS,
     "dqs_groups(table [8, F, C], groups [G, 5] int64, weights, idx, rest_p or None, rest_n or None, out_pos "
     "[F, V, 3], out_nrm or None): dual-quaternion skinning of whole groups (see gltfbake/dqs.py); True if what "
     "it wrote is all finite"},
    {"raster", raster, METH_VARARGS,
     "raster(q [3, 3, T], inv [T], box [4, T], ids [T], width, depth [P], owner [P], bary [P, 2] or None): "
     "the preview rasteriser's depth-buffered loop (see gltfbake/render/raster.py)"},
    {"put", put, METH_VARARGS,
     "put(src [3, F, V] float32, dst [F, V, 3] float32): dst[f, v, r] = src[r, f, v]; True if src is all finite"},
    {"put_unit", put_unit, METH_VARARGS,
     "put_unit(src, dst, tiny): the same with each (x, y, z) divided by sqrt(max(x*x + y*y + z*z, tiny))"
     "; True if src is all finite"},
    {"bounds_json", bounds_json, METH_VARARGS,
     "bounds_json(lo [n, w], hi [n, w] float32, first, a, b, c, d): [a + str(first + k) + b + repr-list(hi[k]) + c + "
     "repr-list(lo[k]) + d for k < n] (Python's float repr, by Ryu's shortest digits)"},
    {"touch", touch, METH_VARARGS, "touch(buffer): fault in its pages (a zero byte in each), without the GIL"},
    {"delta_stats", delta_stats, METH_VARARGS,
     "delta_stats(src [n, V, 3] float32, base [V, 3] or None, out [n, V, 3] or None, counts int64 [n], lo [n, 3], "
     "hi [n, 3] float32, flags uint8 [n]): each row's (src - base, stored into out) moving vertices, bounds and "
     "flags (1: a -0.0, 2: a NaN)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_interleave", NULL, -1, methods};

PyMODINIT_FUNC PyInit__interleave(void) { return PyModule_Create(&module); }
