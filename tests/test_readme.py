"""The README's Python examples run as written (in a scratch folder holding the files they name)."""
import os
import re
import warnings

import pytest

from shared import REPO, asset_file


def readme_blocks(heading: str) -> list:
    with open(os.path.join(REPO, "README.md"), encoding="utf-8") as fh:
        text = fh.read()
    start = text.index(f"\n## {heading}\n")
    end = text.index("\n## ", start + 1)
    return re.findall(r"```python\n(.*?)```", text[start:end], re.S)


def test_the_python_api_examples_run_as_written(tmp_path, monkeypatch):
    pytest.importorskip("pxr", reason="usd-core is not installed (the examples write USD)")
    pytest.importorskip("PIL", reason="Pillow is not installed (the examples draw a contact sheet)")
    fox = asset_file("Fox")  # the second example bakes Fox (skips without ../shared)
    os.symlink(os.path.join(REPO, "samples"), tmp_path / "samples")
    os.symlink(fox, tmp_path / "Fox.glb")
    monkeypatch.chdir(tmp_path)
    blocks = readme_blocks("Python API")
    assert len(blocks) == 3
    scope: dict = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (PC2 says Fox's end sample is off the 30 fps grid: documented)
        for code in blocks:
            exec(compile(code, "README.md", "exec"), scope)
    assert scope["asset"].animation_names == ["twist"] and scope["report"].compact.max_position_error <= 1e-4
    assert sorted(os.listdir(tmp_path)) == sorted(
        ["Fox.glb", "samples", "twist.usda", "twist.glb", "twist.png", "frames", "vat", "fox.npz", "fox.glb",
         "fox.gltf", "fox.bin", "fox.usdc", "fox_texture0.png", "fox_obj", "fox_pc2", "fox_mdd", "fox_vat"])
