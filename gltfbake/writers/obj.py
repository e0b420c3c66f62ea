"""OBJ sequences: ``DIR/<stem>_<frame:04d>.obj`` per frame, every primitive an ``o`` object with
``v``, ``vt`` (TEXCOORD_0, V flipped to OBJ's bottom-left origin), ``vn`` and ``f`` lines, plus
one ``DIR/<stem>.mtl`` with each material's base colour and texture.  Positions are printed
with ``%.9g`` (enough digits to read back the same float32).  Frames are numbered from 0, or
from ``frame_start``.  Memory: one chunk of frames at a time."""
from __future__ import annotations

import os

import numpy as np

from . import chunk_frames
from .source import MIME_EXT, base_color, extra_attributes, material_index, texture_image


def _lines(prefix: str, arr: np.ndarray) -> str:
    if arr.size == 0:
        return ""
    row = prefix + " " + " ".join(["%.9g"] * arr.shape[1]) + "\n"
    return (row * len(arr)) % tuple(arr.ravel().tolist())


def _mtl(asset, folder, stem, used) -> str:
    out = [f"# gltfbake: materials of {asset.doc.name}\n"]
    for m in used:
        (r, g, b_, a), tex = base_color(asset, m)
        out.append(f"\nnewmtl material{m}\nKd {r:.6g} {g:.6g} {b_:.6g}\nd {a:.6g}\n")
        found = None if tex is None else texture_image(asset, tex,
                                                        f"/materials/{m}/pbrMetallicRoughness/baseColorTexture/index")
        if found is not None:
            data, mime, _ = found
            name = f"{stem}_texture{tex}{MIME_EXT.get(mime, '.bin')}"
            with open(os.path.join(folder, name), "wb") as fh:
                fh.write(data)
            out.append(f"map_Kd {name}\n")
    return "".join(out)


def write_obj(bake, folder, normals: bool = True, frame_start: int = 0, stem: str | None = None) -> int:
    asset = bake.asset
    stem = stem or os.path.splitext(asset.doc.name)[0]
    prims = []
    offset = 0
    used_materials = []
    for pr in bake.prims:
        g = pr.geom
        uv = extra_attributes(asset, g.mesh, g.primitive, ("TEXCOORD_0",)).get("TEXCOORD_0")
        m = material_index(asset, g.mesh, g.primitive)
        if m is not None and m not in used_materials:
            used_materials.append(m)
        tri = g.triangles.astype(np.int64) + 1 + offset
        has_n = normals and bake.normals
        # one index serves v, vt and vn (so the vertex count stays the glTF one): v/vt/vn, v/vt, v//vn or v
        tok = "%d" + ("/%d" if uv is not None else ("/" if has_n else "")) + ("/%d" if has_n else "")
        fmt = "f " + " ".join([tok] * 3) + "\n"
        faces = (fmt * len(tri)) % tuple(np.repeat(tri, 1 + (uv is not None) + has_n, axis=1).ravel().tolist())
        vt = "" if uv is None else _lines("vt", np.stack([uv[:, 0], 1.0 - uv[:, 1]], 1).astype(np.float64))
        usemtl = f"usemtl material{m}\n" if m is not None else ""
        prims.append((pr.key, vt, usemtl + faces, has_n))
        offset += g.vertex_count
    mtllib = ""
    if used_materials:
        with open(os.path.join(folder, f"{stem}.mtl"), "w", encoding="utf-8", newline="\n") as fh:
            fh.write(_mtl(asset, folder, stem, used_materials))
        mtllib = f"mtllib {stem}.mtl\n"
    for s, e, frames in bake.chunks(chunk_frames(bake)):
        for k in range(s, e):
            name = f"{stem}_{frame_start + k:04d}.obj"
            parts = [f"# gltfbake {asset.doc.name} frame {frame_start + k} t={bake.times[k]:.9g}\n", mtllib]
            for key, vt, faces, has_n in prims:
                pos, nrm = frames[key]
                parts += [f"o {key}\n", _lines("v", pos[k - s].astype(np.float64)), vt]
                if has_n:
                    parts.append(_lines("vn", nrm[k - s].astype(np.float64)))
                parts.append(faces)
            with open(os.path.join(folder, name), "w", encoding="utf-8", newline="\n") as fh:
                fh.write("".join(parts))
    return len(bake.times)
