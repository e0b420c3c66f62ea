"""A summary of an asset (scenes, meshes, skins, animations, compression and extensions) as
plain data, for ``gltfbake info``."""
from __future__ import annotations

from .primitives import primitive_compression


def summarize(asset) -> dict:
    g = asset.gltf
    acc = asset.accessors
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
        prims = []
        for pi, prim in enumerate(mesh.primitives):
            attrs = prim.attributes
            pos = attrs.get("POSITION")
            prims.append({
                "index": pi,
                "mode": prim.mode,
                "vertices": acc.meta(pos, f"/meshes/{mi}/primitives/{pi}/attributes/POSITION").count if pos is not None else 0,
                "indices": (acc.meta(prim.indices, f"/meshes/{mi}/primitives/{pi}/indices").count
                            if prim.indices is not None else None),
                "attributes": sorted(attrs),
                "morph_targets": len(prim.targets),
                "influence_sets": sum(1 for a in attrs if a.startswith("JOINTS_")),
                "compression": primitive_compression(g, mi, pi),
            })
        meshes.append({"index": mi, "name": mesh.name, "primitives": prims,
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
    animations = []
    for ai, anim in enumerate(g.animations or []):
        clip = asset.clip(ai)
        animations.append({
            "index": ai,
            "name": anim.name,
            "start": clip.start,
            "duration": clip.end,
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
        })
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
        "extensions_used": g.extensionsUsed,
        "extensions_required": g.extensionsRequired,
    }


def format_text(s: dict) -> str:
    out = [f"{s['file']}" + (f"  (generator: {s['generator']})" if s.get("generator") else "")]
    out.append(f"nodes: {s['nodes']}")
    for sc in s["scenes"]:
        mark = " (default)" if sc["index"] == (s["scene"] if s["scene"] is not None else 0) else ""
        out.append(f"scene {sc['index']}{_nm(sc['name'])}{mark}: root nodes {sc['nodes']}")
    for m in s["meshes"]:
        out.append(f"mesh {m['index']}{_nm(m['name'])}: {len(m['primitives'])} primitive(s), at node(s) {m['instanced_by']}")
        for p in m["primitives"]:
            extra = f", {p['morph_targets']} morph targets" if p["morph_targets"] else ""
            extra += f", {p['influence_sets']} influence set(s)" if p["influence_sets"] else ""
            extra += f", compressed with {p['compression']}" if p["compression"] else ""
            out.append(f"  primitive {p['index']}: {p['vertices']} vertices, mode {p['mode']}, "
                       f"attributes {', '.join(p['attributes'])}{extra}")
    for sk in s["skins"]:
        ibm = "inverse bind matrices" if sk["inverse_bind_matrices"] else "no inverse bind matrices (identity)"
        out.append(f"skin {sk['index']}{_nm(sk['name'])}: {len(sk['joints'])} joints, {ibm}, used by node(s) {sk['used_by']}")
        for j, jt in enumerate(sk["joints"]):
            out.append(f"  joint {j}: node {jt['node']}{_nm(jt['name'])}")
    if not s["animations"]:
        out.append("animations: none")
    for a in s["animations"]:
        out.append(f"animation {a['index']}{_nm(a['name'])}: duration {a['duration']:.6g} s, {len(a['channels'])} channel(s)")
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
    if s["extensions_used"]:
        out.append(f"extensions used: {', '.join(s['extensions_used'])}")
    return "\n".join(out)


def _instancing_attributes(ext) -> list:
    attrs = ext.get("attributes") if isinstance(ext, dict) else None
    return sorted(attrs) if isinstance(attrs, dict) else []  # anything else: the bake says what is wrong


def _instance_count(asset, node: int):
    from .errors import GltfbakeError

    try:
        return len(asset.instance_matrices(node))
    except GltfbakeError:  # info describes broken files too: the bake reports what is wrong
        return None


def _nm(name) -> str:
    return f" {name!r}" if name else ""
