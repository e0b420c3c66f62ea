"""Regions of a primitive's vertices, each with its own basis, for compact replays.

A skinned vertex follows the few joints that weight it, so the vertices of one part of a mesh
move in far fewer independent ways than the whole mesh does: a forearm needs the few components
of its own joints, not the hundreds the whole rig needs.  A primitive is split by median cuts of
its own positions (the bind pose, where its weights are laid out: a k-d tree, deterministic)
and each chosen region gets its own truncated SVD; its targets are sparse accessors over its vertices (one index list shared by all
of them).  More regions mean fewer stored vertex-components but more targets, and players that
keep every target dense (three.js keeps each as a texture layer and a shader uniform) pay for
targets, so the total is capped (MAX_TARGETS).

The choice is made from estimates: the eigenvalues of each region's Gram matrix at at most
ESTIMATE_FRAMES of its frames, evenly strided, as the eigenvalues cost the cube of their count
(one float64 pass over the deltas for the leaves' whole Grams, their strided parts summed up the
tree; an inner region's whole Gram is summed only if it is chosen) give its RMS residual for every K, and
the K whose RMS is KAPPA times below the budget estimates the K meeting the budget at every
vertex (the largest vertex distance runs 5 to 15 times the RMS on the assets measured).  The
estimate only chooses the regions; their K are then searched and measured exactly.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MIN_REGION = 32  # vertices a region keeps at least
MAX_DEPTH = 6  # median cuts: at most 64 regions per primitive
MAX_TARGETS = 1024  # targets per primitive the regions may add up to
KAPPA = 9.0  # estimated largest vertex distance over the RMS residual
ESTIMATE_FRAMES = 400  # frames (evenly strided) at most whose eigenvalues estimate a region


@dataclass
class Region:
    """Vertices ``order[start:stop]`` of the primitive (``order``: the k-d tree's vertex order,
    in which every region is a contiguous range)."""

    start: int
    stop: int
    children: tuple = ()
    gram: np.ndarray | None = field(default=None, repr=False)  # [n, n]: the leaves', then the chosen regions'
    sample: np.ndarray | None = field(default=None, repr=False)  # the Gram at the estimates' frames (stride)
    k: int = 0  # estimated K
    cost: float = 0.0  # estimated bytes

    @property
    def size(self) -> int:
        return self.stop - self.start


def tree(points: np.ndarray, min_size: int = MIN_REGION, max_depth: int = MAX_DEPTH):
    """(vertex order [V], root Region): median cuts across the longest side of each region's
    bounding box, stable for ties."""
    order = np.arange(len(points))

    def cut(start: int, stop: int, depth: int) -> Region:
        node = Region(start, stop)
        if depth >= max_depth or stop - start < 2 * min_size:
            return node
        idx = order[start:stop]
        p = points[idx]
        axis = int(np.argmax(p.max(0) - p.min(0)))
        order[start:stop] = idx[np.argsort(p[:, axis], kind="stable")]
        mid = (start + stop) // 2
        node.children = (cut(start, mid, depth + 1), cut(mid, stop, depth + 1))
        return node

    root = cut(0, len(points), 0)
    return order, root


def pruned(node: Region, depth: int) -> Region:
    """A copy of the tree ``node`` cut ``depth`` levels down (the same vertex order)."""
    return Region(node.start, node.stop, tuple(pruned(c, depth - 1) for c in node.children) if depth > 0 else ())


def _inline(fn, items) -> list:
    return [fn(i) for i in items]


def stride(frames: int) -> int:
    """Every how many frames the estimates read (at most ESTIMATE_FRAMES of ``frames``)."""
    return -(-frames // ESTIMATE_FRAMES)


def leaves(node: Region) -> list:
    """The leaves under ``node``, left to right."""
    return [node] if not node.children else [leaf for c in node.children for leaf in leaves(c)]


def grams(root: Region, gram_of, run=None, step: int = 1) -> None:
    """Each leaf's Gram matrix [n, n] float64 of its deltas (``gram_of(region)``; ``run(fn,
    leaves)`` maps over them, e.g. on threads), and every region's ``sample``, its Gram matrix at
    every ``step``-th frame: the leaves' strided, the others' sums of their children's (column
    order does not change a Gram matrix).  The whole Grams of the inner regions are made only
    for those chosen (:func:`summed`); at a step of 1 the samples are they."""
    todo = leaves(root)
    for node, g in zip(todo, (run or _inline)(gram_of, todo)):
        node.gram = g

    def fill(node: Region) -> np.ndarray:
        if node.children:
            node.sample = fill(node.children[0]) + fill(node.children[1])
        else:
            assert node.gram is not None
            node.sample = node.gram[::step, ::step]
        return node.sample

    fill(root)


BAND = 128  # rows of a Gram matrix per task of :func:`summed`


def summed(chosen: list, run=None, step: int = 1) -> None:
    """The whole Gram matrix of each chosen region (after :func:`grams`): a leaf has it; an
    inner region's is its leaves' added as the tree adds them (the same sums, so the same bits,
    as summing up the whole tree), in place in its first leaf's matrix (their leaves are no
    other region's), a band of rows per task of ``run``.  At a step of 1 it is the sample."""
    inner = [node for node in chosen if node.children]
    if step == 1:
        for node in inner:
            node.gram = node.sample
        return

    def add(node: Region, rows: slice) -> np.ndarray:
        if not node.children:
            assert node.gram is not None
            return node.gram[rows]
        band = add(node.children[0], rows)
        band += add(node.children[1], rows)
        return band

    tasks = [(node, slice(r, r + BAND)) for node in inner for r in range(0, len(leaves(node)[0].gram), BAND)]
    (run or _inline)(lambda task: add(*task), tasks)
    for node in inner:
        node.gram = leaves(node)[0].gram


def residual_rms(eigenvalues: np.ndarray, groups: int) -> np.ndarray:
    """[len + 1]: the RMS distance over ``groups`` vertex-frames of the residual left by the first
    k components (k = 0 .. len), from the Gram eigenvalues (largest first)."""
    return np.sqrt(np.append(np.cumsum(eigenvalues[::-1])[::-1], 0.0) / max(1, groups))


def _estimate(node: Region, ev: np.ndarray, budget: float, frames: int, per_vertex: float, index: float,
              sampled: int | None = None) -> None:
    """The region's estimated K and bytes (its vertices' data, its weights, its index list)
    from its Gram eigenvalues ``ev`` (of ``sampled`` of the ``frames``, if given)."""
    ev = np.maximum(ev[::-1], 0.0)
    node.k = int(np.argmax(residual_rms(ev, node.size * (sampled or frames)) <= budget / KAPPA))
    node.cost = node.k * (node.size * per_vertex + frames * 4.0) + node.size * index


def choose(root: Region, budget: float, frames: int, sizes: tuple, max_targets: int = MAX_TARGETS, run=None) -> list:
    """The regions to build (a list of Region covering every vertex once): starting from the whole
    primitive, the cut that saves the most estimated bytes per target it adds is made while it
    saves bytes and the estimated targets stay within ``max_targets``.  ``sizes``: bytes per
    vertex of a target stored dense (the whole primitive), stored sparse, and of a sparse
    index; ``run(fn, nodes)`` maps over the nodes (e.g. on threads).  Only the regions a cut
    could make are estimated, each from the eigenvalues of its ``sample`` (:func:`grams`: its
    Gram matrix at every :func:`stride`-th frame, those frames' deltas' Gram matrix, an
    eigenvalue problem of at most ESTIMATE_FRAMES: a whole one costs the cube of its size)."""
    dense, sparse, index = sizes
    done: set = set()

    def estimate(nodes: list) -> None:
        todo = [n for n in nodes if id(n) not in done]
        for node, ev in zip(todo, (run or _inline)(lambda node: np.linalg.eigvalsh(node.sample), todo)):
            whole = node is root
            _estimate(node, ev, budget, frames, dense if whole else sparse, 0.0 if whole else index, len(ev))
            done.add(id(node))

    parts = [root]
    while True:
        estimate([p for p in parts] + [c for p in parts for c in p.children])
        best, best_gain = None, 0.0
        total = sum(p.k for p in parts)
        for i, p in enumerate(parts):
            if not p.children:
                continue
            a, b = p.children
            gain = p.cost - a.cost - b.cost
            added = a.k + b.k - p.k
            if gain <= 0 or total + added > max_targets:
                continue
            score = gain / max(added, 1)
            if score > best_gain:
                best, best_gain = i, score
        if best is None:
            return parts
        p = parts.pop(best)
        parts[best:best] = list(p.children)
