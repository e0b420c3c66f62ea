"""The library's three calls (load, bake, write), their options objects, the one default clip, and a
result's frames as trimesh meshes."""
import json
import os

import numpy as np
import pytest

import gltfbake
from gltfbake.engine.options import BakeOptions, WriteOptions
from gltfbake.cli.pipeline import bake_file

from shared import ARM, tetra_asset

# every format, by output name and format (compact: a glb with a tolerance)
OUTPUTS = [("a.npz", None, {}), ("a.glb", None, {}), ("a.gltf", None, {"interpolation": "step"}),
           ("c.glb", None, {"tolerance": 1e-3}), ("obj", "obj", {"frame_start": 1}), ("pc2", "pc2", {}),
           ("mdd", "mdd", {}), ("a.usda", None, {}), ("vat", "vat", {"vat_encoding": "png16"})]


def _files(path) -> dict:
    if os.path.isfile(path):
        with open(path, "rb") as fh:
            return {"": fh.read()}
    out = {}
    for root, _, names in os.walk(path):
        for n in names:
            with open(os.path.join(root, n), "rb") as fh:
                out[os.path.relpath(os.path.join(root, n), path)] = fh.read()
    return out


@pytest.mark.parametrize("name, fmt, options", OUTPUTS, ids=[o[0] for o in OUTPUTS])
def test_a_result_in_memory_writes_the_bytes_its_streamed_bake_writes(tmp_path, name, fmt, options):
    if name.endswith(".usda"):
        pytest.importorskip("pxr", reason="usd-core is not installed")
    job = gltfbake.bake(gltfbake.load(ARM), animation="bend", fps=10)
    (tmp_path / "s").mkdir()
    (tmp_path / "m").mkdir()
    streamed = gltfbake.write(job, tmp_path / "s" / name, format=fmt, **options)
    in_memory = gltfbake.write(job.result(), tmp_path / "m" / name, format=fmt, **options)
    assert streamed.bytes == in_memory.bytes > 0
    assert _files(tmp_path / "s" / name) == _files(tmp_path / "m" / name)


def test_load_bake_write_in_three_calls_and_a_replay_other_readers_open(tmp_path):
    pygltflib = pytest.importorskip("pygltflib")
    asset = gltfbake.load(ARM)
    job = gltfbake.bake(asset, BakeOptions(fps=5), animation="wave")
    report = gltfbake.write(job, tmp_path / "wave.glb", options=WriteOptions(interpolation="step"))
    assert report.files == [str(tmp_path / "wave.glb")] and report.frames == len(job.times) == 11
    doc = pygltflib.GLTF2().load(str(tmp_path / "wave.glb"))
    assert [len(m.primitives[0].targets) for m in doc.meshes] == [11]
    assert doc.animations[0].samplers[0].interpolation == "STEP"
    np.testing.assert_allclose(job.times, np.arange(11) / 5)


def test_rest_pose_is_none_everywhere_and_the_first_clip_is_the_default(tmp_path):
    asset = gltfbake.load(ARM)  # clips: bend, wave
    rest = gltfbake.bake(asset, animation=None).result()
    assert rest.manifest["animation"] is None and len(rest.times) == 1
    first = gltfbake.bake(asset).result()
    assert first.manifest["animation"]["name"] == "bend"
    for options, clip in ((BakeOptions(animation=None), None), (BakeOptions(), "bend"),
                          (BakeOptions(animation="wave"), "wave")):
        out = tmp_path / f"{clip}.npz"
        bake_file(ARM, out, options)
        with np.load(out) as d:
            manifest = json.loads(d["manifest"].item())
            assert (manifest["animation"] or {}).get("name") == clip
            if clip is None:
                np.testing.assert_array_equal(d["node3_mesh0_prim0/positions"], rest["node3_mesh0_prim0"].positions)


def test_options_name_what_is_wrong():
    asset = gltfbake.load(ARM)
    with pytest.raises(gltfbake.UsageError, match="BakeOptions has no option fsp"):
        gltfbake.bake(asset, fsp=30)
    with pytest.raises(gltfbake.UsageError, match="skinning must be 'lbs' or 'dqs', not 'xyz'"):
        BakeOptions(skinning="xyz")
    with pytest.raises(gltfbake.UsageError, match="WriteOptions has no option tolerence"):
        gltfbake.write(gltfbake.bake(asset), "x.glb", tolerence=1e-3)


def test_a_bad_value_is_the_exported_parameter_error_naming_its_parameter():
    """What the README promises: every class the library raises is exported, and a bad value is
    a ParameterError naming the parameter (a UsageError: exit 2 on the command line)."""
    from gltfbake import errors

    assert gltfbake.ParameterError is errors.ParameterError and "ParameterError" in gltfbake.__all__
    asset = gltfbake.load(ARM)
    for bad, name in ((dict(space="bogus"), "space"), (dict(skinning=3), "skinning"), (dict(threads=0), "threads"),
                      (dict(threads=-5), "threads"), (dict(threads=1.5), "threads"), (dict(threads=True), "threads"),
                      (dict(threads="2"), "threads"), (dict(fps=-1), "fps")):
        with pytest.raises(gltfbake.ParameterError) as caught:
            gltfbake.bake(asset, **bad).result()
        assert caught.value.parameter == name and str(caught.value).startswith(name), (bad, str(caught.value))
        assert isinstance(caught.value, gltfbake.UsageError)
    assert len(gltfbake.bake(asset, threads=1, end=0.1).result().times) == 4


def test_a_baked_frame_as_trimesh_measures_what_the_hand_says(tmp_path):
    """The tetrahedron is rigid under its spin: volume 1/6 and area (3 + sqrt 3) / 2 every frame."""
    import gltfbake

    res = gltfbake.bake(gltfbake.load(tetra_asset(tmp_path / "t.glb")), fps=4).result()
    prim = res["node0_mesh0_prim0"]
    for f in range(len(res.times)):
        mesh = prim.to_trimesh(f)
        np.testing.assert_array_equal(mesh.vertices, prim.positions[f])
        assert mesh.is_watertight and mesh.volume == pytest.approx(1 / 6, rel=1e-6)
        assert mesh.area == pytest.approx((3 + np.sqrt(3)) / 2, rel=1e-6)
    assert list(res.scene(2).geometry) == ["node0_mesh0_prim0"]



def test_write_names_what_it_cannot_take(tmp_path):
    """A path instead of a bake is a TypeError saying what write takes (it was an AttributeError
    from a writer's insides); all_animations, which only a file-to-file job honours, is refused
    (write wrote the one clip of the bake and said nothing)."""
    with pytest.raises(TypeError, match="gltfbake.write takes a bake"):
        gltfbake.write(ARM, tmp_path / "x.npz")
    with pytest.raises(gltfbake.ParameterError, match="all_animations does nothing here: a bake holds one clip"):
        gltfbake.write(gltfbake.bake(ARM), tmp_path / "x.npz", all_animations=True)
    assert os.listdir(tmp_path) == []


def test_a_result_reads_as_a_mapping_of_its_primitives_and_save_writes_npz_only(tmp_path):
    """result[key] works, so list(result), `key in result` and len(result) must too (they raised
    KeyError: 0 and TypeError); gltfbake.save(result, "s.glb") wrote an NPZ named .glb."""
    res = gltfbake.bake(ARM, end=0.1).result()
    assert list(res) == list(res.primitives) == ["node3_mesh0_prim0"] and len(res) == 1
    assert "node3_mesh0_prim0" in res and "nope" not in res
    assert dict(res.items()) == res.primitives and list(res.keys()) == list(res.primitives)
    with pytest.raises(gltfbake.UsageError, match="gltfbake.save writes NPZ: name the output .npz"):
        gltfbake.save(res, tmp_path / "s.glb")
    assert os.listdir(tmp_path) == []
    assert gltfbake.save(res, tmp_path / "s.NPZ").files and np.load(tmp_path / "s.NPZ")["times"].shape == (4,)


def test_a_library_warning_points_at_the_callers_line(tmp_path):
    """It pointed at gltfbake's own writer (pc2.py:40, the warn(...) source line printed with it)."""
    import warnings

    job = gltfbake.bake(ARM, animation="bend", start=0.05)  # 0.05 + k/30 up to 1 s: the end is off the grid
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gltfbake.write(job, tmp_path / "p", format="pc2")  # (PC2 drops that end sample, and says so)
    assert caught, "no warning was raised"
    assert {w.filename for w in caught if issubclass(w.category, gltfbake.GltfWarning)} == {__file__}, \
        [(w.filename, str(w.message)) for w in caught]


def test_numpy_numbers_are_numbers_to_the_options():
    """threads=np.int64(2) was refused once threads were checked (a whole number is a whole number)."""
    res = gltfbake.bake(ARM, threads=np.int64(2), end=0.1).result()
    assert len(res.times) == 4
    for bad in (np.float64(2.0), np.int64(0)):
        with pytest.raises(gltfbake.ParameterError, match="threads must be"):
            gltfbake.bake(ARM, threads=bad)
