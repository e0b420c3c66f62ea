"""Blender 5 (the ``bpy`` wheel: Blender as a Python module) opens what gltfbake writes where
Debian's Blender 3.4 cannot: the USD output through Blender's own ``wm.usd_import`` and the morph
replay through its current glTF importer; at every baked time the vertices it evaluates equal the
NPZ bake.  The wheel lives in a virtual environment of its own (it pins its own numpy), found at
GLTFBAKE_BPY_PYTHON or ``.cache/bpy-venv`` (which ``.ci/run`` makes); skipped with the reason where
neither is there."""
import os
import subprocess

import numpy as np
import pytest

from shared import ARM, REPO, TWIST, asset_file, diag, require_shared, shared_dir
from shared import invoke as cli

DUMP = os.path.join(REPO, "tests", "blender", "dump5.py")


@pytest.fixture(scope="module")
def bpy_python():
    path = os.environ.get("GLTFBAKE_BPY_PYTHON") or os.path.join(REPO, ".cache", "bpy-venv", "bin", "python")
    if not os.path.isfile(path):
        pytest.skip("the bpy wheel (Blender 5 as a Python module) is not installed: .ci/run puts it in "
                    ".cache/bpy-venv (python3.11 -m venv, then pip install bpy==5.0.1); or set GLTFBAKE_BPY_PYTHON")
    r = subprocess.run([path, "-c", "import bpy; print(bpy.app.version_string)"], capture_output=True, text=True,
                       timeout=300)
    if r.returncode != 0 or not r.stdout.startswith("5."):
        pytest.skip(f"{path} cannot import Blender 5's bpy: {(r.stderr or r.stdout).strip()[-200:]}")
    return path


CASES = {"arm": (ARM, "bend"), "twist": (TWIST, "twist"), "fox": (None, "Walk")}
FILES = (("usd", "b.usda"), ("usd", "b.usdc"), ("gltf", "b.glb"))


@pytest.fixture(scope="module")
def played(tmp_path_factory, bpy_python):
    """{case: (NPZ positions [F, V, 3], {file: Blender's positions})}: every case baked to NPZ,
    USD (text and crate) and the replay, then all of them opened in one Blender process (a real
    process: Blender as a module, in its own environment; it starts once, not nine times)."""
    jobs, refs = [], {}
    for name, (src, clip) in CASES.items():
        if src is None and shared_dir() is None:
            continue  # its test says why it is skipped
        src = src or asset_file("Fox")
        folder = tmp_path_factory.mktemp(name)
        for out in ("b.npz", "b.usda", "b.usdc", "b.glb"):  # 24 fps: each baked time is a Blender frame
            r = cli("bake", src, "-o", folder / out, "-a", clip, "--fps", 24, "-q")
            assert r.exit_code == 0, r.stderr
        with np.load(folder / "b.npz") as d:
            (key,) = [f for f in d.files if f.endswith("/positions")]
            refs[name] = (folder, d[key])
        for kind, file in FILES:
            jobs += [kind, str(folder / file), str(folder / f"{file}.npz"), str(len(refs[name][1]))]
    r = subprocess.run([bpy_python, DUMP, *jobs], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    return {name: (ref, {file: _read(folder / f"{file}.npz") for _, file in FILES}) for name, (folder, ref) in refs.items()}


def _read(path) -> np.ndarray:
    with np.load(path) as d:
        (mesh,) = [n for n in d.files if n != "fps"]
        assert float(d["fps"]) == 24.0
        return d[mesh]


@pytest.mark.parametrize("name", list(CASES))
def test_usd_and_the_replay_play_in_blender_5_as_the_npz(played, name):
    if name not in played:
        require_shared()
    ref, got = played[name]
    for file, positions in got.items():
        assert positions.shape == ref.shape, (file, positions.shape, ref.shape)
        err = float(np.abs(positions - ref).max()) / diag(ref)
        assert err < 1e-6, (file, err)  # float32 round trips: measured 2e-8 to 2e-7
