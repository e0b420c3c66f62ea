"""Compact morph-target replays (``--tolerance D`` on glb / gltf output): the smallest replay that
stays within D of the full bake at every baked time and vertex, D a fraction of each primitive's
bounding-box diagonal (the measure ``gltfbake compare`` uses).  The bake knows every vertex at
every frame, so the error is measured on the deformed vertices themselves.

The budget D is split three ways, and the errors add at most (triangle inequality); a few
splits are tried and the smallest file kept:

1. frame reduction: only the frames that linear interpolation between kept neighbours
   cannot reproduce are kept, measured on all primitives together; the animation's keys are the
   kept times;
2. a shared basis (``--basis auto`` or K): per primitive, a truncated SVD of the kept
   frames' deltas from the first, the smallest K meeting the budget at every kept frame (all
   clips share it); the weights animation holds each kept frame's K coefficients.  Linear
   interpolation of the coefficients is linear interpolation of the positions, so the bound
   holds between keys as at them.  ``--basis frames`` keeps one target per kept frame instead
   (two active at a time: viewers that blend only 8 targets still play it);
3. 16-bit normalised targets (the rest of D): each target scaled to [-1, 1] (its scale moves
   into the weights) and stored as SHORT normalized under KHR_mesh_quantization (used and
   required) where the measured result stays within D; float32 otherwise.

Every candidate is measured, not assumed: every baked frame reconstructed from what the file
would store (float32 weights interpolated at the baked times, dequantised targets), and only
those within D are kept.
Normal targets use the same weights, fitted by least squares (float32); their largest angular
error is reported.  Memory: the whole bake, as the exact replay holds it.
"""
from __future__ import annotations

import numpy as np

from ..errors import UsageError

Q = 32767.0


def _gather(bakes, normals: bool):
    """{key: (positions [F_total, V, 3] float32, normals or None)} over every clip, and the clip
    spans [(start, stop)] in that frame axis."""
    first = bakes[0][1]
    total = sum(len(bk.times) for _, bk in bakes)
    out = {}
    for pr in first.prims:
        v = pr.geom.vertex_count
        keep_n = normals and first.normals and not pr.flat
        out[pr.key] = (np.empty((total, v, 3), np.float32), np.empty((total, v, 3), np.float32) if keep_n else None)
    spans, offset = [], 0
    for _, bake in bakes:
        for s, e, frames in bake.chunks(bake.chunk_frames()):
            for key, (pos, nrm) in out.items():
                p, n = frames[key]
                pos[offset + s:offset + e] = p[:e - s]
                if nrm is not None:
                    nrm[offset + s:offset + e] = n[:e - s]
        spans.append((offset, offset + len(bake.times)))
        offset += len(bake.times)
    return out, spans


def _diagonals(data) -> dict:
    out = {}
    for key, (pos, _) in data.items():
        flat = pos.reshape(-1, 3)
        d = float(np.linalg.norm(flat.max(0).astype(np.float64) - flat.min(0)))
        out[key] = d if d > 0 else 1.0
    return out


def _interp_error(data, diag, times, a: int, b: int) -> float:
    """Largest error (relative to each primitive's diagonal) of linear interpolation between
    frames a and b, over the frames between them."""
    if b - a < 2:
        return 0.0
    u = ((times[a + 1:b] - times[a]) / (times[b] - times[a]))[:, None, None]
    worst = 0.0
    for key, (pos, _) in data.items():
        pa, pb = pos[a].astype(np.float64), pos[b].astype(np.float64)
        err = np.linalg.norm((1 - u) * pa + u * pb - pos[a + 1:b], axis=-1).max()
        worst = max(worst, float(err) / diag[key])
    return worst


def keep_frames(data, diag, times, spans, budget: float) -> list:
    """Indices (into the gathered frame axis) of the frames kept: each clip's first and last, and
    every frame that interpolation between kept neighbours cannot reproduce within ``budget``."""
    kept = []
    for s, e in spans:
        a = s
        kept.append(a)
        while a < e - 1:
            b = a + 1
            while b + 1 < e and _interp_error(data, diag, times, a, b + 1) <= budget:
                b += 1
            kept.append(b)
            a = b
    return kept


def _basis(x: np.ndarray, budget_abs: float, k_fixed):
    """(coefficients [n, K], basis [K, V*3]) of deltas ``x`` [n, V*3]: the smallest K whose
    reconstruction is within ``budget_abs`` at every vertex of every row (binary search: the
    error does not grow with K), or ``k_fixed``."""
    n = len(x)
    xd = x.astype(np.float64)
    # the right singular vectors from the small [n, n] Gram matrix: n is frames, V*3 is large
    evals, evecs = np.linalg.eigh(xd @ xd.T)
    order = np.argsort(evals)[::-1]
    sv = np.sqrt(np.maximum(evals[order], 0.0))
    rank = int(np.sum(sv > sv.max(initial=0.0) * 1e-12)) if n else 0
    vt = (evecs[:, order[:rank]].T @ xd) / sv[:rank, None]

    def fit(k):
        b = vt[:k]
        c = xd @ b.T
        r = (xd - c @ b).reshape(n, -1, 3)
        err = float(np.sqrt(np.max(np.sum(r * r, -1), initial=0.0)))
        return c, b, err

    if k_fixed is not None:
        c, b, _ = fit(min(int(k_fixed), rank))
        return c, b
    # A K whose RMS residual (from the singular values) is over the budget cannot meet it at
    # every vertex: start there, and widen upwards before bisecting.
    tail = np.sqrt(np.maximum(np.cumsum((sv[:rank] ** 2)[::-1])[::-1], 0.0) / max(1, n * (xd.shape[1] // 3)))
    lo = int(np.argmax(np.append(tail, 0.0) <= budget_abs)) if rank else 0
    hi, step = lo, 1
    while hi < rank and fit(hi)[2] > budget_abs:
        lo, hi, step = hi + 1, min(rank, hi + step), step * 2
    while lo < hi:
        mid = (lo + hi) // 2
        if fit(mid)[2] <= budget_abs:
            hi = mid
        else:
            lo = mid + 1
    c, b, _ = fit(lo)
    return c, b


def _quantise(targets: np.ndarray):
    """Targets [K, V, 3] as SHORT normalized: (int16 [K, V, 3], scale [K], dequantised float64)."""
    scale = np.abs(targets).reshape(len(targets), -1).max(axis=1, initial=0.0) if targets.size else np.zeros(len(targets))
    scale = np.where(scale > 0, scale, 1.0)
    q = np.round(targets / scale[:, None, None] * Q).astype(np.int16)
    deq = np.maximum(q.astype(np.float64) / Q, -1.0) * scale[:, None, None]
    return q, scale, deq


def _weights_at(key_times, weights, times):
    """Weights [F, K] at ``times``: linear between the float32 keys, as a viewer plays them."""
    kt = np.asarray(key_times, np.float32).astype(np.float64)
    w = np.asarray(weights, np.float32).astype(np.float64)
    return np.stack([np.interp(times, kt, w[:, k]) for k in range(w.shape[1])], 1) if w.shape[1] else \
        np.zeros((len(times), 0))


SPLITS = ((0.6, 0.3), (0.3, 0.6), (0.1, 0.8), (0.0, 0.9))  # (frames, basis) shares of D tried


def plan(bakes, tolerance: float, basis="auto", normals: bool = True, splits=SPLITS) -> dict:
    """Everything the compact replay stores, per primitive, and its measured errors: of the
    budget splits tried (frame reduction against basis; the rest of D is left for the 16-bit
    rounding and float32), the one whose file is smallest, every one measured."""
    if not (tolerance > 0 and np.isfinite(tolerance)):
        raise UsageError(f"--tolerance must be a positive fraction of the diagonal, not {tolerance}")
    k_fixed = None if basis in ("auto", "frames") else int(basis)
    if k_fixed is not None and k_fixed < 1:
        raise UsageError(f"--basis must be auto, frames or a positive number of targets, not {basis}")
    data, spans = _gather(bakes, normals)
    diag = _diagonals(data)
    times = np.concatenate([np.asarray(bk.times, np.float64) for _, bk in bakes])
    best = None
    for f1, f2 in splits:
        kept = keep_frames(data, diag, times, spans, tolerance * f1)
        for quantise in (True, False):
            result = _build(data, diag, times, spans, kept, basis, k_fixed, tolerance * f2, quantise)
            if result["max_error"] <= tolerance:
                break
        if k_fixed is not None:  # K is the user's: the most accurate split, whatever its error (reported)
            if best is None or result["max_error"] < best["max_error"]:
                best = result
        elif result["max_error"] <= tolerance and (best is None or result["bytes"] < best["bytes"]):
            best = result
    if best is None:  # cannot happen while a split keeps every frame exactly; say so if it does
        raise UsageError(f"no compact replay within {tolerance:g} of the diagonal was found; raise --tolerance")
    return best


def _measure(pos, nrm, p0, base_frame, kept, times, spans, weights, stored, ntargets, diag: float, step: int = 16):
    """(largest position error relative to ``diag``, largest normal error in degrees) of the
    replay as stored, over every baked frame, a few frames at a time (BLAS products)."""
    err, nerr = 0.0, 0.0
    base = p0.astype(np.float32).astype(np.float64).reshape(1, -1)
    flat = stored.reshape(len(stored), len(p0.reshape(-1)))
    nflat = None if ntargets is None else ntargets.astype(np.float32).astype(np.float64).reshape(len(ntargets), len(p0.reshape(-1)))
    n0 = None if nrm is None else nrm[base_frame].astype(np.float64).reshape(1, -1)
    for s, e in spans:
        ks = [i for i, k in enumerate(kept) if s <= k < e]
        w_all = _weights_at(times[[kept[i] for i in ks]], weights[ks], times[s:e])
        for f0 in range(s, e, step):
            f1 = min(e, f0 + step)
            w = w_all[f0 - s:f1 - s]
            recon = (base + w @ flat).reshape(f1 - f0, -1, 3)
            err = max(err, float(np.sqrt(np.max(np.sum((recon - pos[f0:f1]) ** 2, -1)))) / diag)
            if nflat is not None:
                rn = (n0 + w @ nflat).reshape(f1 - f0, -1, 3)
                want = nrm[f0:f1].astype(np.float64)
                cos = np.sum(rn * want, -1) / np.maximum(np.sqrt(np.sum(rn * rn, -1) * np.sum(want * want, -1)), 1e-30)
                nerr = max(nerr, float(np.degrees(np.arccos(np.clip(cos.min(), -1, 1)))))
    return err, nerr


def _build(data, diag, times, spans, kept, basis, k_fixed, d2, quantise: bool) -> dict:
    base_frame = kept[0]
    prims, worst, worst_n = {}, 0.0, 0.0
    for key, (pos, nrm) in data.items():
        v = pos.shape[1]
        p0 = pos[base_frame].astype(np.float64)
        x = (pos[kept].astype(np.float64) - p0).reshape(len(kept), -1)
        if basis == "frames":
            coef, vecs = np.eye(len(kept)), x
        else:
            coef, vecs = _basis(x, d2 * diag[key], k_fixed)
        targets = vecs.reshape(len(vecs), v, 3)
        q, scale, deq = _quantise(targets)
        quantised = quantise and len(targets) > 0  # its rounding is measured below, with the rest
        weights = coef * scale if quantised else coef
        ntargets = None if nrm is None else np.zeros((0, v, 3))  # no targets: the normals are the base's
        if nrm is not None and len(targets):
            n0 = nrm[base_frame].astype(np.float64)
            nx = (nrm[kept].astype(np.float64) - n0).reshape(len(kept), -1)
            ntargets = (np.linalg.pinv(weights.astype(np.float32).astype(np.float64)) @ nx).reshape(len(targets), v, 3)
        err, nerr = _measure(pos, nrm, p0, base_frame, kept, times, spans, weights,
                             (deq / scale[:, None, None]) if quantised else targets.astype(np.float32).astype(np.float64),
                             ntargets, diag[key])
        worst, worst_n = max(worst, err), max(worst_n, nerr)
        prims[key] = {"base": (pos[base_frame], None if nrm is None else nrm[base_frame]),
                      "targets": q if quantised else targets.astype(np.float32), "quantised": quantised,
                      "normal_targets": None if ntargets is None else ntargets.astype(np.float32),
                      "weights": weights.astype(np.float32), "error": err, "normal_error": nerr}
    size = sum((c["targets"].size * c["targets"].itemsize * (8 / 6 if c["quantised"] else 1))
               + c["weights"].size * 4 + (0 if c["normal_targets"] is None else c["normal_targets"].size * 4)
               for c in prims.values())
    return {"prims": prims, "kept": kept, "times": times, "spans": spans, "max_error": worst,
            "max_normal_error": worst_n, "bytes": size}
