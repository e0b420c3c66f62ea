"""The node hierarchy: parents, depth levels, rest transforms, and world matrices of every node at
every sample time as one ``[F, N, 4, 4]`` array, propagated level by level (a loop over tree
depth, never over frames)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .animation import Samples
from .transforms import compose_trs, decompose


@dataclass
class Hierarchy:
    parents: np.ndarray  # [N] parent index, -1 for roots
    levels: list  # node indices grouped by depth, roots first
    translation: np.ndarray  # [N, 3] rest TRS (decomposed from `matrix` where given)
    rotation: np.ndarray  # [N, 4]
    scale: np.ndarray  # [N, 3]
    rest_local: np.ndarray  # [N, 4, 4] exactly as stored (matrix, or T*R*S)
    _runs: tuple | None = None  # deep hierarchies: the static runs of the last set of kept nodes

    @property
    def deep(self) -> bool:
        return len(self.levels) > DEEP

    def frame_bytes(self, clip, needed) -> int:
        """What one frame of :meth:`world` allocates: its [N, 4, 4] result and, for the nodes it
        evaluates, their local matrices and temporaries (float64: 128 bytes a matrix)."""
        if not self.deep:
            return 3 * 128 * len(self.parents)
        evaluated = len(set(needed) | {ch.node for ch in (clip.channels if clip is not None else ())
                                       if ch.path != "weights"})
        return 128 * (len(self.parents) + 3 * evaluated)

    def lineage(self, nodes) -> set:
        """``nodes`` and every ancestor of theirs: the nodes whose channels their world matrices
        depend on (each node visited once)."""
        out: set = set()
        parents = self.parents
        for n in nodes:
            while n >= 0 and n not in out:
                out.add(int(n))
                n = parents[n]
        return out

    def world(self, times: np.ndarray, clip, needed) -> np.ndarray:
        """World matrices [F, N, 4, 4] at ``times``, exact for the ``needed`` nodes.

        For ordinary rigs every node is evaluated (level by level).  A hierarchy deeper than
        :data:`DEEP` levels is first contracted: runs of nodes that no channel animates and no
        bake reads are static, so their rest matrices are multiplied together once, frame-free
        (pointer jumping: log2(depth) vectorised steps); only the animated and needed nodes are
        evaluated per frame, over the contracted tree.  The other nodes' entries are then left
        unset (never read), so a chain of a million nodes costs seconds, not hours."""
        if not self.deep:
            return self.world_matrices(self.local_matrices(times, clip))
        n = len(self.parents)
        kept = np.zeros(n, bool)
        kept[np.asarray(list(needed), np.intp)] = True
        samples = _samples(clip, times)
        if samples is not None:
            kept[sorted(samples.nodes)] = True
        key = kept.tobytes()
        if self._runs is None or self._runs[0] != key:  # frame-free: once per bake, not per chunk
            self._runs = (key, _static_runs(self.rest_local, self.parents, kept))
        above, anchor = self._runs[1]
        nodes = np.flatnonzero(kept)
        column = np.full(n, -1, np.intp)
        column[nodes] = np.arange(len(nodes))
        par = self.parents[nodes]
        has_run = (par >= 0) & ~kept[np.maximum(par, 0)]
        kparent = np.where(has_run, anchor[np.maximum(par, 0)], par)
        local = self.local_matrices(times, samples, nodes)
        local[:, has_run] = above[par[has_run]] @ local[:, has_run]
        sub = _world_by_jumping(local, np.where(kparent >= 0, column[np.maximum(kparent, 0)], -1))
        world = np.empty((len(times), n, 4, 4))
        world[:, nodes] = sub
        return world

    def local_matrices(self, times: np.ndarray, clip=None, nodes=None) -> np.ndarray:
        """Local matrices [F, N, 4, 4] (or [F, len(nodes), 4, 4] of ``nodes`` only): rest
        transforms with the clip's channels applied.  ``clip``: a Clip, or its Samples at
        ``times``."""
        f = len(times)
        rest = self.rest_local if nodes is None else self.rest_local[nodes]
        local = np.broadcast_to(rest, (f,) + rest.shape).copy()
        samples = _samples(clip, times)
        if samples is None:
            return local
        column = None if nodes is None else {int(k): c for c, k in enumerate(nodes)}
        trs: dict = {}
        for (node, path), values in samples.values.items():
            if column is None or node in column:
                trs.setdefault(node, {})[path] = values
        if not trs:
            return local
        nodes = np.array(sorted(trs), dtype=np.intp)
        where = nodes if column is None else np.array([column[k] for k in nodes], np.intp)

        def gather(path, rest):
            out = np.broadcast_to(rest[nodes], (f, len(nodes), rest.shape[1])).copy()
            for j, n in enumerate(nodes):
                if path in trs[n]:
                    out[:, j] = trs[n][path]
            return out

        local[:, where] = compose_trs(
            gather("translation", self.translation), gather("rotation", self.rotation), gather("scale", self.scale)
        )
        return local

    def world_matrices(self, local: np.ndarray) -> np.ndarray:
        """World matrices [F, N, 4, 4] = parent world x local, for every root's tree.

        Level by level (one product per depth) for ordinary rigs; a hierarchy deeper than
        :data:`DEEP` levels is composed by pointer jumping instead (each step doubles how far up
        every node's product reaches: log2(depth) steps over all nodes), so that a chain of a
        million nodes costs about 20 vectorised steps, not a million."""
        # A transform past float64 (scales of 1e200 twice) becomes inf and NaN here, silently:
        # where it reaches a vertex the bake's finite check reports it in one line, and a node
        # that moves nothing is harmless
        with np.errstate(over="ignore", invalid="ignore"):
            if self.deep:
                return _world_by_jumping(local, self.parents)
            world = local.copy()
            for level in self.levels[1:]:
                world[:, level] = world[:, self.parents[level]] @ local[:, level]
            return world


DEEP = 64  # levels; every real rig is far shallower


def _samples(clip, times):
    """``clip`` sampled at ``times`` (it may come sampled already), or None for the rest pose."""
    if clip is None or isinstance(clip, Samples):
        return clip
    return clip.sampled(times)


def _world_by_jumping(local: np.ndarray, parents: np.ndarray) -> np.ndarray:
    world = local.copy()  # world[:, i] = the product of the locals from above ``up[i]`` down to i
    up = parents.copy()
    todo = np.flatnonzero(up >= 0)
    while todo.size:
        world[:, todo] = world[:, up[todo]] @ world[:, todo]
        up[todo] = up[up[todo]]
        todo = todo[up[todo] >= 0]
    return world


def _static_runs(rest: np.ndarray, parents: np.ndarray, kept: np.ndarray):
    """For every node, the product of the rest matrices from just below its nearest ``kept``
    ancestor down to it (kept nodes count as identity), and that ancestor (-1 if none)."""
    above = rest.copy()
    above[kept] = np.eye(4)
    anchor = parents.copy()
    todo = np.flatnonzero((anchor >= 0) & ~kept[np.maximum(anchor, 0)])
    while todo.size:
        above[todo] = above[anchor[todo]] @ above[todo]
        anchor[todo] = anchor[anchor[todo]]
        todo = todo[(anchor[todo] >= 0) & ~kept[np.maximum(anchor[todo], 0)]]
    return above, anchor


def _depths(doc, parents: np.ndarray) -> np.ndarray:
    """Each node's depth (roots 0), in time linear in the node count; a cycle is an error."""
    n = len(parents)
    depth = np.full(n, -1, dtype=np.intp)
    for i in range(n):
        if depth[i] >= 0:
            continue
        chain = []
        k = i
        while k >= 0 and depth[k] < 0:
            chain.append(k)
            k = parents[k]
            if len(chain) > n:
                raise doc.error(f"node hierarchy has a cycle through node {i}", f"/nodes/{i}/children")
        d = -1 if k < 0 else depth[k]
        for k in reversed(chain):
            d += 1
            depth[k] = d
    return depth


def _levels(depth: np.ndarray) -> list:
    """Node indices grouped by depth, roots first, each group in node order (one stable sort);
    for a hierarchy deeper than :data:`DEEP`, only the count matters (levels are not used)."""
    if depth.size and int(depth.max()) >= DEEP:
        return [None] * (int(depth.max()) + 1)
    order = np.argsort(depth, kind="stable")
    counts = np.bincount(depth, minlength=int(depth.max(initial=-1)) + 1) if depth.size else np.zeros(0, np.intp)
    return np.split(order, np.cumsum(counts)[:-1]) if depth.size else []


def read_hierarchy(doc) -> Hierarchy:
    nodes = doc.gltf.nodes or []
    n = len(nodes)
    parents = np.full(n, -1, dtype=np.intp)
    for i, node in enumerate(nodes):
        for j, c in enumerate(node.children or []):
            ptr = f"/nodes/{i}/children/{j}"
            if not isinstance(c, int) or not 0 <= c < n:
                raise doc.error(f"node {c!r} does not exist ({n} nodes)", ptr)
            if c == i:
                raise doc.error(f"node {i} lists itself as a child", ptr)
            if parents[c] >= 0:
                raise doc.error(f"node {c} already has parent {parents[c]}; a node can have only one", ptr)
            parents[c] = i
    levels = _levels(_depths(doc, parents))

    t, r, s, rest = _rest_transforms(doc, nodes)
    return Hierarchy(parents, levels, t, r, s, rest)


def _rest_transforms(doc, nodes):
    """Rest TRS [N, 3], [N, 4], [N, 3] and local matrices [N, 4, 4] of every node, checked
    (finite, right lengths, no zero rotation) and composed in one batch."""
    n = len(nodes)
    t = np.zeros((n, 3))
    r = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    s = np.ones((n, 3))
    rest = np.tile(np.eye(4), (n, 1, 1))
    with_matrix = []
    for i, node in enumerate(nodes):
        for attr, width, arr in (("translation", 3, t), ("rotation", 4, r), ("scale", 3, s)):
            v = getattr(node, attr)
            if v is not None:
                if len(v) != width:
                    raise doc.error(f"{attr} must be {width} finite numbers", f"/nodes/{i}/{attr}")
                arr[i] = v
        if node.matrix is not None:
            if len(node.matrix) != 16:
                raise doc.error("matrix must be 16 finite numbers", f"/nodes/{i}/matrix")
            with_matrix.append(i)
    for attr, width, arr in (("translation", 3, t), ("rotation", 4, r), ("scale", 3, s)):
        bad = ~np.isfinite(arr).all(axis=1)
        if bad.any():
            raise doc.error(f"{attr} must be {width} finite numbers", f"/nodes/{int(np.argmax(bad))}/{attr}")
    for i in with_matrix:
        m = np.asarray(nodes[i].matrix, np.float64)
        if not np.all(np.isfinite(m)):
            raise doc.error("matrix must be 16 finite numbers", f"/nodes/{i}/matrix")
        rest[i] = m.reshape(4, 4).T  # glTF stores column-major
        t[i], r[i], s[i] = decompose(rest[i])
    trs = np.setdiff1d(np.arange(n), with_matrix)
    if trs.size:
        norms = np.linalg.norm(r[trs], axis=1)
        if np.any(norms == 0):
            raise doc.error("rotation is the zero quaternion", f"/nodes/{int(trs[np.argmax(norms == 0)])}/rotation")
        for i, nq in zip(trs[np.abs(norms - 1) > 1e-3], norms[np.abs(norms - 1) > 1e-3]):
            doc.warn(f"rotation has length {nq:.6g}, normalised", f"/nodes/{int(i)}/rotation")
        r[trs] = r[trs] / norms[:, None]
        rest[trs] = compose_trs(t[trs], r[trs], s[trs])
    return t, r, s, rest
