"""Benchmark: ``python -m gltfbake.bench [--vertices N] [--joints J] [--fps F] [--json] [--three DIR]``.

Builds the scalable rig of :func:`gltfbake.samples.scalable_rig` (default 100,000 vertices, 64
joints in a binary tree, 4 influences, normals, a 10 s clip with keys at non-uniform times),
then reports per stage (load, hierarchy, skinning, NPZ write) the wall time, vertex-frames per
second and peak RSS; the machine's write bandwidth for a buffer the output's size (fresh pages,
as a bake gets them, and warm); a naive per-frame, per-joint numpy loop as the baseline; the
end-to-end command line; and, with ``--three DIR`` (a copy of shared/tools/three-bake with
``npm ci`` done), three.js's CPU skinning path on the same rig and times.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Any, Mapping, Required, TypedDict

import numpy as np


class Rig(TypedDict, total=False):
    """The generated rig (``vertices`` and ``frames`` are known once it is loaded)."""
    vertices: int | None
    joints: int
    influences: int
    duration: float
    fps: float
    file_mb: float
    frames: int


class Stage(TypedDict, total=False):
    """One timed stage; the repeated ones add their runs and the best of them."""
    seconds: Required[float]
    mvf_per_s: Required[float | None]
    peak_rss_mb: Required[float]
    runs: list[float]
    best_seconds: float
    best_mvf_per_s: float
    frames_per_chunk: int


class EndToEnd(TypedDict):
    """One ``gltfbake bake`` in a child process."""
    command: str
    seconds: float
    mvf_per_s: float
    peak_rss_mb: float
    output_mb: float
    peak_rss_over_output: float


class CompactAgainstExact(TypedDict):
    runs: int
    exact_seconds: list[float]
    compact_seconds: list[float]
    ratio_of_best: float
    ratio_of_medians: float


class Preview(TypedDict):
    triangles: int
    size: str
    seconds: float
    best_seconds: float


class PreviewGif(TypedDict):
    asset: str
    frames: int
    size: str
    seconds: list[float]
    best_seconds: float


class Results(TypedDict, total=False):
    """What :func:`run` measures (``--json`` prints it); the optional stages only where their
    extra is installed or asked for."""
    rig: Required[Rig]
    threads: Required[int]
    epilogue: Required[str]
    stages: Required[dict[str, Stage]]
    output_mb: float
    bytecode: str  # how the children found their bytecode (see cached_bytecode)
    write_bandwidth: dict[str, float]
    skin_fraction_of_limit: dict[str, float]
    naive: dict[str, float]
    preview: Preview
    preview_gif: PreviewGif
    end_to_end: EndToEnd
    end_to_end_positions_only: EndToEnd
    end_to_end_glb: EndToEnd
    end_to_end_compact: EndToEnd
    end_to_end_skin: EndToEnd
    end_to_end_usd: EndToEnd
    end_to_end_vat: EndToEnd
    compact_against_exact: CompactAgainstExact
    skin_against_exact: dict[str, Any]
    batch: dict[str, Any]
    three: dict[str, Any]
    write_floor: dict[str, Any]
    many_primitives: dict[str, Any]
    brainstem: dict[str, Any]


def peak_rss_kb() -> int:
    """This process's peak RSS.  /proc's VmHWM starts again at exec; ru_maxrss can carry the
    parent's pages over a fork (a benchmark child would report the benchmark's own size)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _rss_mb() -> float:
    return peak_rss_kb() / 1024.0


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def naive_skin(points, normals, joints, weights, mats, frames):
    """The baseline: one Python iteration per frame and joint, numpy over that joint's vertices."""
    v = len(points)
    ph = np.concatenate([points, np.ones((v, 1))], 1)
    members = [[(i, np.flatnonzero(joints[:, i] == j)) for i in range(joints.shape[1])] for j in range(mats.shape[1])]
    pos = np.zeros((frames, v, 3))
    nrm = np.zeros((frames, v, 3))
    for f in range(frames):
        for j in range(mats.shape[1]):
            m = mats[f, j]
            nm = np.linalg.inv(m[:3, :3]).T
            for i, idx in members[j]:
                w = weights[idx, i, None]
                pos[f, idx] += w * (ph[idx] @ m[:3].T)
                nrm[f, idx] += w * (normals[idx] @ nm.T)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    return pos.astype(np.float32), nrm.astype(np.float32)


def write_bandwidth(nbytes: int) -> tuple[float, float]:
    """Bytes per second numpy writes into a buffer of ``nbytes``: fresh pages, then warm."""
    buf = np.empty(nbytes // 4, np.float32)
    _, fresh = _timed(lambda: buf.fill(1.0))
    _, warm = _timed(lambda: buf.fill(2.0))
    return nbytes / fresh, nbytes / warm


class _Benchmark:
    """One benchmark run: each stage a method, every result in ``res``."""

    def __init__(self, tmp, vertices, joints, influences, duration, fps, threads, repeat):
        from gltfbake.skin import kernel
        from gltfbake.samples import scalable_rig

        self.tmp, self.fps, self.threads, self.repeat = tmp, fps, threads, repeat
        self.rig = os.path.join(tmp, "rig.glb")
        scalable_rig(vertices, joints, influences, duration).save(self.rig)
        self.res: Results = {"rig": {"vertices": None, "joints": joints, "influences": influences, "duration": duration,
                            "fps": fps, "file_mb": os.path.getsize(self.rig) / 1e6},
                    "threads": threads or kernel.default_threads(),
                    "epilogue": "C" if kernel.native_epilogue(np.float32) else "numpy", "stages": {}}

    def stage(self, name, fn, vf):
        out, dt = _timed(fn)
        # peak RSS of this process so far (cumulative: the end-to-end line is the one that counts)
        self.res["stages"][name] = {"seconds": dt, "mvf_per_s": (vf / dt / 1e6) if vf else None,
                                    "peak_rss_mb": _rss_mb()}
        return out

    def repeated(self, name, fn):
        """``fn`` timed ``repeat`` times: median and best (a shared machine's speed drifts from
        run to run).  Returns the last run's value."""
        runs: list[float] = []
        out = None
        for _ in range(max(1, self.repeat)):
            out = None  # the previous run's arrays are freed first
            out = self.stage(name, fn, self.vf)
            runs.append(self.res["stages"][name]["seconds"])
        med = float(np.median(runs))
        stage = self.res["stages"][name]
        stage["seconds"], stage["mvf_per_s"], stage["runs"] = med, self.vf / med / 1e6, runs
        stage["best_seconds"], stage["best_mvf_per_s"] = min(runs), self.vf / min(runs) / 1e6
        return out

    def load(self):
        import gltfbake
        from gltfbake.skin.skinning import skin_inputs
        from gltfbake.evaluate.times import fps_times

        def read():
            a = gltfbake.load(self.rig)
            return a, a.geometry(0, 0)

        self.asset, self.geom = self.stage("load", read, 0)
        self.res["rig"]["vertices"] = v = self.geom.vertex_count
        self.clip = self.asset.clip(0)
        self.t = fps_times(self.clip.end, self.fps)
        self.res["rig"]["frames"] = f = len(self.t)
        self.v, self.f, self.vf = v, f, f * v
        hier = self.asset.hierarchy
        self.world = self.stage("hierarchy", lambda: hier.world_matrices(hier.local_matrices(self.t, self.clip)), 0)
        inst = self.asset.instances()[0]
        self.skin = skin_inputs(self.asset.doc, self.asset.accessors, 0, self.geom, inst.node, "")

    def skin_in_memory(self):
        """Into new [F, V, 3] arrays, as ``gltfbake.bake(...).result()`` returns them."""
        from gltfbake.skin import kernel, skinning
        from gltfbake.evaluate.transforms import normal_matrices

        jn, ibm, jidx, w = self.skin

        def skin():
            mats = skinning.joint_matrices(self.world, jn, ibm)
            plan = kernel.SkinPlan(jidx, w, self.geom.positions, self.geom.normals)
            pos = np.empty((self.f, self.v, 3), np.float32)
            nrm = np.empty((self.f, self.v, 3), np.float32)
            kernel.skin_frames(plan, mats, normal_matrices(mats), None, pos, nrm, threads=self.threads)
            return pos, nrm, mats

        return self.repeated("skin positions+normals", skin)

    def skin_positions_only(self, mats):
        """The same kernel without normals (``--no-normals``), into new arrays: what normals add."""
        from gltfbake.skin import kernel

        jn, ibm, jidx, w = self.skin
        plan = kernel.SkinPlan(jidx, w, self.geom.positions, None)

        def skin():
            pos = np.empty((self.f, self.v, 3), np.float32)
            kernel.skin_frames(plan, mats, None, None, pos, None, threads=self.threads)

        self.repeated("skin positions only", skin)

    def skin_dqs(self, mats):
        """Dual-quaternion skinning (``--skinning dqs``) of the same frames, into new arrays."""
        from gltfbake.skin import dqs, kernel

        jn, ibm, jidx, w = self.skin
        plan = kernel.SkinPlan(jidx, w, self.geom.positions, self.geom.normals)

        def skin():
            pos = np.empty((self.f, self.v, 3), np.float32)
            nrm = np.empty((self.f, self.v, 3), np.float32)
            dqs.skin_frames(plan, mats, None, pos, nrm, threads=self.threads)

        self.repeated("skin dual quaternions", skin)

    def skin_streamed(self):
        """As the file writers run it: the whole Bake (hierarchy included), chunk by chunk into
        one reused set of buffers."""
        from gltfbake import Bake

        # and without normals: what they add where no page is fresh (the rows above, into new
        # arrays, pay twice the fresh pages with them)
        for name, normals in (("skin streamed chunks", True), ("streamed, positions only", False)):
            chunk = self.repeated(name, lambda normals=normals: walk(Bake(self.asset, times=self.t, normals=normals)))
            self.res["stages"][name]["frames_per_chunk"] = chunk

    def write_npz(self, pos, nrm):
        from gltfbake import BakedPrimitive, BakeResult
        from gltfbake.formats.npz import write_npz

        arrays = BakeResult(self.t, {"p": BakedPrimitive("p", 0, 0, 0, pos, nrm, self.geom.triangles)}, {})
        self.stage("write NPZ", lambda: write_npz(arrays, os.path.join(self.tmp, "out.npz")), self.vf)
        out_bytes = pos.nbytes + nrm.nbytes
        self.res["output_mb"] = out_bytes / 1e6
        fresh, warm = write_bandwidth(out_bytes)
        skin_s = self.res["stages"]["skin positions+normals"]["seconds"]  # the median
        vf = self.vf
        self.res["write_bandwidth"] = {"fresh_gb_per_s": fresh / 1e9, "warm_gb_per_s": warm / 1e9,
                                       "limit_mvf_per_s_fresh": fresh / 24 / 1e6, "limit_mvf_per_s_warm": warm / 24 / 1e6}
        self.res["skin_fraction_of_limit"] = {"fresh": (vf / skin_s) / (fresh / 24), "warm": (vf / skin_s) / (warm / 24)}

    def naive(self, mats, frames):
        _, _, jidx, w = self.skin
        nf = min(frames, self.f)
        (_, _), dt = _timed(lambda: naive_skin(self.geom.positions, self.geom.normals, jidx, w, mats, nf))
        naive_s = dt * self.f / nf
        skin_s = self.res["stages"]["skin positions+normals"]["seconds"]
        self.res["naive"] = {"frames_timed": nf, "seconds_extrapolated": naive_s, "mvf_per_s": self.vf / naive_s / 1e6,
                             "speedup": naive_s / skin_s}

    def preview(self, pos):
        """One frame of the rig, its first 100,000 triangles, drawn at 512 x 512 (``gltfbake
        preview``'s rasteriser: projection, shading, depth buffer), median of the repeats."""
        from gltfbake.render.raster import Camera, rasterize, shade

        tri = np.asarray(self.geom.triangles[:100_000], np.int64)
        frame = pos[len(pos) // 2].astype(np.float64)
        camera = Camera(np.array([frame.min(0), frame.max(0)]), 512, 512)
        times = []
        for _ in range(max(1, self.repeat)):
            t0 = time.perf_counter()
            colours = shade(frame, tri, camera)[:, None] * np.array([178.0, 190.0, 214.0])
            rasterize(camera.project(frame), tri, colours, 512, 512)
            times.append(time.perf_counter() - t0)
        self.res["preview"] = {"triangles": int(len(tri)), "size": "512x512", "seconds": float(np.median(times)),
                               "best_seconds": float(min(times))}

    def preview_gif(self) -> None:
        """``gltfbake preview ASSET -o out.gif`` in a child process, ``repeat`` times (start-up,
        bake, drawing, quantising and writing every frame): Fox (the Khronos sample, 104 frames
        at 30 fps, 576 triangles) from the shared assets beside the repository where they are,
        else the bundled arm2d sample at 104 frames."""
        repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        shared = os.environ.get("GLTFBAKE_SHARED") or os.path.join(os.path.dirname(repo), "shared")
        fox = os.path.join(shared, "assets", "Fox", "Fox.glb")
        if os.path.isfile(fox):
            asset, extra = fox, []
        else:
            from gltfbake.samples import arm2d

            asset = os.path.join(self.tmp, "arm2d.glb")
            arm2d().save(asset)
            extra = ["--fps", "103"]  # (its 1 s clip: 104 frames)
        out = os.path.join(self.tmp, "preview.gif")
        runs = []
        for _ in range(max(1, self.repeat)):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "gltfbake", "preview", asset, "-o", out, "-q", *extra], check=True)
            runs.append(time.perf_counter() - t0)
        from PIL import Image

        with Image.open(out) as im:
            frames, size = int(getattr(im, "n_frames", 1)), f"{im.size[0]}x{im.size[1]}"
        os.unlink(out)
        self.res["preview_gif"] = {"asset": os.path.basename(asset), "frames": frames, "size": size, "seconds": runs,
                                   "best_seconds": min(runs)}

    def end_to_end(self, *extra, suffix: str = ".npz") -> EndToEnd:
        """``gltfbake bake`` in a child process, which reports its own peak RSS (RUSAGE_CHILDREN
        would include this process's pages inherited at fork)."""
        # a new name each: replacing an output costs its unlink
        row = bake_child(self.tmp, self.rig, "cli%d%s" % (len(extra), suffix), extra, self.fps)
        return {"command": " ".join([f"gltfbake bake rig.glb -o out{suffix or '/'} --fps {self.fps:g}", *extra]),
                "seconds": row["seconds"], "mvf_per_s": self.vf / row["seconds"] / 1e6, "peak_rss_mb": row["peak_rss_mb"],
                "output_mb": row["output_mb"], "peak_rss_over_output": row["peak_rss_over_output"]}

    def compact_against_exact(self) -> None:
        """The exact GLB replay, the compact one (``--tolerance 1e-3``) and the skinned one
        (``--replay skin``), run in turn ``repeat`` times: their ratios from the best of each (one
        run of each drifts too much on a shared machine to compare)."""
        exact, compact, skin = [], [], []
        for _ in range(max(1, self.repeat)):
            exact.append(self.end_to_end(suffix=".glb"))
            compact.append(self.end_to_end("--tolerance", "1e-3", suffix=".glb"))
            skin.append(self.end_to_end("--replay", "skin", suffix=".glb"))
        best_e, best_c = (min(runs, key=lambda e: e["seconds"]) for runs in (exact, compact))
        self.res["end_to_end_glb"], self.res["end_to_end_compact"] = best_e, best_c
        te, tc = [e["seconds"] for e in exact], [e["seconds"] for e in compact]
        self.res["compact_against_exact"] = {
            "runs": len(exact), "exact_seconds": te, "compact_seconds": tc, "ratio_of_best": min(tc) / min(te),
            "ratio_of_medians": float(np.median(tc) / np.median(te))}
        ts = [e["seconds"] for e in skin]
        self.res["end_to_end_skin"] = min(skin, key=lambda e: e["seconds"])
        self.res["skin_against_exact"] = {"runs": len(skin), "skin_seconds": ts, "ratio_of_best": min(ts) / min(te),
                                          "ratio_of_medians": float(np.median(ts) / np.median(te))}


@contextlib.contextmanager
def cached_bytecode(tmp: str):
    """The children time gltfbake as an installed one starts, from cached bytecode: where the
    environment forbids writing it (PYTHONDONTWRITEBYTECODE), every child would compile the
    package again first (about 0.15 s here), so within this block the children write and read
    it under ``tmp`` (PYTHONPYCACHEPREFIX; the package's folders are left as they are), warmed
    by one import first."""
    if not os.environ.get("PYTHONDONTWRITEBYTECODE"):
        yield False
        return
    saved = {k: os.environ.get(k) for k in ("PYTHONDONTWRITEBYTECODE", "PYTHONPYCACHEPREFIX")}
    del os.environ["PYTHONDONTWRITEBYTECODE"]
    os.environ["PYTHONPYCACHEPREFIX"] = os.path.join(tmp, "pycache")
    try:
        subprocess.run([sys.executable, "-c", "import gltfbake.cli, gltfbake.bench"], check=True)
        yield True
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run(vertices=100_000, joints=64, influences=4, duration=10.0, fps=30.0, three=None, naive_frames=5,
        threads=None, repeat=3, many: Mapping[str, Any] | None = None, many_repeat=1) -> Results:
    """Every stage on a generated rig; returns the figures as a dict (see :func:`format_table`).
    ``many``: the :func:`gltfbake.samples.many_primitives` arguments of the format rows
    (:data:`MANY_PRIMITIVES`; an empty dict skips them)."""
    tmp = tempfile.mkdtemp(prefix="gltfbake-bench-")
    try:
        with cached_bytecode(tmp) as redirected:
            r = _run(tmp, vertices, joints, influences, duration, fps, three, naive_frames, threads, repeat, many,
                     many_repeat)
            r["bytecode"] = "cached under the run's folder (PYTHONDONTWRITEBYTECODE set)" if redirected else "as Python keeps it"
            return r
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _run(tmp, vertices, joints, influences, duration, fps, three, naive_frames, threads, repeat, many,
         many_repeat) -> Results:
    """:func:`run`'s stages, in ``tmp``."""
    b = _Benchmark(tmp, vertices, joints, influences, duration, fps, threads, repeat)
    b.load()
    pos, nrm, mats = b.skin_in_memory()
    b.skin_positions_only(mats)
    b.skin_dqs(mats)
    b.skin_streamed()
    b.write_npz(pos, nrm)
    b.preview(pos)
    del pos, nrm
    try:
        import PIL  # noqa: F401  (pictures: the [preview] extra)

        b.preview_gif()
    except ImportError:
        pass
    b.naive(mats, naive_frames)
    b.res["end_to_end"] = b.end_to_end()
    b.res["end_to_end_positions_only"] = b.end_to_end("--no-normals")
    b.compact_against_exact()
    try:
        import pxr  # noqa: F401  (USD output: the [usd] extra)

        b.res["end_to_end_usd"] = b.end_to_end(suffix=".usd")
    except ImportError:
        pass
    try:
        import OpenEXR  # noqa: F401  (VAT's float16 textures: the [vat] extra)

        b.res["end_to_end_vat"] = b.end_to_end("--format", "vat", "--vat-encoding", "float16", suffix="")
    except ImportError:
        pass
    try:
        import distributed  # noqa: F401  (batches on a Dask cluster: the [dask] extra)

        b.res["batch"] = _batch(tmp, fps)
    except ImportError:
        pass
    many = MANY_PRIMITIVES if many is None else many
    if many:
        b.res["many_primitives"] = many_primitive_rows(tmp, fps, many_repeat, many)
        if brainstem_path():
            b.res["brainstem"] = {"asset": os.path.basename(brainstem_path() or ""),
                                  "rows": format_rows(tmp, brainstem_path() or "", fps, many_repeat)}
    if three:
        b.res["three"] = _three(three, b.rig, fps, tmp, b.res["end_to_end_positions_only"]["seconds"], b.vf)
    b.res["write_floor"] = _floor_beside(b, repeat)
    return b.res


BATCH_COPIES, BATCH_RIG = 32, (10_000, 24, 4, 2.0)  # a mid-size rig: vertices, joints, influences, seconds


def _batch(tmp, fps) -> dict:
    """``gltfbake batch`` of BATCH_COPIES copies of a mid-size rig: ``--jobs 2`` against a local
    2-worker Dask cluster (``--scheduler local:2``, its start-up included), and that start-up alone."""
    from gltfbake.samples import scalable_rig

    folder = os.path.join(tmp, "batch")
    os.makedirs(folder)
    rig = os.path.join(folder, "rig0.glb")
    scalable_rig(*BATCH_RIG).save(rig)
    files = [rig]
    for k in range(1, BATCH_COPIES):
        files.append(os.path.join(folder, f"rig{k}.glb"))
        shutil.copyfile(rig, files[-1])
    out: dict = {}
    for name, extra in (("jobs", ["--jobs", "2"]), ("dask", ["--scheduler", "local:2"])):
        target = os.path.join(tmp, f"batch-{name}")
        cmd = [sys.executable, "-m", "gltfbake", "batch", *files, "-o", os.path.join(target, "{stem}.npz"),
               "--fps", str(fps), "-q", *extra]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True)
        out[name] = time.perf_counter() - t0
        shutil.rmtree(target)
    code = ("import time; t = time.perf_counter(); from gltfbake.cli.cluster import Cluster\n"
            "with Cluster('local:2', 2) as c: c.client.wait_for_workers(2)\nprint(time.perf_counter() - t)")
    out["dask_startup"] = float(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                                               text=True).stdout.split()[-1])
    out["copies"], out["rig"] = BATCH_COPIES, BATCH_RIG
    out["cost_per_job"] = (out["dask"] - out["dask_startup"] - out["jobs"]) / BATCH_COPIES
    return out


FLOOR_BUFFER = 16 << 20  # bytes the floor's child writes at a time (a bake streams its chunks, as this does)


def write_floor(tmp: str, nbytes: int) -> float:
    """Wall seconds of a child process that does nothing but write ``nbytes`` (Python's
    start-up, numpy's import, then one reused buffer of float32 ones written until ``nbytes``
    are out): the least a Python baker that writes that much can take on this machine."""
    path = os.path.join(tmp, "floor.bin")
    code = ("import sys\nimport numpy as np\nn, step = int(sys.argv[2]), int(sys.argv[3])\n"
            "buf = np.ones(step // 4, np.float32)\nwith open(sys.argv[1], 'wb') as fh:\n"
            "    for s in range(0, n, step):\n        buf.view(np.uint8)[:min(step, n - s)].tofile(fh)\n")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code, path, str(nbytes), str(FLOOR_BUFFER)], check=True)
    seconds = time.perf_counter() - t0
    if os.path.getsize(path) != nbytes:
        raise RuntimeError(f"the write floor's child wrote {os.path.getsize(path)} bytes, not {nbytes}")
    os.unlink(path)
    return seconds


def _floor_beside(b, repeat: int) -> dict:
    """:func:`write_floor` of the positions-only bake's output size and that bake, in turn
    ``repeat`` times (at least 3): what the bake costs beyond writing its bytes."""
    size = int(b.res["end_to_end_positions_only"]["output_mb"] * 1e6)
    floor, bake = [], []
    for _ in range(max(3, repeat)):
        floor.append(write_floor(b.tmp, size))
        bake.append(b.end_to_end("--no-normals")["seconds"])
    return {"output_mb": size / 1e6, "floor_seconds": floor, "bake_seconds": bake,
            "bake_over_floor": min(bake) / min(floor)}


def _three(folder, rig, fps, tmp, e2e, vf):
    out = os.path.join(tmp, "three-out")
    cmd = ["node", os.path.join(folder, "bake.mjs"), rig, "--fps", str(fps), "--no-normals", "--quiet", "--out", out]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    with open(os.path.join(out, "manifest.json"), encoding="utf-8") as fh:
        eval_s = json.load(fh).get("eval_ms", 0) / 1000.0
    return {"command": " ".join(["node", "bake.mjs", "rig.glb", "--fps", str(fps), "--no-normals"]),
            "wall_seconds": wall, "eval_seconds": eval_s, "eval_mvf_per_s": vf / eval_s / 1e6 if eval_s else None,
            "gltfbake_end_to_end_speedup_vs_three_wall": wall / e2e,
            "gltfbake_end_to_end_speedup_vs_three_eval": eval_s / e2e if eval_s else None}


MANY_PRIMITIVES: dict[str, Any] = {"primitives": 60, "joints": 60, "vertices": (100, 2000), "duration": 33.3}  # 1,000 frames at 30 fps
# (row name, output name, flags): every binary format's end-to-end bake beside the NPZ bake of the same asset
FORMAT_ROWS = [("npz", "out.npz", []), ("npz dqs", "out.npz", ["--skinning", "dqs"]), ("glb", "out.glb", []),
               ("glb compact", "out.glb", ["--tolerance", "1e-4"]),
               ("glb skin", "out.glb", ["--replay", "skin"]), ("pc2", "out", ["--format", "pc2"]),
               ("mdd", "out", ["--format", "mdd"]), ("usdc", "out.usdc", []), ("vat", "out", ["--format", "vat"])]


def bake_child(tmp: str, source: str, out_name: str, extra, fps: float) -> dict:
    """One ``gltfbake bake`` of ``source`` in a child process: wall seconds, the child's own peak
    RSS and the output's size (a folder's: all it holds), the output removed after."""
    rss_file = os.path.join(tmp, "rss-rows")
    code = ("import sys\nfrom gltfbake.bench import peak_rss_kb\nfrom gltfbake.cli import main\n"
            "try:\n    main(sys.argv[2:], prog_name='gltfbake')\nexcept SystemExit as e:\n    code = e.code\n"
            "open(sys.argv[1], 'w').write(str(peak_rss_kb()))\nsys.exit(code)\n")
    out = os.path.join(tmp, "rows-" + out_name)
    cmd = [sys.executable, "-c", code, rss_file, "bake", source, "-o", out, "--fps", str(fps), "-q", *extra]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    seconds = time.perf_counter() - t0
    if os.path.isdir(out):
        size = sum(os.path.getsize(os.path.join(r, n)) for r, _, names in os.walk(out) for n in names)
        shutil.rmtree(out)
    else:
        size = os.path.getsize(out)
        os.unlink(out)
    with open(rss_file, encoding="utf-8") as fh:
        rss = int(fh.read()) / 1024.0
    return {"seconds": seconds, "peak_rss_mb": rss, "output_mb": size / 1e6, "peak_rss_over_output": rss / (size / 2**20)}


def format_rows(tmp: str, source: str, fps: float, repeat: int = 1, rows=None) -> dict:
    """Every row of ``rows`` (default :data:`FORMAT_ROWS`) on ``source``, all of them in turn
    ``repeat`` times (so that each format and the NPZ bake see the same drift of the machine);
    the best run of each, its ratio to the NPZ bake's best, and the compact replay's to the exact."""
    rows = rows or FORMAT_ROWS
    runs: dict[str, list] = {}
    for _ in range(max(1, repeat)):
        for name, out, extra in rows:
            runs.setdefault(name, []).append(bake_child(tmp, source, out, extra, fps))
    best = {name: min(r, key=lambda e: e["seconds"]) for name, r in runs.items()}
    for name, out, extra in rows:
        e = best[name]
        e["command"], e["runs"] = " ".join(["-o", out, *extra]), [x["seconds"] for x in runs[name]]
        e["over_npz"] = e["seconds"] / best["npz"]["seconds"] if "npz" in best else None
    if "npz" in best and "npz dqs" in best:  # speed: vertex-frames per second, DQS's over LBS's
        best["npz dqs"]["speed_of_lbs"] = best["npz"]["seconds"] / best["npz dqs"]["seconds"]
    for replay in ("glb compact", "glb skin"):
        if "glb" in best and replay in best:
            best[replay]["over_exact"] = best[replay]["seconds"] / best["glb"]["seconds"]
            best[replay]["rss_over_exact"] = best[replay]["peak_rss_mb"] / best["glb"]["peak_rss_mb"]
    return best


TEXT_FRAMES = 100  # the text rows' frames: 1,000 of the many-primitive asset would be 3 GB of OBJ
TEXT_ROWS = [("obj", "out", ["--format", "obj"]), ("usda", "out.usda", [])]


def text_rows(tmp: str, source: str, fps: float, repeat: int = 1, frames: int = TEXT_FRAMES) -> dict:
    """The text formats on the first ``frames`` frames of ``source``: each one's throughput (its
    output's MB over its wall time, start-up included) beside the fastest formatting of the same
    float32 values (positions and normals, 9 significant digits as OBJ prints them) that numpy
    offers here, timed on a sample of them."""
    import gltfbake

    end = (frames - 1) / fps
    rows = format_rows(tmp, source, fps, repeat, rows=[(n, o, [*x, "--end", repr(end)]) for n, o, x in TEXT_ROWS])
    for e in rows.values():
        e["mb_per_s"] = e["output_mb"] / e["seconds"]
    res = gltfbake.bake(gltfbake.load(source), fps=fps, end=end).result()
    values = np.concatenate([a.ravel() for p in res.primitives.values() for a in (p.positions, p.normals)
                             if a is not None])[:3_000_000]  # a sample: throughput is per byte
    fastest = max((_numpy_text(tmp, values, how) for how in ("tofile", "savetxt")), key=lambda r: r["mb_per_s"])
    return {"frames": frames, "rows": rows, "numpy": fastest}


def _numpy_text(tmp: str, values: np.ndarray, how: str) -> dict:
    """MB/s of numpy writing ``values`` as text with ``%.9g`` into a file, ``how`` it offers."""
    path = os.path.join(tmp, "numpy-text.txt")
    t0 = time.perf_counter()
    if how == "tofile":
        with open(path, "w", encoding="ascii") as fh:
            values.tofile(fh, sep=" ", format="%.9g")
    else:
        np.savetxt(path, values.reshape(-1, 3), fmt="%.9g")
    seconds = time.perf_counter() - t0
    size = os.path.getsize(path)
    os.unlink(path)
    return {"how": how, "mb_per_s": size / 1e6 / seconds, "mb": size / 1e6}


def many_primitive_rows(tmp: str, fps: float, repeat: int = 1, size: Mapping[str, Any] = MANY_PRIMITIVES) -> dict:
    """:data:`FORMAT_ROWS` on :func:`gltfbake.samples.many_primitives` (60 primitives of 100 to
    2,000 vertices, one 60-joint skin, 1,000 frames): where per-primitive costs show."""
    import gltfbake
    from gltfbake.evaluate.times import fps_times
    from gltfbake.samples import many_primitives

    path = os.path.join(tmp, "many.glb")
    many_primitives(**size).save(path)
    asset = gltfbake.load(path)
    vertices = sum(asset.geometry(i.mesh, p).vertex_count for i in asset.instances()
                   for p in range(len(asset.gltf.meshes[i.mesh].primitives or [])))
    prims = sum(len(asset.gltf.meshes[i.mesh].primitives or []) for i in asset.instances())
    times = fps_times(asset.clip(0).end, fps)
    return {"asset": {**size, "primitives": prims, "total_vertices": vertices, "frames": len(times)},
            "rows": format_rows(tmp, path, fps, repeat), "streamed": streamed_skinning(asset, times, max(3, repeat)),
            "text": text_rows(tmp, path, fps, repeat, min(TEXT_FRAMES, len(times)))}


def walk(job) -> int:
    """The whole of ``job`` (a :class:`~gltfbake.Bake`) chunk by chunk into one reused set of
    buffers, as the file writers walk it; returns its frames per chunk."""
    for _ in job.chunks(job.chunk_frames()):
        pass
    return job.chunk_frames()


def streamed_skinning(asset, times, repeat: int) -> dict:
    """The whole bake chunk by chunk into reused buffers, as the writers run it, with linear blend
    and with dual-quaternion skinning in turn ``repeat`` times, in this process (no start-up, no
    writing): the medians' speed ratio is DQS's share of LBS's vertex-frames per second."""
    from gltfbake import Bake

    runs: dict = {"lbs": [], "dqs": []}
    for _ in range(repeat):
        for method in runs:
            job = Bake(asset, times=tuple(times), skinning=method)
            t0 = time.perf_counter()
            walk(job)
            runs[method].append(time.perf_counter() - t0)
    lbs, dqs = float(np.median(runs["lbs"])), float(np.median(runs["dqs"]))
    return {"lbs_seconds": runs["lbs"], "dqs_seconds": runs["dqs"], "dqs_speed_of_lbs": lbs / dqs}


def brainstem_path() -> str | None:
    """Khronos's BrainStem among the shared assets (../shared/assets/BrainStem/), if it is there."""
    root = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "shared",
                        "assets", "BrainStem")
    if os.path.isdir(root):
        for name in sorted(os.listdir(root)):
            if name.endswith((".glb", ".gltf")):
                return os.path.join(root, name)
    return None


def format_rows_table(title: str, rows: Mapping[str, Any]) -> list:
    lines = [title, f"  {'format':<13}{'flags':<28}{'seconds':>9}{'x NPZ':>7}{'peak RSS MB':>13}{'output MB':>11}"
             f"{'RSS/out':>9}"]
    for name, e in rows.items():
        ratio = f"{e['over_npz']:.2f}" if e.get("over_npz") is not None else "-"
        lines.append(f"  {name:<13}{e['command']:<28}{e['seconds']:>9.2f}{ratio:>7}{e['peak_rss_mb']:>13.0f}"
                     f"{e['output_mb']:>11.0f}{e['peak_rss_over_output']:>9.2f}")
    if "npz dqs" in rows and "speed_of_lbs" in rows["npz dqs"]:
        lines.append(f"  dual quaternions (NPZ, end to end) at {rows['npz dqs']['speed_of_lbs']:.0%} of linear blend "
                     "skinning's vertex-frames per second")
    for replay, what in (("glb compact", "compact"), ("glb skin", "skinned")):
        if replay in rows and "over_exact" in rows[replay]:
            c = rows[replay]
            lines.append(f"  {what} replay / exact replay: {c['over_exact']:.2f}x the time, {c['rss_over_exact']:.2f}x "
                         "the peak RSS")
    return lines



def only_many_primitives(fps: float, repeat: int = 1) -> dict:
    """The many-primitive rows (and BrainStem's, if shared) alone, in a temporary folder."""
    tmp = tempfile.mkdtemp(prefix="gltfbake-bench-")
    try:
        with cached_bytecode(tmp):
            out = {"many_primitives": many_primitive_rows(tmp, fps, repeat)}
            if brainstem_path():
                out["brainstem"] = {"asset": os.path.basename(brainstem_path() or ""),
                                    "rows": format_rows(tmp, brainstem_path() or "", fps, repeat)}
            return out
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def text_table(t: Mapping[str, Any] | None) -> list:
    """The text rows' lines: each format's MB/s beside numpy's fastest formatting."""
    if not t:
        return []
    n = t["numpy"]
    lines = [f"  text formats, the first {t['frames']} frames; numpy's fastest formatting of the same float32 values "
             f"(%.9g, {n['how']}): {n['mb_per_s']:.1f} MB/s"]
    for name, e in t["rows"].items():
        lines.append(f"  {name:<13}{e['command']:<28}{e['seconds']:>9.2f} s {e['output_mb']:>8.0f} MB {e['mb_per_s']:>7.1f} MB/s"
                     f" = {e['mb_per_s'] / n['mb_per_s']:.2f}x numpy's")
    return lines


def many_table(r: Mapping[str, Any], fps: float) -> list:
    """The lines of the many-primitive rows and BrainStem's, where ``r`` has them."""
    lines = []
    if "many_primitives" in r:
        a = r["many_primitives"]["asset"]
        lines += format_rows_table(
            f"many primitives (samples.many_primitives): {a['primitives']} primitives of {a['vertices'][0]} to "
            f"{a['vertices'][1]} vertices ({a['total_vertices']} in all), one {a['joints']}-joint skin, {a['frames']} "
            f"frames; `gltfbake bake many.glb --fps {fps:g}` and:", r["many_primitives"]["rows"])
        lines += text_table(r["many_primitives"].get("text"))
        st = r["many_primitives"].get("streamed")
        if st:
            lines.append(f"  streamed bake in one process (no start-up, no writing), {len(st['lbs_seconds'])} runs of each "
                         f"in turn: LBS {', '.join(f'{x:.2f}' for x in st['lbs_seconds'])} s, DQS "
                         f"{', '.join(f'{x:.2f}' for x in st['dqs_seconds'])} s: dual quaternions at "
                         f"{st['dqs_speed_of_lbs']:.0%} of linear blend skinning's vertex-frames per second (medians)")
    if "brainstem" in r:
        lines += format_rows_table(f"{r['brainstem']['asset']} (shared assets):", r["brainstem"]["rows"])
    return lines


def format_table(r: Mapping[str, Any]) -> str:
    rig = r["rig"]
    lines = [f"rig: {rig['vertices']} vertices, {rig['joints']} joints, {rig['influences']} influences, "
             f"{rig['frames']} frames ({rig['duration']:g} s at {rig['fps']:g} fps); output {r['output_mb']:.0f} MB; "
             f"threads {r['threads']}; epilogue {r['epilogue']}; children's bytecode {r.get('bytecode', '?')}",
             f"{'stage':<26}{'seconds':>9}{'M vertex-frames/s':>19}{'peak RSS MB':>13}"]
    for name, s in r["stages"].items():
        mvf = f"{s['mvf_per_s']:.1f}" if s["mvf_per_s"] else "-"
        lines.append(f"{name:<26}{s['seconds']:>9.3f}{mvf:>19}{s['peak_rss_mb']:>13.0f}")
        if "runs" in s and len(s["runs"]) > 1:
            chunk = f"; {s['frames_per_chunk']} frames per chunk" if "frames_per_chunk" in s else ""
            lines.append(f"  (median of {len(s['runs'])} runs; best {s['best_seconds']:.3f} s = {s['best_mvf_per_s']:.1f} "
                         f"M vertex-frames/s{chunk})")
    st = r["stages"]
    if "skin dual quaternions" in st and "skin positions+normals" in st:
        lbs, dq = st["skin positions+normals"], st["skin dual quaternions"]
        best = f", {dq['best_mvf_per_s'] / lbs['best_mvf_per_s']:.0%} from the best" if "best_mvf_per_s" in dq else ""
        lines.append(f"dual quaternions at {dq['mvf_per_s'] / lbs['mvf_per_s']:.0%} of linear blend skinning's "
                     f"vertex-frames per second (medians{best})")
    if "skin positions only" in st and "skin positions+normals" in st:
        both, alone = st["skin positions+normals"]["seconds"], st["skin positions only"]["seconds"]
        e2e = (f"; end to end {r['end_to_end']['seconds'] / r['end_to_end_positions_only']['seconds'] - 1:.0%}, writing "
               "twice the bytes" if "end_to_end" in r and "end_to_end_positions_only" in r else "")
        lines.append(f"normals add {both / alone - 1:.0%} to the positions-only kernel time (medians){e2e}")
    if "skin streamed chunks" in st and "streamed, positions only" in st:
        both, alone = st["skin streamed chunks"]["seconds"], st["streamed, positions only"]["seconds"]
        lines.append(f"normals add {both / alone - 1:.0%} to the streamed bake into reused buffers (medians)")
    bw = r["write_bandwidth"]
    fr = r["skin_fraction_of_limit"]
    lines.append(f"write bandwidth: {bw['fresh_gb_per_s']:.2f} GB/s fresh pages ({bw['limit_mvf_per_s_fresh']:.0f} M vf/s at "
                 f"24 B), {bw['warm_gb_per_s']:.2f} GB/s warm ({bw['limit_mvf_per_s_warm']:.0f} M vf/s)")
    lines.append(f"skinning at {fr['fresh']:.0%} of the fresh-page limit, {fr['warm']:.0%} of the warm limit")
    n = r["naive"]
    lines.append(f"naive per-frame, per-joint loop: {n['mvf_per_s']:.2f} M vf/s (timed on {n['frames_timed']} frames); "
                 f"kernel speed-up {n['speedup']:.0f}x")
    extra = [r[k] for k in ("end_to_end_glb", "end_to_end_compact", "end_to_end_skin", "end_to_end_usd",
                            "end_to_end_vat") if k in r]
    for e in [r["end_to_end"], r["end_to_end_positions_only"], *extra]:
        lines.append(f"end to end `{e['command']}`: {e['seconds']:.2f} s, {e['mvf_per_s']:.1f} M vf/s, peak RSS "
                     f"{e['peak_rss_mb']:.0f} MB = {e['peak_rss_over_output']:.2f}x the output ({e['output_mb']:.0f} MB)")
    lines += _comparison_lines(r)
    return "\n".join(lines)


def _comparison_lines(r: Mapping[str, Any]) -> list:
    """The table's lines that set gltfbake beside something else: replays against the exact one,
    previews, batches, three.js."""
    lines: list = []
    if "compact_against_exact" in r:
        c = r["compact_against_exact"]
        lines.append(f"compact replay against the exact one, {c['runs']} runs of each in turn (best above): "
                     f"{c['ratio_of_best']:.2f}x from the best, {c['ratio_of_medians']:.2f}x from the medians "
                     f"(exact {', '.join(f'{x:.2f}' for x in c['exact_seconds'])} s; "
                     f"compact {', '.join(f'{x:.2f}' for x in c['compact_seconds'])} s)")
    if "skin_against_exact" in r:
        k = r["skin_against_exact"]
        lines.append(f"skinned replay against the exact one, {k['runs']} runs of each in turn (best above): "
                     f"{k['ratio_of_best']:.2f}x from the best, {k['ratio_of_medians']:.2f}x from the medians "
                     f"(skin {', '.join(f'{x:.2f}' for x in k['skin_seconds'])} s)")
    if "preview" in r:
        pv = r["preview"]
        lines.append(f"preview: one frame of {pv['triangles']} triangles at {pv['size']} in {pv['seconds']:.3f} s "
                     f"(median; best {pv['best_seconds']:.3f} s)")
    if "preview_gif" in r:
        g = r["preview_gif"]
        lines.append(f"preview GIF `gltfbake preview {g['asset']} -o out.gif`: {g['frames']} frames at {g['size']} in "
                     f"{float(np.median(g['seconds'])):.2f} s (median of {len(g['seconds'])}; best "
                     f"{g['best_seconds']:.2f} s), start-up included")
    if "batch" in r:
        bt = r["batch"]
        v, j, _, d = bt["rig"]
        lines.append(f"batch of {bt['copies']} copies of a {v}-vertex, {j}-joint, {d:g} s rig: --jobs 2 {bt['jobs']:.2f} s, "
                     f"--scheduler local:2 {bt['dask']:.2f} s (its cluster starts in {bt['dask_startup']:.2f} s); "
                     f"the cluster costs {bt['cost_per_job'] * 1000:+.0f} ms per job beyond its start-up")
    lines += many_table(r, r["rig"]["fps"])
    if "three" in r:
        t = r["three"]
        lines.append(f"three.js `{t['command']}`: {t['wall_seconds']:.2f} s wall, {t['eval_seconds']:.2f} s evaluating; "
                     f"gltfbake end to end (positions only, like three) is "
                     f"{t['gltfbake_end_to_end_speedup_vs_three_wall']:.1f}x faster than its wall "
                     f"time, {t['gltfbake_end_to_end_speedup_vs_three_eval'] or 0:.1f}x than its evaluation alone")
    if "write_floor" in r:
        w = r["write_floor"]
        lines.append(f"a Python process that only writes the positions-only bake's {w['output_mb']:.0f} MB (start-up, "
                     f"numpy's import, tofile of a reused 16 MB buffer), {len(w['floor_seconds'])} runs in turn with "
                     f"that bake: best {min(w['floor_seconds']):.2f} s against the bake's {min(w['bake_seconds']):.2f} s "
                     f"({w['bake_over_floor']:.2f}x)"
                     + (f"; three.js's wall over it: {r['three']['wall_seconds'] / min(w['floor_seconds']):.0f}x, the "
                        "most any Python baker can be faster than three.js here" if "three" in r else ""))
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gltfbake.bench", description=__doc__.split("\n\n")[1])
    ap.add_argument("--vertices", type=int, default=100_000)
    ap.add_argument("--joints", type=int, default=64)
    ap.add_argument("--influences", type=int, default=4)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--repeat", type=int, default=3, help="times the skinning kernel is run (median and best)")
    ap.add_argument("--three", metavar="DIR", help="three-bake folder with node_modules installed")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--no-many-primitives", dest="many", action="store_const", const={}, default=None,
                    help="skip the many-primitive asset's format rows (and BrainStem's, if shared)")
    ap.add_argument("--many-repeat", type=int, default=1, help="times each format row is run (best taken)")
    ap.add_argument("--only-many-primitives", action="store_true",
                    help="only the many-primitive asset's rows (and BrainStem's): the rig is skipped")
    ap.add_argument("--markdown", metavar="FILE",
                    help="also write the table into FILE (BENCHMARKS.md) between its bench markers")
    a = ap.parse_args(argv)
    if a.only_many_primitives:
        rows = only_many_primitives(a.fps, a.many_repeat)
        print(json.dumps(rows, indent=1) if a.json else "\n".join(many_table(rows, a.fps)))
        return 0
    r = run(a.vertices, a.joints, a.influences, a.duration, a.fps, a.three, threads=a.threads, repeat=a.repeat,
            many=a.many, many_repeat=a.many_repeat)
    print(json.dumps(r, indent=1) if a.json else format_table(r))
    if a.markdown:
        refresh_markdown(a.markdown, r, " ".join(["python -m gltfbake.bench", *(argv if argv is not None else sys.argv[1:])]))
    return 0


BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"


def refresh_markdown(path: str, r: Mapping[str, Any], command: str) -> None:
    """Replace what stands between the bench markers in ``path`` with this run's table."""
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{path} has no {BEGIN} ... {END} markers")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    block = f"{BEGIN}\nLast refreshed {stamp} by `{command}`:\n\n```\n{format_table(r)}\n```\n{END}"
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(head + block + tail)


if __name__ == "__main__":
    sys.exit(main())
