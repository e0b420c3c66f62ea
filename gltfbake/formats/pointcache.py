"""What the point-cache writers (PC2, MDD) share: one file per primitive, a header, then the
positions frame after frame, streamed a chunk of frames at a time into an atomic folder."""
from __future__ import annotations

import os

import numpy as np

from ..io.names import primitive_names


def cache_vertices(pr) -> np.ndarray | None:
    """The vertices a cache holds: those the triangles use, in glTF order (None: all of them).
    Every importer drops a vertex no face uses, and a Mesh Cache needs the counts to match."""
    used = np.unique(pr.geom.triangles)
    return None if len(used) == pr.geom.vertex_count else used


def rest_mesh(bake, pr, name: str, first_frame: np.ndarray, used) -> str:
    """An OBJ of ``pr`` at the cache's first frame with exactly the cache's vertices, in its
    order: import it (File > Import > Wavefront), add a Mesh Cache modifier with the cache."""
    from .obj import face_lines, vertex_lines

    g = pr.geom
    tri = g.triangles.astype(np.int64)
    pos = first_frame.astype(np.float64)
    uv = bake.input.texcoords_flipped(g.mesh, g.primitive)
    if used is not None:
        tri = np.searchsorted(used, tri)
        pos = pos[used]
        uv = None if uv is None else uv[used]
    vt = "" if uv is None else vertex_lines("vt", uv.astype(np.float64))
    return (f"# gltfbake rest mesh of {pr.key} ({bake.input.name}), frame 0 of its point cache\n"
            f"o {name}\n" + vertex_lines("v", pos) + vt + face_lines(tri, 0, 0 if uv is not None else None, None, False))


def write_point_caches(bake, folder, ext: str, header, dtype: str, frames: int | None = None,
                       stem: str | None = None) -> int:
    """Write into ``folder``: per primitive ``<stem>_<name>.<ext>`` (``header(prim, points)``
    then positions as ``dtype``, e.g. "<f4", the first ``frames`` only) and its rest mesh
    ``<stem>_<name>.obj``, ``name`` by :func:`gltfbake.io.names.primitive_names`.  Returns the
    number of frames written."""
    n = len(bake.times) if frames is None else frames
    stem = stem or os.path.splitext(bake.input.name)[0]
    names = primitive_names(bake.prims)
    handles: dict = {}
    used: dict = {}
    first: dict = {}
    try:
        for pr in bake.prims:
            used[pr.key] = cache_vertices(pr)
            points = pr.geom.vertex_count if used[pr.key] is None else len(used[pr.key])
            fh = open(os.path.join(folder, f"{stem}_{names[pr.key]}.{ext}"), "wb")
            handles[pr.key] = fh
            fh.write(header(pr, points))
        for s, _, chunk in bake.chunks(bake.chunk_frames()):
            if s >= n:
                break
            for key, fh in handles.items():
                pos = chunk[key][0][: n - s]
                if s == 0:
                    first[key] = pos[0].copy()
                if used[key] is not None:
                    pos = pos[:, used[key]]
                fh.write(np.ascontiguousarray(pos, dtype).tobytes())
    finally:
        for fh in handles.values():
            fh.close()
    for pr in bake.prims:
        with open(os.path.join(folder, f"{stem}_{names[pr.key]}.obj"), "w", encoding="utf-8", newline="\n") as text:
            text.write(rest_mesh(bake, pr, names[pr.key], first[pr.key], used[pr.key]))
    return n
