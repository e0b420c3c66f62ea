"""Mutations of real assets for the robustness tests (tests/test_fuzz.py) and the long fuzz run:

    python tests/fuzzing.py --cases 20000 [--seed 1]

Each case takes a seed asset, mutates its JSON (replace a value anywhere in the tree with
another type, a boundary number or a dangling index; delete or duplicate entries) or its binary
data (flip, zero or truncate bytes), bakes it in-process at a few times, and classifies the
outcome: ``ok`` (finite output), ``refused`` (a gltfbake error) or ``crash`` (anything else:
a bug).  Warnings are fine.
"""
from __future__ import annotations

import copy
import json
import os
import random
import struct
import sys
import time
import warnings

import numpy as np

import gltfbake
from gltfbake.errors import GltfbakeError

HERE = os.path.dirname(os.path.abspath(__file__))

SPECIALS = [None, True, False, 0, -1, 1, 2, 3, 4, 5, 6, 7, 255, 65535, 2**31, 2**32 + 1, 10**12, -(10**12), 0.5, -0.0,
            1e-300, 1e300, float("nan"), float("inf"), "", "x", "SCALAR", "VEC4", "MAT4", "LINEAR", "CUBICSPLINE",
            "STEP", "rotation", "weights", "../x.bin", "/etc/passwd", "http://example.com/x.bin",
            "data:application/octet-stream;base64,@@@", [], [0], [0, 1, 2], {}, {"x": 1}, 5126, 5125, 5123, 5121,
            5120, 5122]


def seed_assets() -> list[tuple[str, dict, bytes]]:
    """(name, json, binary chunk) for the bundled samples and, where present, a few shared assets."""
    from shared import shared_dir

    files = [os.path.join(os.path.dirname(HERE), "samples", f) for f in ("arm2d.glb", "twist_bar.glb")]
    root = shared_dir()
    if root:
        for name in ("SimpleSkin/SimpleSkin.gltf", "AnimatedMorphCube/AnimatedMorphCube.gltf",
                     "SimpleSparseAccessor/SimpleSparseAccessor.gltf", "BoxAnimated/BoxAnimated.gltf",
                     "quad_skin/quad_skin.glb"):
            files.append(os.path.join(root, "assets", name))
    out = [_textured_seed()]
    for path in files:
        doc = gltfbake.load(path).doc
        raw = _json_of(path)
        n_buffers = len(raw.get("buffers") or [])
        data = b"".join(doc.buffer_checked(i) for i in range(n_buffers))
        # Re-pack as one GLB so that every mutation stays inside one file.
        raw["buffers"] = [{"byteLength": len(data)}] if data else []
        if n_buffers > 1:
            starts = np.cumsum([0] + [len(doc.buffer_checked(i)) for i in range(n_buffers)])
            for bv in raw.get("bufferViews") or []:
                bv["byteOffset"] = int(bv.get("byteOffset", 0) + starts[bv["buffer"]])
                bv["buffer"] = 0
        out.append((os.path.basename(path), raw, data))
    return out + _compressed_seeds(root)


def _compressed_seeds(root) -> list:
    """Small skins compressed by Draco and by gltfpack (meshopt, its fallback buffer kept), where
    the npm compressors are installed: mutations then reach the decoders' streams."""
    if not root:
        return []
    from tools import compressed

    out = []
    for name in ("SimpleSkin/SimpleSkin.gltf", "quad_skin/quad_skin.glb"):
        for variant in ("draco", "gltfpack-cc"):
            path = compressed(os.path.join(root, "assets", name), variant, required=False)
            if path is None:
                continue
            from shared import read_gltf

            raw, binary = read_gltf(path)
            out.append((f"{os.path.basename(name)}-{variant}.glb", raw, binary or b""))
    return out


PNG = (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x01\x00\x00\x00\x01\x08\x02\x00\x00\x00\x90wS\xde"
       b"\x00\x00\x00\x0cIDATx\x9cc\xf8\xcf\xc0\x00\x00\x03\x01\x01\x00\xc9\xfe\x92\xef\x00\x00\x00\x00IEND\xaeB`\x82")


def _textured_seed():
    """The arm with what the writers copy: a named material with a base-colour texture, sampler
    and embedded image, UVs, vertex colours and names on everything (the writers' inputs)."""
    from gltfbake.samples import arm2d

    b = arm2d()
    prim = b.gltf["meshes"][0]["primitives"][0]
    v = b.gltf["accessors"][prim["attributes"]["POSITION"]]["count"]
    prim["attributes"]["TEXCOORD_0"] = b.accessor(np.random.default_rng(0).random((v, 2)).astype(np.float32))
    prim["attributes"]["COLOR_0"] = b.accessor(np.ones((v, 4), np.float32))
    b.gltf["images"] = [{"bufferView": b.view(PNG), "mimeType": "image/png", "name": "skin"}]
    b.gltf["samplers"] = [{"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 33071}]
    b.gltf["textures"] = [{"source": 0, "sampler": 0}]
    b.gltf["materials"] = [{"name": "skin", "pbrMetallicRoughness": {"baseColorFactor": [1, 0.5, 0.5, 1],
                                                                     "baseColorTexture": {"index": 0}},
                            "normalTexture": {"index": 0}, "doubleSided": True}]
    prim["material"] = 0
    for i, n in enumerate(b.gltf["nodes"]):
        n["name"] = f"bone{i}"
    raw = json.loads(json.dumps(b.document()))
    data = bytes(b.binary)
    raw["buffers"] = [{"byteLength": len(data)}]
    return "textured_arm.glb", raw, data


def _json_of(path: str) -> dict:
    """The JSON of a .gltf, or of a GLB's first chunk, read here (not through gltfbake)."""
    from shared import read_gltf

    return read_gltf(path)[0]


def glb(doc: dict, binary: bytes) -> bytes:
    from shared import glb_bytes

    return glb_bytes(doc, binary)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


def mutate(rng: random.Random, doc: dict, binary: bytes) -> tuple[dict, bytes, str]:
    doc = copy.deepcopy(doc)
    kind = rng.random()
    if kind < 0.7 or not binary:
        paths = [p for p in _paths(doc) if p]
        path = rng.choice(paths)
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        op = rng.random()
        if op < 0.6:
            old = parent[key]
            if isinstance(old, (int, float)) and not isinstance(old, bool) and rng.random() < 0.5:
                new = rng.choice([old + 1, old - 1, old * 2, -old, old + 1000, 0])
            else:
                new = rng.choice(SPECIALS)
            parent[key] = new
            what = f"set {'/'.join(map(str, path))} = {new!r:.40}"
        elif op < 0.8:
            if isinstance(parent, dict):
                del parent[key]
            else:
                parent.pop(key)
            what = f"delete {'/'.join(map(str, path))}"
        else:
            if isinstance(parent, list):
                parent.append(copy.deepcopy(parent[key]))
                what = f"duplicate {'/'.join(map(str, path))}"
            else:
                parent[key] = [parent[key]]
                what = f"wrap {'/'.join(map(str, path))}"
        return doc, binary, what
    b = bytearray(binary)
    op = rng.random()
    if op < 0.4:
        for _ in range(rng.randint(1, 16)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        what = "flip bytes"
    elif op < 0.7:
        s = rng.randrange(len(b))
        e = min(len(b), s + rng.randint(4, 4096))
        b[s:e] = bytes([rng.choice([0, 255])]) * (e - s)
        what = f"fill bytes {s}:{e}"
    else:
        b = b[: rng.randrange(len(b))]
        what = f"truncate to {len(b)}"
    return doc, bytes(b), what


def mutate_container(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    b = bytearray(data)
    pos = rng.choice([4, 8, 12, 16, 20 + rng.randrange(max(1, len(b) - 20))])
    if pos + 4 <= len(b):
        struct.pack_into("<I", b, pos, rng.choice([0, 1, 3, 2**31, 2**32 - 1, len(b), len(b) + 8]))
    return bytes(b), f"container word at {pos}"


def run_case(path: str, times=(0.0, 0.37, 1.0), write_to: str | None = None) -> str:
    """Bake in memory; with ``write_to``, also through the GLB and OBJ writers (which copy
    materials, textures, samplers, images and names from the file)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            asset = gltfbake.load(path)
            res = gltfbake.bake(asset, times=list(times)).result()
            if write_to:
                from gltfbake import Bake
                from gltfbake.formats import write

                for fmt in ("glb", "obj"):
                    write(Bake(asset, times=list(times)), os.path.join(write_to, f"out.{fmt}"), format=fmt)
        except GltfbakeError:
            return "refused"
    for p in res.primitives.values():
        if not np.all(np.isfinite(p.positions)) or (p.normals is not None and not np.all(np.isfinite(p.normals))):
            return "non-finite"
    return "ok"


def fuzz(cases: int, seed: int, folder: str, time_limit: float = 5.0, report=print) -> dict:
    rng = random.Random(seed)
    seeds = seed_assets()
    counts = {"ok": 0, "refused": 0}
    failures = []
    for i in range(cases):
        name, doc, binary = rng.choice(seeds)
        if rng.random() < 0.1:
            data, what = mutate_container(rng, glb(doc, binary))
        else:
            d, b, what = mutate(rng, doc, binary)
            data = glb(d, b)
        path = os.path.join(folder, f"case{i % 50}.glb")
        with open(path, "wb") as f:
            f.write(data)
        t0 = time.perf_counter()
        try:
            outcome = run_case(path, write_to=folder if rng.random() < 0.25 else None)
        except Exception as exc:  # noqa: BLE001 - the point is to catch every escape
            outcome = f"crash: {type(exc).__name__}: {exc}"[:300]
        dt = time.perf_counter() - t0
        if dt > time_limit:
            outcome = f"slow: {dt:.1f} s"
        if outcome in counts:
            counts[outcome] += 1
        else:
            failures.append((i, name, what, outcome))
            report(f"case {i} ({name}: {what}): {outcome}")
    counts["failures"] = failures
    return counts


# Option values a user (or a script with a bug) can type.
CLI_VALUES = ["inf", "-inf", "nan", "0", "-1", "1e300", "1e-300", "1e40", str(2**63), "abc", "", "0,1e39", "1,0",
              "0,,1", "-0", "3", "0.5", "none", "..", "a/b", "-"]
CLI_OPTIONS = ["--fps", "--times", "--start", "--end", "--frames", "--frame-start", "--max-output-gb", "-a",
               "--space", "--precision", "--interpolation", "--format"]
CLI_GOOD = {"--fps": ["10", "24", "0.5", "1000"], "--times": ["0,0.5,1", "0.25", "1,0.5", "0,0.1,0.5"],
            "--start": ["0", "0.5", "-1", "9"], "--end": ["1", "0.2", "99"], "--frames": ["1", "5", "2"],
            "--frame-start": ["0", "1", "-5", "1001"], "--max-output-gb": ["1", "1e-9", "0.001"],
            "-a": ["bend", "wave", "1", "none", "default"], "--space": ["world", "local"],
            "--precision": ["single", "double"], "--interpolation": ["linear", "step"],
            "--format": ["npz", "glb", "gltf", "obj", "pc2", "mdd"]}
CLI_FLAGS = ["--keys", "--cycle", "--no-normals", "--all-animations", "--compress", "--strict"]


def fuzz_cli(cases: int, seed: int, folder: str, report=print) -> dict:
    """Random option values on ``gltfbake bake`` (in process): the exit status is 0, 1, 2 or 3,
    never 70, and stderr never holds a traceback."""
    from click.testing import CliRunner

    from gltfbake.cli import main as cli

    rng = random.Random(seed)
    arm = os.path.join(os.path.dirname(HERE), "samples", "arm2d.gltf")
    counts, failures = {0: 0, 1: 0, 2: 0, 3: 0}, []
    for i in range(cases):
        args = ["bake", arm, "-o", os.path.join(folder, rng.choice(["o.npz", "o.glb", "o.gltf", "dir", "o.x"]))]
        for _ in range(rng.randint(1, 2)):
            opt = rng.choice(CLI_OPTIONS)
            good = CLI_GOOD.get(opt, ["1"])
            args += [opt, rng.choice(good) if rng.random() < 0.6 else rng.choice(CLI_VALUES)]
        args += rng.sample(CLI_FLAGS, rng.randint(0, 2))
        r = CliRunner().invoke(cli, args)
        err = r.stderr if hasattr(r, "stderr") else r.output
        if r.exit_code not in counts or "Traceback" in err:
            failures.append((i, args, r.exit_code, err[-300:]))
            report(f"cli case {i} {args}: exit {r.exit_code}: {err[-300:]}")
        else:
            counts[r.exit_code] += 1
    counts["failures"] = failures
    return counts


def main(argv=None) -> int:
    import argparse
    import tempfile

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        r = fuzz(a.cases, a.seed, tmp)
    print(f"{a.cases} cases: {r['ok']} baked, {r['refused']} refused, {len(r['failures'])} failures")
    return 1 if r["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
