"""Run by tests/test_blender5.py in a Python that has the ``bpy`` wheel (Blender 5 as a module):
import a file with Blender's own importer (``usd``: ``wm.usd_import``; ``gltf``: its current glTF
importer) and write every mesh's evaluated world-space vertices at frames 0..N-1 to an NPZ, in
glTF's axes (Blender is Z up: glTF (x, y, z) is Blender (x, -z, y)).  Arguments: one or more
jobs of four (kind, path, out, frames), each from factory settings, so that Blender starts once."""
import sys

import bpy
import numpy as np


def main(kind: str, path: str, out: str, frames: int) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if kind == "usd":
        result = bpy.ops.wm.usd_import(filepath=path)
    else:
        result = bpy.ops.import_scene.gltf(filepath=path)
    if result != {"FINISHED"}:
        raise SystemExit(f"import of {path} gave {result}")
    scene = bpy.context.scene
    meshes = [o for o in bpy.data.objects if o.type == "MESH"]
    got = {o.name: [] for o in meshes}
    for f in range(frames):
        scene.frame_set(f)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for o in meshes:
            ev = o.evaluated_get(depsgraph)
            me = ev.to_mesh()
            co = np.empty(len(me.vertices) * 3, np.float64)
            me.vertices.foreach_get("co", co)
            m = np.array(ev.matrix_world)
            world = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
            got[o.name].append(np.stack([world[:, 0], world[:, 2], -world[:, 1]], 1))
            ev.to_mesh_clear()
    np.savez(out, **{name: np.array(v) for name, v in got.items()}, fps=scene.render.fps / scene.render.fps_base)


if __name__ == "__main__":
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    for i in range(0, len(args), 4):
        main(args[i], args[i + 1], args[i + 2], int(args[i + 3]))
