"""Runs inside Blender (``blender -b --factory-startup --python dump.py -- JOB.json OUT.npz``):
imports files the way a user does and writes what Blender then holds, frame by frame, for the
tests to compare with gltfbake's NPZ bakes (tests/test_blender.py).  It computes no errors
itself: it is a reader, and the judging happens in the test.

Each job entry is one of
  {"kind": "obj", "files": [...]}                          OBJ import (File > Import > Wavefront)
  {"kind": "cache", "rest": OBJ, "cache": PC2|MDD, "format": "PC2"|"MDD", "fps": F, "frames": N,
   "time_mode": "FRAME"|"TIME", "frame_start": S}          rest mesh + Mesh Cache modifier
  {"kind": "gltf", "file": GLB, "fps": F, "frames": [...], "action": NAME or null}
                                                           glTF import, evaluated at (fractional) frames
and writes, under "{entry}/...": positions [frames, V, 3] of every mesh object (world space,
Blender's axes), and for OBJ the loop normals, loop vertex indices and loop UVs.
"""
import json
import sys

import numpy

if not hasattr(numpy, "bool"):  # Blender 3.4's glTF importer uses numpy.bool, gone since numpy 1.24
    numpy.bool = numpy.bool_

import bpy  # noqa: E402

np = numpy


def fresh():
    bpy.ops.wm.read_factory_settings(use_empty=True)


def world_positions(obj):
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    me = ev.to_mesh()
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    co = co.reshape(-1, 3)
    m = np.array(obj.matrix_world)
    return co @ m[:3, :3].T + m[:3, 3]


def meshes():
    return sorted((o for o in bpy.context.scene.objects if o.type == "MESH"), key=lambda o: o.name)


def loops(obj):
    me = obj.data
    me.calc_normals_split()
    n = np.empty(len(me.loops) * 3)
    me.loops.foreach_get("normal", n)
    vi = np.empty(len(me.loops), np.int64)
    me.loops.foreach_get("vertex_index", vi)
    uv = None
    if me.uv_layers:
        uv = np.empty(len(me.loops) * 2)
        me.uv_layers[0].data.foreach_get("uv", uv)
        uv = uv.reshape(-1, 2)
    return n.reshape(-1, 3), vi, uv


def do_obj(job, out, tag):
    for f, path in enumerate(job["files"]):
        fresh()
        bpy.ops.wm.obj_import(filepath=path, forward_axis="Y", up_axis="Z")  # no axis change
        for o in meshes():
            out.setdefault(f"{tag}/{o.name}/positions", []).append(world_positions(o))
            n, vi, uv = loops(o)
            out.setdefault(f"{tag}/{o.name}/loop_normals", []).append(n)
            if f == 0:
                out[f"{tag}/{o.name}/loop_vertices"] = vi
                if uv is not None:
                    out[f"{tag}/{o.name}/loop_uvs"] = uv


def do_cache(job, out, tag):
    fresh()
    scene = bpy.context.scene
    scene.render.fps = int(job["fps"])
    scene.render.fps_base = scene.render.fps / job["fps"]
    bpy.ops.wm.obj_import(filepath=job["rest"], forward_axis="Y", up_axis="Z")
    (obj,) = meshes()
    mod = obj.modifiers.new("cache", "MESH_CACHE")
    mod.cache_format = job["format"]
    mod.filepath = job["cache"]
    mod.time_mode = job.get("time_mode", "FRAME")
    mod.frame_start = job.get("frame_start", 0.0)
    frames = []
    for f in range(job["frames"]):
        scene.frame_set(f + int(job.get("frame_start", 0)))
        frames.append(world_positions(obj))
    out[f"{tag}/positions"] = np.array(frames)


def do_gltf(job, out, tag):
    fresh()
    scene = bpy.context.scene
    scene.render.fps = int(job["fps"])  # the importer turns key times into frames at this rate
    bpy.ops.import_scene.gltf(filepath=job["file"])
    action = job.get("action")
    if action:
        choose_clip(scene, action)
    if job.get("preserve_volume"):  # Blender's own dual-quaternion skinning
        for o in scene.objects:
            for m in getattr(o, "modifiers", []):
                if m.type == "ARMATURE":
                    m.use_deform_preserve_volume = True
    if job.get("slerp"):
        for a in {o.animation_data.action for o in scene.objects if o.animation_data and o.animation_data.action}:
            slerp_between_keys(a, job["frames"])
    for frame in job["frames"]:
        whole = int(np.floor(frame))
        scene.frame_set(whole, subframe=float(frame - whole))
        for o in meshes():
            out.setdefault(f"{tag}/{o.name}/positions", []).append(world_positions(o))


def choose_clip(scene, clip):
    """Make glTF animation ``clip`` the one that plays: the importer names its actions
    "{clip}_{object}", one per animated object; every pose and object transform the clip does
    not key goes back to its rest (Blender keeps whatever the last action left there)."""
    for o in scene.objects:
        if o.animation_data is None:
            continue
        o.animation_data.action = None
        for track in o.animation_data.nla_tracks:
            track.mute = True
        if o.type == "ARMATURE":
            for pb in o.pose.bones:
                pb.location = (0, 0, 0)
                pb.rotation_quaternion = (1, 0, 0, 0)
                pb.scale = (1, 1, 1)
        mine = [a for a in bpy.data.actions if a.name == f"{clip}_{o.name}"]
        if mine:
            o.animation_data.action = mine[0]


def slerp_between_keys(action, frames):
    """Blender interpolates quaternion keys component by component; glTF slerps.  Where a
    LINEAR segment of a rotation is sampled between its keys, insert the slerped key there
    (Blender's own mathutils slerp of Blender's own imported keys), so that the rest of the
    evaluation (hierarchy, bind poses, skinning) is what gets compared."""
    from mathutils import Quaternion

    groups = {}
    for fc in action.fcurves:
        if fc.data_path.endswith("rotation_quaternion"):
            groups.setdefault(fc.data_path, {})[fc.array_index] = fc
    for curves in groups.values():
        if len(curves) != 4:
            continue
        keys = [k.co[0] for k in curves[0].keyframe_points]
        linear = [k.interpolation == "LINEAR" for k in curves[0].keyframe_points]
        inserts = []
        for f in frames:
            i = next((i for i in range(len(keys) - 1) if keys[i] < f < keys[i + 1]), None)
            if i is None or not linear[i] or any(abs(f - k) < 1e-4 for k in keys):
                continue
            q0 = Quaternion([curves[c].keyframe_points[i].co[1] for c in range(4)])
            q1 = Quaternion([curves[c].keyframe_points[i + 1].co[1] for c in range(4)])
            inserts.append((f, q0.slerp(q1, (f - keys[i]) / (keys[i + 1] - keys[i]))))
        for f, q in inserts:
            for c in range(4):
                curves[c].keyframe_points.insert(f, q[c], options={"FAST"}).interpolation = "LINEAR"
        for c in range(4):
            curves[c].update()


def do_usd(job, out, tag):
    """USD import (File > Import > Universal Scene Description): point time samples come in as a
    Mesh Sequence Cache, evaluated at each time code."""
    fresh()
    if "usd_import" not in dir(bpy.ops.wm):  # a Blender built without USD (Debian's 3.4 is)
        out[f"{tag}/unsupported"] = np.ones(1)
        return
    scene = bpy.context.scene
    scene.render.fps = int(job["fps"])
    bpy.ops.wm.usd_import(filepath=job["file"])
    for frame in job["frames"]:
        whole = int(np.floor(frame))
        scene.frame_set(whole, subframe=float(frame - whole))
        for o in meshes():
            out.setdefault(f"{tag}/{o.name}/positions", []).append(world_positions(o))


def main():
    argv = sys.argv[sys.argv.index("--") + 1:]
    job_file, out_file = argv
    with open(job_file) as fh:
        jobs = json.load(fh)
    out = {}
    for tag, job in jobs.items():
        {"obj": do_obj, "cache": do_cache, "gltf": do_gltf, "usd": do_usd}[job["kind"]](job, out, tag)
    np.savez(out_file, **{k: np.asarray(v) for k, v in out.items()})


main()
