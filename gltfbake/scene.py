"""The node hierarchy: parents, depth levels, rest transforms, and world matrices of every node at
every sample time as one ``[F, N, 4, 4]`` array, propagated level by level (a loop over tree
depth, never over frames)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .transforms import compose_trs, decompose


@dataclass
class Hierarchy:
    parents: np.ndarray  # [N] parent index, -1 for roots
    levels: list  # node indices grouped by depth, roots first
    translation: np.ndarray  # [N, 3] rest TRS (decomposed from `matrix` where given)
    rotation: np.ndarray  # [N, 4]
    scale: np.ndarray  # [N, 3]
    rest_local: np.ndarray  # [N, 4, 4] exactly as stored (matrix, or T*R*S)

    @property
    def count(self) -> int:
        return len(self.parents)

    def local_matrices(self, times: np.ndarray, clip=None) -> np.ndarray:
        """Local matrices [F, N, 4, 4]: rest transforms with the clip's channels applied."""
        f = len(times)
        local = np.broadcast_to(self.rest_local, (f,) + self.rest_local.shape).copy()
        if clip is None:
            return local
        trs = {}
        for ch in clip.channels:
            if ch.path == "weights":
                continue
            trs.setdefault(ch.node, {})[ch.path] = ch.sampler.evaluate(times, rotation=ch.path == "rotation")
        if not trs:
            return local
        nodes = np.array(sorted(trs), dtype=np.intp)

        def gather(path, rest):
            out = np.broadcast_to(rest[nodes], (f, len(nodes), rest.shape[1])).copy()
            for j, n in enumerate(nodes):
                if path in trs[n]:
                    out[:, j] = trs[n][path]
            return out

        local[:, nodes] = compose_trs(
            gather("translation", self.translation), gather("rotation", self.rotation), gather("scale", self.scale)
        )
        return local

    def world_matrices(self, local: np.ndarray) -> np.ndarray:
        """World matrices [F, N, 4, 4] = parent world x local, for every root's tree."""
        world = local.copy()
        for level in self.levels[1:]:
            world[:, level] = world[:, self.parents[level]] @ local[:, level]
        return world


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
    depth = np.full(n, -1, dtype=np.intp)
    for i in range(n):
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
    levels = [np.flatnonzero(depth == d) for d in range(int(depth.max(initial=-1)) + 1)]

    t = np.zeros((n, 3))
    r = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    s = np.ones((n, 3))
    rest = np.tile(np.eye(4), (n, 1, 1))
    for i, node in enumerate(nodes):
        ptr = f"/nodes/{i}"
        for attr, width, arr in (("translation", 3, t), ("rotation", 4, r), ("scale", 3, s)):
            v = getattr(node, attr)
            if v is not None:
                if len(v) != width or not np.all(np.isfinite(v)):
                    raise doc.error(f"{attr} must be {width} finite numbers", f"{ptr}/{attr}")
                arr[i] = v
        if node.matrix is not None:
            m = node.matrix
            if len(m) != 16 or not np.all(np.isfinite(m)):
                raise doc.error("matrix must be 16 finite numbers", f"{ptr}/matrix")
            rest[i] = np.asarray(m, np.float64).reshape(4, 4).T  # glTF stores column-major
            t[i], r[i], s[i] = decompose(rest[i])
        else:
            q = r[i]
            nq = np.linalg.norm(q)
            if nq == 0:
                raise doc.error("rotation is the zero quaternion", f"{ptr}/rotation")
            if abs(nq - 1) > 1e-3:
                doc.warn(f"rotation has length {nq:.6g}, normalised", f"{ptr}/rotation")
            r[i] = q / nq
            rest[i] = compose_trs(t[i], r[i], s[i])
    return Hierarchy(parents, levels, t, r, s, rest)
