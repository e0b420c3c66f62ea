"""How compact replays store their targets: each target scaled to [-1, 1] (its scale moves
into the weights) and stored as 16- or 8-bit normalised integers where the rounding bounds fit
the budget (KHR_mesh_quantization), float32 otherwise; normal targets alike, within
NORMAL_ROUND."""
from __future__ import annotations

import numpy as np

NORMAL_ROUND = 0.03  # rounding of the normal targets kept, at most (a unit-vector length)


def peak(a: np.ndarray, axis: int) -> np.ndarray:
    """Largest |value| along ``axis`` (0 for none), without an |a| temporary as large as ``a``."""
    return np.maximum(a.max(axis=axis, initial=0.0), -a.min(axis=axis, initial=0.0))


ENCODINGS = {"int16": (np.int16, 32767.0, 8), "int8": (np.int8, 127.0, 4), "float": (np.float32, None, 12)}


def choose(targets: np.ndarray, amplitude: np.ndarray, budget: float, mode: int, scale=None):
    """(encoding names [K], scales [K]) of targets [K, V*3] stored within ``budget`` of rounding
    at any vertex, as ``mode`` asks: 0 float32; 1 16-bit; 2, 3, ... 16-bit and, for the targets
    that move vertices least, 8-bit while the sum of their rounding bounds stays within
    budget / 2^(mode - 2) (a target's rounding moves a vertex by at most amplitude x scale x
    sqrt(3) x 0.5 / Q, ``amplitude`` its largest |coefficient|).  ``scale``: each target's
    scale, at least its largest |value| (default: that)."""
    k = len(targets)
    if scale is None:
        scale = peak(targets, 1) if k else np.zeros(0)
    scale = np.where(scale > 0, scale, 1.0)
    names = ["float" if mode == 0 else "int16"] * k
    if mode >= 2 and k:
        cost = amplitude * scale * np.sqrt(3) * 0.5 / 127.0
        allowed, spent = budget / 2 ** (mode - 2), 0.0
        for i in np.argsort(cost):
            if spent + cost[i] > allowed:
                break
            names[i], spent = "int8", spent + cost[i]
    return names, np.where(np.array([n == "float" for n in names], bool), 1.0, scale) if k else scale


def store(targets: np.ndarray, names: list, scale: np.ndarray, deq: np.ndarray, order: np.ndarray | None = None):
    """(stored arrays [K] of [V, 3], ``deq``): ``deq`` [K, V*3] float32 (a caller's buffer) gets
    what a unit of weight moves.  ``order``: the flat value indices of the stored vertex order
    (the file's, see :func:`in_order`); the dequantised rows stay in the targets' own."""
    stored = []
    for i, name in enumerate(names):
        t, deq[i] = _rounded(targets[i] if ENCODINGS[name][1] is None else targets[i] / scale[i], name)
        stored.append(in_order(t, order))
    return stored, deq


def in_order(row: np.ndarray, order: np.ndarray | None) -> np.ndarray:
    """A stored row [V*3] as [V, 3] with its values at ``order`` (None: as it is).  Taken as it
    is rounded, the rows in file order are the only copy the file's targets make."""
    return (row if order is None else np.take(row, order)).reshape(-1, 3)


def _rounded(row: np.ndarray, name: str):
    """(``row`` as stored in encoding ``name``, what it dequantises to): normalised integers
    (a value of 1 is the largest), or float32 as it is."""
    dtype, q, _ = ENCODINGS[name]
    if q is None:
        t = row.astype(np.float32)
        return t, t
    t = np.round(row * q).astype(dtype)
    return t, np.maximum(t.astype(np.float32) / np.float32(q), -1.0)


def normal_store(normals: np.ndarray, scale: np.ndarray, amp: np.ndarray, used: np.ndarray,
                 order: np.ndarray | None = None):
    """The first len(``normals``) of the len(``used``) normal targets stored (the rest empty:
    zero deltas, no bytes), each the normal vectors [K_n, V*3] over its target's ``scale`` (the
    weights carry it), 8- or 16-bit where its values fit [-1, 1] and the rounding stays within
    NORMAL_ROUND, float32 otherwise (``amp``: each target's largest |weight|).  A target is
    divided as it is stored (a divided copy of them all would be as much new memory again).
    ``used`` [K, V*3] float32 (a caller's buffer) gets them as the file will have them: rounded,
    or zero.  ``order``: as for :func:`store`.
    Returns (stored: [K] arrays [V, 3] or None, ``used``, encodings [K])."""
    kn, k = len(normals), len(used)
    scale = np.asarray(scale[:kn], np.float32)
    used[kn:] = 0.0
    top = peak(normals, 1) / scale if kn else np.zeros(0)  # (= the divided rows' peaks: division is monotonic)
    names = ["empty"] * k
    stored: list = [None] * k
    spent = 0.0
    for i in sorted(range(kn), key=lambda j: amp[j] * top[j]):
        names[i] = "float"
        for enc in ("int8", "int16"):
            rounding = amp[i] * np.sqrt(3) * 0.5 / ENCODINGS[enc][1]
            if top[i] <= 1.0 and spent + rounding <= NORMAL_ROUND:
                names[i], spent = enc, spent + rounding
                break
        t, used[i] = _rounded(normals[i] / scale[i], names[i])
        stored[i] = in_order(t, order)
    return stored, used, names


def vertex_bytes(name: str, sparse: bool) -> int:
    """Bytes per vertex of a VEC3 target: padded to 4 as a vertex attribute, tight as sparse values."""
    dtype, _, dense = ENCODINGS[name]
    return 3 * np.dtype(dtype).itemsize if sparse else dense
