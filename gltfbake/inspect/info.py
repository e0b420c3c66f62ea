"""A summary of an asset (scenes, meshes, skins, animations, compression and extensions) as
plain data, for ``gltfbake info``."""
from __future__ import annotations

import os

import numpy as np

from ..errors import GltfbakeError
from ..skin.primitives import primitive_compression
from ..gltf.spec import FLOAT, TRIANGLE_FAN, TRIANGLE_STRIP, TRIANGLES


def summarize(asset) -> dict:
    g = asset.gltf
    nodes = g.nodes or []

    def node_name(i):
        n = nodes[i] if isinstance(i, int) and 0 <= i < len(nodes) else None
        return None if n is None else n.name

    instanced_by: dict = {}  # one pass over the nodes, not one per mesh
    for i, n in enumerate(nodes):
        if isinstance(n.mesh, int):
            instanced_by.setdefault(n.mesh, []).append(i)
    meshes = []
    for mi, mesh in enumerate(g.meshes or []):
        prims = [_primitive(asset, mi, pi, prim) for pi, prim in enumerate(mesh.primitives)]
        meshes.append({"index": mi, "name": mesh.name, "primitives": prims,
                       "vertices": sum(p["vertices"] for p in prims),
                       "triangles": sum(p["triangles"] or 0 for p in prims),
                       "instanced_by": instanced_by.get(mi, [])})
    skins = []
    for si, skin in enumerate(g.skins or []):
        skins.append({
            "index": si,
            "name": skin.name,
            "joints": [{"node": j, "name": node_name(j)} for j in (skin.joints or [])],
            "inverse_bind_matrices": skin.inverseBindMatrices is not None,
            "skeleton": skin.skeleton,
            "used_by": [i for i, n in enumerate(nodes) if n.skin == si],
        })
    animations = [_animation(asset, ai, anim, node_name) for ai, anim in enumerate(g.animations or [])]
    views = [{"index": i, "extension": v.compression_name,
              **{k: v.compression.get(k) for k in ("mode", "filter", "count", "byteStride")
                 if isinstance(v.compression, dict)}}
             for i, v in enumerate(g.bufferViews or []) if v.compression_name]
    instanced = [{"node": i, "name": n.name, "attributes": _instancing_attributes(n.instancing),
                  "instances": _instance_count(asset, i)}
                 for i, n in enumerate(nodes) if n.instancing is not None]
    return {
        "file": asset.name,
        "generator": g.generator,
        "scene": g.scene,
        "scenes": [{"index": i, "name": s.name, "nodes": s.nodes or []} for i, s in enumerate(g.scenes or [])],
        "nodes": len(nodes),
        "meshes": meshes,
        "skins": skins,
        "animations": animations,
        "compressed_buffer_views": views,
        "gpu_instancing": instanced,
        "bounds": rest_bounds(asset),
        "bytes": bytes_by_kind(asset),
        "extensions_used": g.extensionsUsed,
        "extensions_required": g.extensionsRequired,
    }


def _animation(asset, ai: int, anim, node_name) -> dict:
    clip = asset.clip(ai)
    return {
        "index": ai,
        "name": anim.name,
        "start": clip.start,
        "duration": clip.end,
        "channel_count": len(anim.channels or []),
        "keys": sum(asset.accessors.meta(sm.input, f"/animations/{ai}/samplers/{j}/input").count
                    for j, sm in enumerate(anim.samplers or [])),
        "channels": [{
            "node": ch.node,
            "node_name": node_name(ch.node),
            "path": ch.path,
            "interpolation": ch.sampler.interpolation,
            "keys": int(len(ch.sampler.times)),
            "first": float(ch.sampler.times[0]),
            "last": float(ch.sampler.times[-1]),
            "pointer": ch.target_pointer,
        } for ch in clip.channels],
        "ignored_pointers": sorted(set(clip.ignored)),
    }


def _primitive(asset, mi: int, pi: int, prim) -> dict:
    """A primitive's sizes as its accessors declare them (nothing decoded)."""
    acc, attrs = asset.accessors, prim.attributes
    ptr = f"/meshes/{mi}/primitives/{pi}"
    pos = attrs.get("POSITION")
    vertices = acc.meta(pos, f"{ptr}/attributes/POSITION").count if pos is not None else 0
    indices = acc.meta(prim.indices, f"{ptr}/indices").count if prim.indices is not None else None
    n = vertices if indices is None else indices
    triangles = n // 3 if prim.mode == TRIANGLES else max(n - 2, 0) if prim.mode in (TRIANGLE_STRIP, TRIANGLE_FAN) \
        else None
    return {"index": pi, "mode": prim.mode, "vertices": vertices, "indices": indices, "triangles": triangles,
            "attributes": sorted(attrs), "morph_targets": len(prim.targets),
            "influence_sets": sum(1 for a in attrs if a.startswith("JOINTS_")),
            "compression": primitive_compression(asset.gltf, mi, pi)}


def _declared_bounds(acc) -> np.ndarray | None:
    """[2, 3] from a float POSITION accessor's min and max, when they are three finite numbers each
    (integer and normalized ones are computed: their min/max are in stored units)."""
    if acc.componentType != FLOAT:
        return None
    try:
        b = np.array([acc.min, acc.max], np.float64)
    except (TypeError, ValueError):
        return None
    return b if b.shape == (2, 3) and np.all(np.isfinite(b)) and np.all(b[0] <= b[1]) else None


def rest_bounds(asset) -> dict | None:
    """The default scene's bounding box at rest, as glTF-Transform's ``inspect`` gives it: every
    POSITION's box (its declared min/max, else computed) through its node's rest world matrix
    (and GPU instances); skins and morph targets are not applied.  None without geometry."""
    g = asset.gltf
    try:
        world = asset.hierarchy.world_matrices(asset.hierarchy.rest_local[None])[0]
        corners = []
        for inst in asset.instances():
            m = world[inst.node]
            if inst.instance is not None:
                m = m @ asset.instance_matrices(inst.node)[inst.instance]
            for pi, prim in enumerate(g.meshes[inst.mesh].primitives):
                box = _primitive_box(asset, inst.mesh, pi, prim)
                if box is not None:
                    cube = np.stack(np.meshgrid(*box.T, indexing="ij"), -1).reshape(8, 3)
                    corners.append(cube @ m[:3, :3].T + m[:3, 3])
    except GltfbakeError:  # info describes broken files too: the bake reports what is wrong
        return None
    if not corners:
        return None
    pts = np.concatenate(corners)
    return {"min": pts.min(0).tolist(), "max": pts.max(0).tolist()}


def _primitive_box(asset, mi: int, pi: int, prim) -> np.ndarray | None:
    pos = prim.attributes.get("POSITION")
    if pos is None:
        return None
    ptr = f"/meshes/{mi}/primitives/{pi}/attributes/POSITION"
    box = _declared_bounds(asset.accessors.meta(pos, ptr))
    if box is None:
        if prim.draco is not None:
            from ..gltf.draco import decode_primitive

            decode_primitive(asset.doc, asset.accessors, mi, pi, prim)
        p = asset.accessors.floats(pos, ptr)
        box = np.stack([p.min(0), p.max(0)])
    return box


def bytes_by_kind(asset) -> dict:
    """Bytes the file stores for geometry (mesh accessors, Draco streams), animation (sampler
    keys and values), images (embedded or beside the file) and everything else its buffers hold,
    from the declarations: each buffer view counted once (meshopt: its compressed bytes)."""
    g = asset.gltf
    views = g.bufferViews or []
    kind: dict[int, str] = {}

    def claim(accessor, what):
        if not (isinstance(accessor, int) and 0 <= accessor < len(g.accessors)):
            return
        a = g.accessors[accessor]
        for v in [a.bufferView] + ([a.sparse.indices.bufferView, a.sparse.values.bufferView] if a.sparse else []):
            if isinstance(v, int) and 0 <= v < len(views):
                kind.setdefault(v, what)

    for mesh in g.meshes or []:
        for prim in mesh.primitives:
            for a in [*prim.attributes.values(), prim.indices, *(x for t in prim.targets for x in t.values())]:
                claim(a, "geometry")
            v = prim.draco.get("bufferView") if isinstance(prim.draco, dict) else None
            if isinstance(v, int) and 0 <= v < len(views):
                kind.setdefault(v, "geometry")
    for anim in g.animations or []:
        for sm in anim.samplers or []:
            claim(sm.input, "animation")
            claim(sm.output, "animation")
    out = {"geometry": 0, "animation": 0, "images": _external_image_bytes(asset), "other": 0}
    for img in g.images:
        v = img.get("bufferView")
        if isinstance(v, int) and 0 <= v < len(views):
            kind.setdefault(v, "images")
    for i, v in enumerate(views):
        out[kind.get(i, "other")] += _view_bytes(v)
    return out


def _view_bytes(v) -> int:
    n = v.compression.get("byteLength") if isinstance(v.compression, dict) else v.byteLength
    return n if isinstance(n, int) and n > 0 else 0


def _external_image_bytes(asset) -> int:
    """Images named by URI: the file's size beside the asset, a data: URI's decoded size."""
    from ..gltf.document import read_uri, resolve_uri

    total = 0
    for i, img in enumerate(asset.gltf.images):
        uri = img.get("uri")
        if not isinstance(uri, str):
            continue
        try:
            path = resolve_uri(asset.doc, uri, f"/images/{i}/uri")
            total += os.path.getsize(path) if path is not None else len(read_uri(asset.doc, uri, f"/images/{i}/uri"))
        except (GltfbakeError, OSError):
            continue  # missing or refused: the writers that copy images say so
    return total


def format_text(s: dict) -> str:
    out = [f"{s['file']}" + (f"  (generator: {s['generator']})" if s.get("generator") else "")]
    out.append(f"nodes: {s['nodes']}")
    for sc in s["scenes"]:
        mark = " (default)" if sc["index"] == (s["scene"] if s["scene"] is not None else 0) else ""
        out.append(f"scene {sc['index']}{_nm(sc['name'])}{mark}: root nodes {sc['nodes']}")
    for m in s["meshes"]:
        out.append(f"mesh {m['index']}{_nm(m['name'])}: {len(m['primitives'])} primitive(s), {m['vertices']:,} vertices, "
                   f"{m['triangles']:,} triangles, at node(s) {m['instanced_by']}")
        for p in m["primitives"]:
            extra = f", {p['morph_targets']} morph targets" if p["morph_targets"] else ""
            extra += f", {p['influence_sets']} influence set(s)" if p["influence_sets"] else ""
            extra += f", compressed with {p['compression']}" if p["compression"] else ""
            tris = f"{p['triangles']:,} triangles, " if p["triangles"] is not None else ""
            out.append(f"  primitive {p['index']}: {p['vertices']:,} vertices, {tris}mode {p['mode']}, "
                       f"attributes {', '.join(p['attributes'])}{extra}")
    for sk in s["skins"]:
        ibm = "inverse bind matrices" if sk["inverse_bind_matrices"] else "no inverse bind matrices (identity)"
        n = len(sk["joints"])
        out.append(f"skin {sk['index']}{_nm(sk['name'])}: {n} joint{'s' * (n != 1)}, {ibm}, used by node(s) {sk['used_by']}")
        for j, jt in enumerate(sk["joints"]):
            out.append(f"  joint {j}: node {jt['node']}{_nm(jt['name'])}")
    if not s["animations"]:
        out.append("animations: none")
    for a in s["animations"]:
        out.append(f"animation {a['index']}{_nm(a['name'])}: duration {a['duration']:.6g} s, {a['channel_count']} channel(s), "
                   f"{a['keys']:,} keys")
        for c in a["channels"]:
            via = f" (via {c['pointer']})" if c["pointer"] else ""
            out.append(f"  node {c['node']}{_nm(c['node_name'])} {c['path']}{via}: {c['interpolation']}, "
                       f"{c['keys']} keys, {c['first']:.6g} .. {c['last']:.6g} s")
        for ptr in a["ignored_pointers"]:
            out.append(f"  {ptr}: KHR_animation_pointer target a bake does not move (ignored)")
    for v in s["compressed_buffer_views"]:
        out.append(f"buffer view {v['index']}: {v['extension']}, {v.get('mode')}, filter {v.get('filter') or 'NONE'}, "
                   f"{v.get('count')} x {v.get('byteStride')} bytes")
    for n in s["gpu_instancing"]:
        out.append(f"node {n['node']}{_nm(n['name'])}: EXT_mesh_gpu_instancing, {n['instances']} instances "
                   f"({', '.join(n['attributes'])})")
    if s["bounds"]:
        out.append("bounds at rest: min ({}), max ({})".format(*(", ".join(f"{x:.6g}" for x in s["bounds"][k])
                                                                for k in ("min", "max"))))
    out.append("bytes: " + ", ".join(f"{k} {v:,}" for k, v in s["bytes"].items()))
    if s["extensions_used"]:
        out.append(f"extensions used: {', '.join(s['extensions_used'])}")
    return "\n".join(out)


def _instancing_attributes(ext) -> list:
    attrs = ext.get("attributes") if isinstance(ext, dict) else None
    return sorted(attrs) if isinstance(attrs, dict) else []  # anything else: the bake says what is wrong


def _instance_count(asset, node: int):
    from ..errors import GltfbakeError

    try:
        return len(asset.instance_matrices(node))
    except GltfbakeError:  # info describes broken files too: the bake reports what is wrong
        return None


def _nm(name) -> str:
    return f" {name!r}" if name else ""
