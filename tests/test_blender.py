"""gltfbake's outputs opened in Blender as a user opens them, frame by frame, and Blender's own
evaluation of the source assets.  Blender runs once, headless, over every case
(tests/blender/dump.py reads, this file judges); where Blender is not installed these tests are
skipped with the reason (.ci/run installs Debian's ``blender``).

Blender's axes: a glTF file's (x, y, z) is Blender's (x, -z, y) after its glTF importer; the OBJ
files and caches are imported with forward +Y / up +Z, which changes nothing.
"""
import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from shared import REPO, asset_file, diag, shared_dir
from shared import invoke as cli

SAMPLES = os.path.join(REPO, "samples")
DUMP = os.path.join(REPO, "tests", "blender", "dump.py")


def bake(*args):
    r = cli("bake", *args, "-q")
    assert r.returncode == 0, r.stderr


def to_blender(p):
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def angles(a, b):
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))


@pytest.fixture(scope="module")
def blender(tmp_path_factory):
    """Every case baked, Blender run once over all of them: (results, bakes, folder)."""
    exe = shutil.which("blender")
    if exe is None:
        pytest.skip("Blender is not installed (Debian: apt-get install blender python3-numpy; .ci/run does it)")
    d = tmp_path_factory.mktemp("blender")
    from shared import tetra_asset

    arm = os.path.join(SAMPLES, "arm2d.glb")
    tetra = tetra_asset(d / "tetra.glb")
    jobs, bakes = {}, {}

    def npz(name, src, *opts):
        bake(src, "-o", d / f"{name}.npz", *opts)
        bakes[name] = np.load(d / f"{name}.npz")
        return bakes[name]

    # OBJ sequences
    for name, src, opts in (("arm_obj", arm, ("-a", "bend", "--fps", 10)), ("tetra_obj", tetra, ("--frames", 4))):
        n = len(npz(name, src, *opts)["times"])
        bake(src, "-o", d / name, "--format", "obj", *opts)
        stem = os.path.splitext(os.path.basename(src))[0]
        jobs[name] = {"kind": "obj", "files": [str(d / name / f"{stem}_{k:04d}.obj") for k in range(n)]}
    if shared_dir():  # textured: six objects, UVs, positions and normals
        char = asset_file("character")
        n = len(npz("character_obj", char, "-a", "walk", "--frames", 3)["times"])
        bake(char, "-o", d / "character_obj", "--format", "obj", "-a", "walk", "--frames", 3)
        jobs["character_obj"] = {"kind": "obj", "files": [str(d / "character_obj" / f"character_{k:04d}.obj")
                                                          for k in range(n)]}
    # point caches through a Mesh Cache modifier, on their rest meshes
    for name, clip, fps, fmt, mode, start in (("arm_pc2", "bend", 30, "PC2", "FRAME", 0),
                                              ("arm_pc2_from1", "wave", 24, "PC2", "FRAME", 1),
                                              ("arm_mdd", "wave", 25, "MDD", "FRAME", 0),
                                              ("arm_mdd_time", "bend", 30, "MDD", "TIME", 0)):
        n = len(npz(name, arm, "-a", clip, "--fps", fps)["times"])
        first = ("--frame-start", start) if fmt == "PC2" else ()  # MDD stores times, not frame numbers
        bake(arm, "-o", d / name, "--format", fmt.lower(), "-a", clip, "--fps", fps, *first)
        base = d / name / "arm2d_arm_mesh_arm"  # named after the glTF node "arm_mesh" and its mesh "arm"
        jobs[name] = {"kind": "cache", "rest": f"{base}.obj", "cache": f"{base}.{fmt.lower()}", "format": fmt,
                      "fps": fps, "frames": n, "time_mode": mode, "frame_start": start}
    # the morph-target replay, played back as shape keys at the baked times
    for name, src, opts, fps in (("arm_replay", arm, ("-a", "bend", "--fps", 10), 10),
                                 ("twist_replay", os.path.join(SAMPLES, "twist_bar.glb"), ("--fps", 24), 24)):
        t = npz(name, src, *opts)["times"]
        bake(src, "-o", d / f"{name}.glb", *opts)
        jobs[name] = {"kind": "gltf", "file": str(d / f"{name}.glb"), "fps": fps, "frames": (t * fps).tolist()}
    # the skinned replays (--replay skin: the refit, and a decomposition of a DQS bake) played by
    # Blender's armature at the baked times
    for name, src, clip, opts in (("arm_skin", arm, "bend", ("-a", "bend")),
                                  ("twist_skin_bones", os.path.join(SAMPLES, "twist_bar.glb"), "twist",
                                   ("--skinning", "dqs", "--bones", "8"))):
        t = npz(name, src, "--fps", 24, *[o for o in opts if o not in ("--bones", "8")])["times"]
        bake(src, "-o", d / f"{name}.glb", "--fps", 24, "--replay", "skin", *opts)
        jobs[name] = {"kind": "gltf", "file": str(d / f"{name}.glb"), "fps": 24, "frames": (t * 24).tolist(),
                      "action": clip, "slerp": True}
    # Blender's own evaluation of the sources: on a 24 fps grid (rotations slerped, see dump.py),
    # and at the keys only for CUBICSPLINE, whose tangents Blender's importer does not keep
    grid, keys = ("--fps", 24), ("--keys",)
    sources = [("arm_bend", arm, "bend", grid), ("arm_wave", arm, "wave", keys),
               ("twist", os.path.join(SAMPLES, "twist_bar.glb"), "twist", grid)]
    if shared_dir():
        sources += [(f"fox_{c}", asset_file("Fox"), c, grid) for c in ("Survey", "Walk", "Run")]
        sources += [("character_walk", asset_file("character"), "walk", grid)]
    for name, src, clip, when in sources:
        t = npz(name, src, "-a", clip, *when)["times"]
        jobs[name] = {"kind": "gltf", "file": str(src), "fps": 24, "frames": (t * 24).tolist(), "action": clip,
                      "slerp": True}
    # Blender's "Preserve Volume" (its dual-quaternion skinning) beside gltfbake's --skinning dqs
    for name, src, clip in (("arm_dqs", arm, "bend"), ("twist_dqs", os.path.join(SAMPLES, "twist_bar.glb"), "twist")):
        t = npz(name, src, "-a", clip, "--fps", 24, "--skinning", "dqs")["times"]
        jobs[name] = {"kind": "gltf", "file": str(src), "fps": 24, "frames": (t * 24).tolist(), "action": clip,
                      "slerp": True, "preserve_volume": True}
    # USD output through Blender's USD importer, where this Blender has one
    t = npz("arm_usd", arm, "-a", "bend", "--fps", 10)["times"]
    bake(arm, "-o", d / "arm_usd.usda", "-a", "bend", "--fps", 10)
    jobs["arm_usd"] = {"kind": "usd", "file": str(d / "arm_usd.usda"), "fps": 10, "frames": (t * 10).tolist()}
    with open(d / "jobs.json", "w") as fh:
        json.dump(jobs, fh)
    r = subprocess.run([exe, "-b", "--factory-startup", "--python-exit-code", "1", "--python", DUMP, "--",
                        str(d / "jobs.json"), str(d / "blender.npz")], capture_output=True, text=True, timeout=600)
    if r.returncode != 0 or not (d / "blender.npz").exists():
        pytest.fail(f"Blender failed: {r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    return np.load(d / "blender.npz"), bakes, d


def _only(results, tag, suffix="/positions"):
    keys = [k for k in results.files if k.startswith(tag + "/") and k.endswith(suffix)]
    assert len(keys) == 1, keys
    return results[keys[0]]


def test_obj_positions_and_normals_as_blender_imports_them(blender):
    res, bakes, _ = blender
    ref = bakes["arm_obj"]
    p = ref["node3_mesh0_prim0/positions"]
    got = _only(res, "arm_obj")
    assert got.shape == p.shape
    assert np.abs(got - p).max() / diag(p) < 1e-6
    loops_n = _only(res, "arm_obj", "/loop_normals")
    vi = _only(res, "arm_obj", "/loop_vertices")
    assert angles(loops_n, ref["node3_mesh0_prim0/normals"][:, vi]).max() < 0.1


def _uvs(path, mesh):
    """TEXCOORD_0 of ``mesh``'s first primitive, read with pygltflib (float VEC2, as the asset has)."""
    from pygltflib import GLTF2

    g = GLTF2.load(path)
    acc = g.accessors[g.meshes[mesh].primitives[0].attributes.TEXCOORD_0]
    view = g.bufferViews[acc.bufferView]
    with open(os.path.join(os.path.dirname(path), g.buffers[view.buffer].uri), "rb") as fh:
        data = fh.read()
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    assert acc.componentType == 5126 and (view.byteStride or 8) == 8
    return np.frombuffer(data, "<f4", count=acc.count * 2, offset=start).reshape(-1, 2)


def test_obj_of_a_textured_asset_positions_normals_and_uvs(blender):
    res, bakes, _ = blender
    if "character_obj" not in bakes:
        pytest.skip("../shared (the third-party assets) is not beside this clone")
    ref = bakes["character_obj"]
    src = asset_file("character")
    keys = sorted(k[: -len("/positions")] for k in ref.files if k.endswith("/positions"))
    assert len(keys) == 6
    from pygltflib import GLTF2

    g = GLTF2.load(src)
    # Blender's objects carry the glTF node and mesh names ("leg-left" + "leg-left"), made identifiers
    names = {}
    for key in keys:
        node = g.nodes[int(key[len("node"):].split("_")[0])]
        names[key] = f"{node.name}_{g.meshes[node.mesh].name}".replace("-", "_")
    assert sorted({k.split("/")[1] for k in res.files if k.startswith("character_obj/")}) == sorted(names.values())
    for key in keys:
        p, obj = ref[f"{key}/positions"], f"character_obj/{names[key]}"
        assert np.abs(res[f"{obj}/positions"] - p).max() / diag(p) < 1e-6
        vi = res[f"{obj}/loop_vertices"]
        assert angles(res[f"{obj}/loop_normals"], ref[f"{key}/normals"][:, vi]).max() < 0.1
        uv = _uvs(src, int(key.split("_mesh")[1].split("_")[0]))[vi]
        np.testing.assert_allclose(res[f"{obj}/loop_uvs"], np.c_[uv[:, 0], 1 - uv[:, 1]], atol=1e-6)


def test_obj_flat_corner_normals_are_the_face_normals(blender):
    res, bakes, _ = blender
    p = bakes["tetra_obj"]["node0_mesh0_prim0/positions"]
    got = _only(res, "tetra_obj", "/loop_normals")  # [F, 12 corners, 3], 3 per face in face order
    tri = p[:, bakes["tetra_obj"]["node0_mesh0_prim0/indices"].astype(int)]
    true = np.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0])
    assert got.shape == (len(p), 12, 3)
    assert angles(got, np.repeat(true, 3, axis=1)).max() < 0.1


@pytest.mark.parametrize("case", ["arm_pc2", "arm_pc2_from1", "arm_mdd", "arm_mdd_time"])
def test_point_caches_in_a_mesh_cache_modifier(blender, case):
    res, bakes, _ = blender
    p = bakes[case]["node3_mesh0_prim0/positions"]
    got = res[f"{case}/positions"]
    assert got.shape == p.shape, (got.shape, p.shape)  # every frame, none dropped
    assert np.abs(got - p).max() / diag(p) < 1e-6


def _one_mesh_error(blender, case) -> float:
    """A one-primitive case imported from glTF: Blender's positions against the NPZ's, every frame."""
    res, bakes, _ = blender
    (key,) = [k for k in bakes[case].files if k.endswith("/positions")]
    p = to_blender(bakes[case][key])
    got = _only(res, case)
    assert got.shape == p.shape
    return float(np.abs(got - p).max()) / diag(p)


@pytest.mark.parametrize("case", ["arm_replay", "twist_replay"])
def test_replay_shape_keys_at_the_baked_times(blender, case):
    assert _one_mesh_error(blender, case) < 1e-6


@pytest.mark.parametrize("case", ["arm_skin", "twist_skin_bones"])
def test_skinned_replay_plays_in_blender_within_its_reported_error(blender, case):
    """Blender's importer builds an armature of the replay's joints and plays its action: the
    bake within the error the file reports (the refit: float rounding; 8 new bones on a DQS bake)."""
    from shared import read_gltf

    _, _, d = blender
    reported = read_gltf(d / f"{case}.glb")[0]["asset"]["extras"]["gltfbake"]["skin"]["max_position_error"]
    assert _one_mesh_error(blender, case) <= reported + 2e-6, reported


@pytest.mark.parametrize("case", ["arm_bend", "arm_wave", "twist", "fox_Survey", "fox_Walk", "fox_Run",
                                  "character_walk"])
def test_blender_evaluates_the_sources_as_gltfbake_does(blender, case):
    res, bakes, _ = blender
    if case not in bakes:
        pytest.skip("../shared (the third-party assets) is not beside this clone")
    ref = bakes[case]
    keys = sorted(k for k in ref.files if k.endswith("/positions"))
    objs = sorted({k.split("/")[1] for k in res.files if k.startswith(case + "/")})
    assert len(objs) == len(keys)
    got = {o: res[f"{case}/{o}/positions"] for o in objs}
    for key in keys:  # Blender names objects after nodes; match each bake by its vertex count and data
        p = to_blender(ref[key])
        errs = [np.abs(g - p).max() / diag(p) for g in got.values() if g.shape == p.shape]
        assert errs and min(errs) < 2e-6, (key, errs)


@pytest.mark.parametrize("case", ["arm_dqs", "twist_dqs"])
def test_blenders_preserve_volume_is_the_same_dual_quaternion_skinning(blender, case):
    """On rigid joints (no scale: where Blender's and UsdSkel's scale handling cannot differ)
    Blender's Armature modifier with Preserve Volume gives gltfbake's --skinning dqs."""
    assert _one_mesh_error(blender, case) < 2e-6


def test_usd_output_plays_back_in_blenders_usd_importer(blender):
    res, bakes, _ = blender
    if "arm_usd/unsupported" in res.files:
        pytest.skip("this Blender is built without USD support (Debian's blender 3.4 has no wm.usd_import)")
    p = bakes["arm_usd"]["node3_mesh0_prim0/positions"]
    got = _only(res, "arm_usd")
    assert got.shape == p.shape
    # the importer turns USD's Y up into Blender's Z up
    assert min(np.abs(got - p).max(), np.abs(got - to_blender(p)).max()) / diag(p) < 1e-6
