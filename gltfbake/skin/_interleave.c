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
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_interleave", NULL, -1, methods};

PyMODINIT_FUNC PyInit__interleave(void) { return PyModule_Create(&module); }
