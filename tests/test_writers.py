"""What every writer does alike (gltfbake.formats.write): the same bake gives the same bytes in each
format, a folder output that fails midway leaves no folder, and a bake without normals writes none.
Each format's own tests: test_npz, test_replay, test_compact, test_obj, test_pointcache, test_usd,
test_vat."""
import os

import numpy as np
import pytest

import gltfbake
from gltfbake import Bake
from gltfbake.formats import write
from shared import ARM, TIMES, read_gltf


@pytest.mark.parametrize("fmt,name", [("glb", "o.glb"), ("gltf", "o.gltf"), ("obj", "o"), ("pc2", "o"), ("mdd", "o"), ("npz", "o.npz")])
def test_same_input_same_bytes(tmp_path, fmt, name):
    def run(folder):
        job = Bake(gltfbake.load(ARM), animation="bend", fps=10)
        write(job, tmp_path / folder / name, format=fmt)
        root = tmp_path / folder
        return {os.path.relpath(os.path.join(d, f), root): open(os.path.join(d, f), "rb").read()
                for d, _, fs in os.walk(root) for f in fs}

    os.makedirs(tmp_path / "a")
    os.makedirs(tmp_path / "b")
    a, b = run("a"), run("b")
    assert a == b and a


def test_failed_folder_write_leaves_nothing(tmp_path, monkeypatch):
    from gltfbake.formats import obj

    calls = []

    def boom(prefix, arr, *args, **kwargs):
        calls.append(1)
        if len(calls) > 3:
            raise RuntimeError("disk on fire")
        return ""

    monkeypatch.setattr(obj, "vertex_lines", boom)
    with pytest.raises(RuntimeError):
        write(Bake(gltfbake.load(ARM), times=TIMES), tmp_path / "out", format="obj")
    assert not os.path.exists(tmp_path / "out")  # not even an empty folder


def test_no_normals_leaves_normals_out_of_glb_and_npz(tmp_path):
    job = Bake(gltfbake.load(ARM), times=[0, 1], normals=False)
    write(job, tmp_path / "a.glb", normals=False)
    doc = read_gltf(tmp_path / "a.glb")[0]
    prim = doc["meshes"][0]["primitives"][0]
    assert "NORMAL" not in prim["attributes"] and all("NORMAL" not in t for t in prim["targets"])
    write(job, tmp_path / "a.npz")
    with np.load(tmp_path / "a.npz") as d:
        assert not any(f.endswith("normals") for f in d.files)

