"""USD output, read back by usd-core itself (pxr), checked by the validators usdchecker
runs, and against the NPZ bake at every time code."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from shared import ARM, ARM_GLB, TWIST, asset_file, full_disk, invoke, shared_dir, signal_when
from shared import invoke as cli

pxr = pytest.importorskip("pxr", reason='usd-core is not installed (pip install "gltfbake[usd]")')
from pxr import Usd, UsdGeom, UsdShade, UsdValidation  # noqa: E402


def sources():
    out = [("arm", ARM_GLB, ("-a", "wave", "--fps", 12)), ("twist", TWIST, ("--fps", 10))]
    if shared_dir():
        out += [("fox", asset_file("Fox"), ("-a", "Walk", "--fps", 10)),
                ("character", asset_file("character"), ("-a", "walk", "--frames", 5)),
                ("morph", asset_file("AnimatedMorphCube"), ("--frames", 7))]
    return out


def validate(path):
    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    return [f"{e.GetName()}: {e.GetMessage()}" for e in ctx.Validate(Usd.Stage.Open(str(path)))]


@pytest.mark.parametrize("name,src,opts", sources(), ids=[s[0] for s in sources()])
@pytest.mark.parametrize("ext", [".usda", ".usd"])
def test_points_and_normals_at_every_time_code_equal_the_npz(tmp_path, name, src, opts, ext):
    out = tmp_path / f"{name}{ext}"
    r = cli("bake", src, "-o", out, *opts)
    assert r.returncode == 0, r.stderr
    assert cli("bake", src, "-o", tmp_path / "ref.npz", *opts).returncode == 0
    assert validate(out) == []
    stage = Usd.Stage.Open(str(out))
    fps = stage.GetTimeCodesPerSecond()
    assert UsdGeom.GetStageUpAxis(stage) == "Y" and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    with np.load(tmp_path / "ref.npz") as d:
        times = d["times"]
        man = json.loads(d["manifest"].item())
        assert stage.GetStartTimeCode() == pytest.approx(times[0] * fps)
        assert stage.GetEndTimeCode() == pytest.approx(times[-1] * fps)
        meshes = {m.GetCustomDataByKey("gltfbake")["key"]: UsdGeom.Mesh(m)
                  for m in stage.Traverse() if m.IsA(UsdGeom.Mesh)}
        assert sorted(meshes) == sorted(man["primitives"])
        for key, mesh in meshes.items():
            tri = d[f"{key}/indices"]
            assert list(mesh.GetFaceVertexCountsAttr().Get()) == [3] * len(tri)
            np.testing.assert_array_equal(np.array(mesh.GetFaceVertexIndicesAttr().Get()), tri.reshape(-1))
            assert mesh.GetOrientationAttr().Get() == "rightHanded" and mesh.GetSubdivisionSchemeAttr().Get() == "none"
            flat = f"{key}/face_normals" in d.files
            assert mesh.GetNormalsInterpolation() == ("uniform" if flat else "vertex")
            normals = d[f"{key}/face_normals" if flat else f"{key}/normals"]
            for f, t in enumerate(times):
                code = Usd.TimeCode(t * fps)
                np.testing.assert_array_equal(np.array(mesh.GetPointsAttr().Get(code)), d[f"{key}/positions"][f])
                np.testing.assert_array_equal(np.array(mesh.GetNormalsAttr().Get(code)), normals[f])
                lo, hi = np.array(mesh.GetExtentAttr().Get(code))
                np.testing.assert_allclose([lo, hi], [d[f"{key}/positions"][f].min(0), d[f"{key}/positions"][f].max(0)],
                                           atol=1e-6)


def test_uvs_materials_and_the_same_bytes(tmp_path):
    if not shared_dir():
        pytest.skip("../shared (the third-party assets) is not beside this clone")
    src = asset_file("character")
    a, b = tmp_path / "a" / "c.usda", tmp_path / "b" / "c.usda"
    a.parent.mkdir()
    b.parent.mkdir()
    assert cli("bake", src, "-o", a, "--frames", 3).returncode == 0
    assert cli("bake", src, "-o", b, "--frames", 3).returncode == 0
    assert a.read_bytes() == b.read_bytes() and sorted(os.listdir(a.parent)) == ["c.usda", "c_texture0.png"]
    stage = Usd.Stage.Open(str(a))
    mesh = next(UsdGeom.Mesh(m) for m in stage.Traverse() if m.IsA(UsdGeom.Mesh))
    st = np.array(UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st").Get())
    import gltfbake

    asset = gltfbake.load(src)
    key = mesh.GetPrim().GetCustomDataByKey("gltfbake")["key"]
    m, p = int(key.split("_mesh")[1].split("_")[0]), 0
    uv = asset.accessors.floats(asset.gltf.meshes[m].primitives[p].attributes["TEXCOORD_0"])
    np.testing.assert_allclose(st, np.c_[uv[:, 0], 1 - uv[:, 1]], atol=1e-7)
    material, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
    shaders = {s.GetPrim().GetName(): s for s in (UsdShade.Shader(c) for c in material.GetPrim().GetChildren())}
    assert shaders["Surface"].GetIdAttr().Get() == "UsdPreviewSurface"
    assert shaders["BaseColor"].GetInput("file").Get().path == "./c_texture0.png"
    assert validate(a) == []


def test_all_animations_write_one_file_per_clip(tmp_path):
    r = cli("bake", ARM, "-o", tmp_path / "arm.usda", "--all-animations", "--fps", 5)
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["arm_bend.usda", "arm_wave.usda"]
    assert Usd.Stage.Open(str(tmp_path / "arm_wave.usda")).GetEndTimeCode() == pytest.approx(10.0)


def test_uneven_times_land_on_fractional_time_codes(tmp_path):
    assert cli("bake", ARM, "-o", tmp_path / "u.usda", "--times", "0,0.1,0.55,1").returncode == 0
    stage = Usd.Stage.Open(str(tmp_path / "u.usda"))
    mesh = next(UsdGeom.Mesh(m) for m in stage.Traverse() if m.IsA(UsdGeom.Mesh))
    assert mesh.GetPointsAttr().GetTimeSamples() == pytest.approx([0, 3, 16.5, 30])


def test_without_usd_core_the_error_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pxr", None)  # as if usd-core were not installed: its import fails
    r = cli("bake", ARM, "-o", tmp_path / "x.usda")
    assert r.returncode == 2 and r.stderr.strip() == 'error: USD output needs usd-core: pip install "gltfbake[usd]"'
    assert os.listdir(tmp_path) == []


def test_a_full_disk_is_one_line_and_leaves_nothing(tmp_path):
    with full_disk(tmp_path / "full") as full:
        for name in ("a.usd", "a.usda"):
            r = cli("bake", ARM, "-o", full / name, "--fps", 240)
            assert r.returncode == 3, r.stderr
            assert r.stderr.strip() == f"error: cannot write {full / name}: No space left on device"
            assert os.listdir(full) == []


def test_sigterm_while_authoring_removes_everything(tmp_path):
    import signal

    from gltfbake.samples import scalable_rig

    scalable_rig(vertices=20_000, joints=16, duration=10.0).save(tmp_path / "rig.glb")
    out = tmp_path / "rig.usd"
    out.write_bytes(b"old")

    def authoring(err):  # its temporary file exists beside the output: the stage is being written
        return any(n.startswith(".gltfbake-") for n in os.listdir(tmp_path))

    # a real process (signal_when): SIGTERM is delivered to it
    code, err = signal_when(["bake", tmp_path / "rig.glb", "-o", out], authoring, signal.SIGTERM)
    assert code == 143, err
    assert "error: interrupted" in err and "Traceback" not in err
    assert out.read_bytes() == b"old" and sorted(os.listdir(tmp_path)) == ["rig.glb", "rig.usd"]


def _bound_colours(path):
    """{mesh prim name: (material prim path, diffuseColor)} as usd-core resolves the bindings."""
    stage = Usd.Stage.Open(str(path))
    out = {}
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh):
            material, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()
            surface = UsdShade.Shader(material.GetPrim().GetChild("Surface"))
            out[prim.GetName()] = (str(material.GetPath()), tuple(surface.GetInput("diffuseColor").Get()))
    return out


@pytest.mark.parametrize("names", [("Skin Tone", "Skin_Tone"), ("Skin", "Skin")])
def test_materials_named_alike_stay_two_materials(tmp_path, names):
    from gltfbake.gltf.builder import ARRAY_BUFFER, GltfBuilder
    from shared import TETRA

    b = GltfBuilder()
    colours = [(1.0, 0.0, 0.0), (0.0, 0.0, 1.0)]
    for i, (name, rgb) in enumerate(zip(names, colours)):
        b.add("materials", {"name": name, "pbrMetallicRoughness": {"baseColorFactor": [*rgb, 1.0]}})
        prim = {"attributes": {"POSITION": b.accessor(TETRA + [2 * i, 0, 0], target=ARRAY_BUFFER)}, "material": i}
        b.node(root=True, name=f"part{i}", mesh=b.add("meshes", {"primitives": [prim]}))
    b.save(tmp_path / "m.glb")
    r = invoke("bake", tmp_path / "m.glb", "-o", tmp_path / "m.usda", "-a", "none")
    assert r.exit_code == 0, r.stderr
    got = _bound_colours(tmp_path / "m.usda")
    assert got["part0"][1] == colours[0] and got["part1"][1] == colours[1]
    assert got["part0"][0] != got["part1"][0]
    assert validate(tmp_path / "m.usda") == []


@pytest.mark.parametrize("times,says", [("0,1e308", "not a finite number (--times, --fps)"),
                                        ("0,0.5,0.5,1", "distinct times"), ("0,1,0.5", "increasing")])
def test_times_usd_cannot_hold_are_refused(tmp_path, times, says):
    """A time code is seconds x fps: 1e308 s at 30 fps is infinite, and a repeated code would
    keep one of its two frames."""
    r = invoke("bake", ARM, "-o", tmp_path / "t.usda", "--times", times)
    assert r.exit_code == 2 and r.stderr.startswith("error: ") and says in r.stderr, r.stderr
    assert len(r.stderr.splitlines()) == 1 and os.listdir(tmp_path) == []


@pytest.mark.parametrize("name", ["mine.glb", "mine.npz", "mine", "mine.bake"])
def test_a_usd_output_is_the_named_file_or_refused(tmp_path, name):
    """``-o mine.glb --format usd`` wrote mine.usd (over whatever was there): a single-file
    output is written to the name given, so a name that does not fit the format is refused."""
    (tmp_path / "mine.usd").write_bytes(b"unrelated")
    r = invoke("bake", ARM, "-o", tmp_path / name, "--format", "usd")
    assert r.exit_code == 2 and "does not fit format usd: name it .usd, .usda, .usdc" in r.stderr, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["mine.usd"] and (tmp_path / "mine.usd").read_bytes() == b"unrelated"
    r = invoke("bake", ARM, "-o", tmp_path / "m.glb", "--format", "npz")  # the same rule for every file format
    assert r.exit_code == 2 and "does not fit format npz: name it .npz" in r.stderr
    r = invoke("bake", ARM, "-o", tmp_path / "m.USDA", "--format", "usd", "-a", "none")
    assert r.exit_code == 0 and Usd.Stage.Open(str(tmp_path / "m.USDA")).GetDefaultPrim().GetName() == "Bake"


def test_all_animations_share_one_copy_of_each_texture(tmp_path):
    if not shared_dir():
        pytest.skip("../shared (the third-party assets) is not beside this clone")
    src = asset_file("character")
    r = invoke("bake", src, "-o", tmp_path / "c.usda", "--all-animations", "--frames", 2)
    assert r.exit_code == 0, r.stderr
    clips = [a.name for a in __import__("pygltflib").GLTF2.load(src).animations]
    assert len(clips) > 1
    assert sorted(os.listdir(tmp_path)) == sorted([f"c_{c}.usda" for c in clips] + ["c_texture0.png"])
    for c in clips:
        stage = Usd.Stage.Open(str(tmp_path / f"c_{c}.usda"))
        files = {UsdShade.Shader(p).GetInput("file").Get().path for p in stage.Traverse()
                 if p.IsA(UsdShade.Shader) and UsdShade.Shader(p).GetInput("file")}
        assert files == {"./c_texture0.png"}


@pytest.mark.skipif(__import__("shutil").which("make") is None, reason="GNU make is not installed")
def test_depfile_names_each_clip_file_and_make_finds_them_up_to_date(tmp_path):
    """With --all-animations USD writes rig_bend.usda and rig_wave.usda: the depfile's targets
    are those files (not rig.usda, which never exists), so a second make is a no-op and touching
    the .bin (a dependency only the depfile names) rebakes."""
    from gltfbake.samples import arm2d

    arm2d(segments=4).save(tmp_path / "rig.gltf")  # with rig.bin beside it
    (tmp_path / "Makefile").write_text(
        f"GLTFBAKE = {sys.executable} -m gltfbake\n"
        "all: rig_bend.usda rig_wave.usda\n"
        "rig_bend.usda rig_wave.usda &: rig.gltf\n"
        "\t$(GLTFBAKE) bake $< -o rig.usda --all-animations --fps 5 --depfile rig.usda.d -q\n"
        "-include rig.usda.d\n")
    first = subprocess.run(["make", "-s"], cwd=tmp_path, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    assert (tmp_path / "rig.usda.d").read_text() == "rig_bend.usda rig_wave.usda: rig.gltf rig.bin\n"
    for goal in ("all", "rig_bend.usda", "rig_wave.usda"):  # -q: 0 = nothing to do
        assert subprocess.run(["make", "-q", goal], cwd=tmp_path).returncode == 0, goal
    for name in ("rig_bend.usda", "rig_wave.usda"):  # the outputs older than the .bin, no clock in the future
        earlier = os.path.getmtime(tmp_path / "rig.bin") - 10
        os.utime(tmp_path / name, (earlier, earlier))
    assert subprocess.run(["make", "-q"], cwd=tmp_path).returncode == 1
    assert subprocess.run(["make", "-s"], cwd=tmp_path).returncode == 0
    assert subprocess.run(["make", "-q"], cwd=tmp_path).returncode == 0


def test_a_mesh_named_like_the_materials_scope_keeps_its_own_prim(tmp_path):
    """A node named "Materials": its mesh is /Bake/Materials, so the materials go elsewhere
    (under a mesh, a material would make a gprim with children)."""
    from gltfbake.gltf.builder import ARRAY_BUFFER, GltfBuilder
    from shared import TETRA

    b = GltfBuilder()
    b.add("materials", {"name": "paint", "pbrMetallicRoughness": {"baseColorFactor": [0.0, 1.0, 0.0, 1.0]}})
    prim = {"attributes": {"POSITION": b.accessor(TETRA, target=ARRAY_BUFFER)}, "material": 0}
    b.node(root=True, name="Materials", mesh=b.add("meshes", {"primitives": [prim]}))
    b.save(tmp_path / "m.glb")
    assert invoke("bake", tmp_path / "m.glb", "-o", tmp_path / "m.usda", "-a", "none").exit_code == 0
    stage = Usd.Stage.Open(str(tmp_path / "m.usda"))
    assert stage.GetPrimAtPath("/Bake/Materials").IsA(UsdGeom.Mesh)
    assert stage.GetPrimAtPath("/Bake/Materials").GetChildren() == []
    assert _bound_colours(tmp_path / "m.usda") == {"Materials": ("/Bake/Materials_2/paint", (0.0, 1.0, 0.0))}
    assert validate(tmp_path / "m.usda") == []
