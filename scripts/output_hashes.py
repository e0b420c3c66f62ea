"""Hash every output gltfbake writes for the bundled samples and the shared assets, in every
format: the check that a refactor keeps every byte (run before and after, then ``--diff``).

    python scripts/output_hashes.py > before.json
    ... change the code ...
    python scripts/output_hashes.py > after.json
    python scripts/output_hashes.py --diff before.json after.json

Each case runs ``gltfbake bake`` in this process (click's runner) into a fresh folder with a fixed
name, so that names written into the files do not differ between runs."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import tempfile

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHARED = os.environ.get("GLTFBAKE_SHARED") or os.path.join(os.path.dirname(REPO), "shared")

FLAGS = {  # case -> (output name, flags)
    "npz": ("out.npz", []),
    "npz-compress": ("out.npz", ["--compress"]),
    "npz-dqs": ("out.npz", ["--skinning", "dqs"]),
    "npz-local": ("out.npz", ["--space", "local", "--no-normals"]),
    "npz-all": ("out.npz", ["--all-animations"]),
    "glb": ("out.glb", []),
    "gltf": ("out.gltf", ["--interpolation", "step"]),
    "glb-all": ("out.glb", ["--all-animations"]),
    "glb-compact": ("out.glb", ["--tolerance", "1e-3"]),
    "obj": ("out", ["--format", "obj", "--frame-start", "1"]),
    "pc2": ("out", ["--format", "pc2"]),
    "mdd": ("out", ["--format", "mdd", "--all-animations"]),
    "usda": ("out.usda", []),
    "usdc": ("out.usdc", ["--all-animations"]),
    "vat-png16": ("out", ["--format", "vat", "--vat-encoding", "png16"]),
    "vat-float16": ("out", ["--format", "vat", "--vat-encoding", "float16"]),
}


def assets() -> list:
    found = [os.path.join(REPO, "samples", n) for n in ("arm2d.gltf", "twist_bar.glb")]
    if os.path.isdir(os.path.join(SHARED, "assets")):
        for name in ("Fox", "character", "SimpleSkin", "BoxAnimated", "AnimatedMorphCube", "SimpleMorph",
                     "quad_skin", "SimpleSparseAccessor", "AnimatedTriangle"):
            folder = os.path.join(SHARED, "assets", name)
            found += [os.path.join(folder, f) for f in sorted(os.listdir(folder)) if f.endswith((".gltf", ".glb"))]
    return found


def digest(path: str) -> dict:
    if os.path.isfile(path):
        with open(path, "rb") as fh:
            return {os.path.basename(path): hashlib.sha256(fh.read()).hexdigest()}
    out = {}
    for root, _, names in os.walk(path):
        for n in sorted(names):
            full = os.path.join(root, n)
            with open(full, "rb") as fh:
                out[os.path.relpath(full, path)] = hashlib.sha256(fh.read()).hexdigest()
    return dict(sorted(out.items()))


def run_all() -> dict:
    from click.testing import CliRunner

    from gltfbake.cli import main

    results = {}
    work = tempfile.mkdtemp(prefix="gltfbake-hashes-")
    cwd = os.getcwd()
    try:
        for asset in assets():
            for case, (name, flags) in FLAGS.items():
                folder = os.path.join(work, "case")
                os.mkdir(folder)
                os.chdir(folder)
                r = CliRunner().invoke(main, ["bake", asset, "-o", name, "-q", *flags])
                files = {}
                for n in sorted(os.listdir(folder)):
                    files.update({f"{n}/{k}" if os.path.isdir(n) else k: v for k, v in digest(n).items()})
                results[f"{os.path.basename(asset)} {case}"] = {"exit": r.exit_code, "stderr": r.stderr.strip(),
                                                                "files": files}
                os.chdir(cwd)
                shutil.rmtree(folder)
    finally:
        os.chdir(cwd)
        shutil.rmtree(work, ignore_errors=True)
    return results


def diff(a: str, b: str) -> int:
    with open(a) as fa, open(b) as fb:
        old, new = json.load(fa), json.load(fb)
    changed = 0
    for case in sorted(set(old) | set(new)):
        o, n = old.get(case), new.get(case)
        if o != n:
            changed += 1
            print(f"{case}: {json.dumps(o)[:300]}\n   -> {json.dumps(n)[:300]}")
    print(f"{changed} of {len(set(old) | set(new))} cases differ")
    return 1 if changed else 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--diff"]:
        sys.exit(diff(sys.argv[2], sys.argv[3]))
    json.dump(run_all(), sys.stdout, indent=1, sort_keys=True)
    print()
