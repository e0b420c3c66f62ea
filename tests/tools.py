"""Node-based checkers the tests use: the Khronos glTF-Validator (tests/node) and the three.js
reference baker (shared/tools/three-bake).  Each is installed from the npm registry on first use
(``npm ci``; .ci/run does it up front) and skipped, with the reason, where Node or the registry
is not available."""
from __future__ import annotations

import json
import os
import shutil
import subprocess

import pytest

from shared import REPO, require_shared

NODE_DIR = os.path.join(REPO, "tests", "node")
CACHE = os.path.join(REPO, ".cache")


def _npm_ci(folder: str, package: str) -> None:
    marker = os.path.join(folder, "node_modules", package, "package.json")
    if os.path.isfile(marker):  # not just the folder: a failed install can leave it half made
        return
    if not (shutil.which("node") and shutil.which("npm")):
        pytest.skip("Node.js and npm are not installed (needed for the glTF-Validator and three.js checks)")
    r = subprocess.run(["npm", "ci", "--silent", "--no-audit", "--no-fund"], cwd=folder, capture_output=True,
                       text=True, timeout=600)
    if r.returncode != 0 or not os.path.isfile(marker):
        pytest.skip(f"npm ci failed in {folder} (no registry?): {r.stderr.strip()[:200]}")


def validate(*paths) -> list:
    """The validator's reports [{file, issues}] for glTF/GLB files."""
    _npm_ci(NODE_DIR, "gltf-validator")
    r = subprocess.run(["node", os.path.join(NODE_DIR, "validate.mjs"), *map(str, paths)], capture_output=True,
                       text=True, timeout=600, check=True)
    return json.loads(r.stdout)


def three_bake_dir() -> str:
    src = os.path.join(require_shared(), "tools", "three-bake")
    dst = os.path.join(CACHE, "three-bake")
    if not os.path.isfile(os.path.join(dst, "bake.mjs")):
        os.makedirs(CACHE, exist_ok=True)
        shutil.copytree(src, dst, dirs_exist_ok=True)
        for root, dirs, files in os.walk(dst):  # shared/ is read-only; the copy must not be
            for n in dirs + files:
                os.chmod(os.path.join(root, n), 0o755 if n in dirs else 0o644)
    _npm_ci(dst, "three")
    return dst


def three_bake(path, out_dir, times, animation=0, normals=False) -> dict:
    """Positions three.js computes for ``path`` at ``times``: {key: [F, V, 3]}."""
    import sys

    folder = three_bake_dir()
    cmd = ["node", os.path.join(folder, "bake.mjs"), str(path), "--times", ",".join(repr(float(t)) for t in times),
           "--animation", str(animation), "--out", str(out_dir), "--quiet"]
    if not normals:
        cmd.append("--no-normals")
    subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    sys.path.insert(0, folder)
    from read_ref import read_ref

    return {k: v["positions"] for k, v in read_ref(str(out_dir)).items()}


def three_bake_normals(path, out_dir, times, animation=0) -> dict:
    """Normals three.js computes for ``path`` at ``times`` (its morph and skinning path): {key: [F, V, 3]}."""
    import sys

    three_bake(path, out_dir, times, animation=animation, normals=True)
    sys.path.insert(0, three_bake_dir())
    from read_ref import read_ref

    return {k: v["normals"] for k, v in read_ref(str(out_dir)).items() if v.get("normals") is not None}
