"""OBJ sequences: ``DIR/<stem>_<frame:04d>.obj`` per frame, every primitive an ``o`` object
(named by :func:`gltfbake.io.names.primitive_names`, after a ``# key <key>`` comment) with ``v``
(with COLOR_0 as ``v x y z r g b``), ``vt`` (TEXCOORD_0, V flipped to OBJ's bottom-left origin),
``vn`` (per vertex, or per face for a flat primitive: one without NORMAL) and ``f`` lines, plus
one ``DIR/<stem>.mtl`` with each material's base colour and texture, named as in the glTF file
(made safe and unique).  Positions are printed with ``%.9g`` (enough digits to read back the
same float32).  Frames are numbered from 0, or from ``frame_start``.  Memory: one chunk of
frames at a time."""
from __future__ import annotations

import os

import numpy as np

from ..io.names import primitive_names, unique_names
from ..gltf.source import MIME_EXT, Input


def vertex_lines(prefix: str, arr: np.ndarray, fmt: str = "%.9g", tail: str = "") -> str:
    """One ``prefix x y z ...`` line per row; ``tail`` formats extra columns (vertex colours)."""
    if arr.size == 0:
        return ""
    ncol = arr.shape[1] - (tail.count("%") if tail else 0)
    row = prefix + " " + " ".join([fmt] * ncol) + tail + "\n"
    return (row * len(arr)) % tuple(arr.ravel().tolist())


def material_names(source: Input, used) -> dict:
    """{material index: its glTF name made safe for MTL (no spaces) and unique, else material{i}}."""
    names = [source.material_name(m) for m in used]
    return dict(zip(used, unique_names(names, [f"material{m}" for m in used])))


def _mtl(source: Input, folder, stem, names: dict) -> str:
    out = [f"# gltfbake: materials of {source.name}\n"]
    for m, name in names.items():
        (r, g, b_, a), tex = source.base_color(m)
        out.append(f"\nnewmtl {name}\nKd {r:.6g} {g:.6g} {b_:.6g}\nd {a:.6g}\n")
        found = None if tex is None else source.texture_image(
            tex, f"/materials/{m}/pbrMetallicRoughness/baseColorTexture/index")
        if found is not None:
            data, mime, _ = found
            image = f"{stem}_texture{tex}{MIME_EXT.get(mime, '.bin')}"
            with open(os.path.join(folder, image), "wb") as fh:
                fh.write(data)
            out.append(f"map_Kd {image}\n")
    return "".join(out)


def face_lines(tri: np.ndarray, v0: int, vt0: int | None, vn0: int | None, per_face: bool) -> str:
    """``f`` lines; each corner indexes only lines that exist: v, v/vt, v//vn or v/vt/vn, where
    vn is the corner's vertex normal, or the face's own normal for a flat primitive."""
    cols = [tri + 1 + v0]
    if vt0 is not None:
        cols.append(tri + 1 + vt0)
    if vn0 is not None:
        cols.append(np.repeat(np.arange(len(tri))[:, None], 3, axis=1) + 1 + vn0 if per_face else tri + 1 + vn0)
    tok = "/".join(["%d", "%d" if vt0 is not None else ""][: 1 + (vt0 is not None or vn0 is not None)]
                   + (["%d"] if vn0 is not None else []))
    fmt = "f " + " ".join([tok] * 3) + "\n"
    corners = np.stack(cols, axis=-1).astype(np.int64)  # [T, 3 corners, fields]
    return (fmt * len(tri)) % tuple(corners.ravel().tolist())


def write_obj(bake, folder, normals: bool = True, frame_start: int = 0, stem: str | None = None) -> int:
    """Write every frame into ``folder``; returns the number of frames written."""
    if frame_start < 0:  # ("Fox_-001.obj" sorts before "Fox_-002.obj": the sequence would play backwards)
        from ..errors import ParameterError

        raise ParameterError("{frame_start} must be 0 or more for obj output, not {value}: the file names carry "
                             "the frame number", "frame_start", value=frame_start)
    source = bake.input
    stem = stem or os.path.splitext(source.name)[0]
    material = {pr.key: source.material_index(pr.geom.mesh, pr.geom.primitive) for pr in bake.prims}
    used = list(dict.fromkeys(m for m in material.values() if m is not None))
    names = material_names(source, used)
    objects = primitive_names(bake.prims)
    prims = []
    v0 = vt0 = vn0 = 0
    has_n = normals and bake.normals
    for pr in bake.prims:
        g = pr.geom
        uv = source.texcoords_flipped(g.mesh, g.primitive)
        colour = source.attributes(g.mesh, g.primitive, ("COLOR_0",)).get("COLOR_0")
        m = material[pr.key]
        tri = g.triangles.astype(np.int64)
        faces = face_lines(tri, v0, vt0 if uv is not None else None, vn0 if has_n else None, pr.flat)
        vt = "" if uv is None else vertex_lines("vt", uv.astype(np.float64))
        usemtl = f"usemtl {names[m]}\n" if m is not None else ""
        rgb = None if colour is None else np.clip(colour[:, :3], 0.0, 1.0).astype(np.float64)
        prims.append((pr.key, f"# key {pr.key}\no {objects[pr.key]}\n", vt, usemtl + faces, rgb))
        v0 += g.vertex_count
        vt0 += 0 if uv is None else g.vertex_count
        vn0 += (len(tri) if pr.flat else g.vertex_count) if has_n else 0
    mtllib = ""
    if used:
        with open(os.path.join(folder, f"{stem}.mtl"), "w", encoding="utf-8", newline="\n") as fh:
            fh.write(_mtl(source, folder, stem, names))
        mtllib = f"mtllib {stem}.mtl\n"
    for s, e, frames in bake.chunks(bake.chunk_frames()):
        for k in range(s, e):
            name = f"{stem}_{frame_start + k:04d}.obj"
            parts = [f"# gltfbake {source.name} frame {frame_start + k} t={bake.times[k]:.9g}\n", mtllib]
            for key, head, vt, faces, rgb in prims:
                pos, nrm = frames[key]
                p = pos[k - s].astype(np.float64)
                v = vertex_lines("v", p) if rgb is None else vertex_lines("v", np.hstack([p, rgb]), tail=" %.6g %.6g %.6g")
                parts += [head, v, vt]
                if has_n:
                    parts.append(vertex_lines("vn", nrm[k - s].astype(np.float64)))
                parts.append(faces)
            with open(os.path.join(folder, name), "w", encoding="utf-8", newline="\n") as fh:
                fh.write("".join(parts))
    return len(bake.times)
