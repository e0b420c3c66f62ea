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
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np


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


def run(vertices=100_000, joints=64, influences=4, duration=10.0, fps=30.0, three=None, naive_frames=5,
        threads=None, repeat=3) -> dict:
    import gltfbake
    from gltfbake import kernel, skinning
    from gltfbake.bake import _skin_data
    from gltfbake.transforms import normal_matrices
    from gltfbake.samples import scalable_rig
    from gltfbake.times import fps_times

    tmp = tempfile.mkdtemp(prefix="gltfbake-bench-")
    try:
        rig = os.path.join(tmp, "rig.glb")
        scalable_rig(vertices, joints, influences, duration).save(rig)
        res = {"rig": {"vertices": None, "joints": joints, "influences": influences, "duration": duration,
                       "fps": fps, "file_mb": os.path.getsize(rig) / 1e6},
               "threads": threads or kernel.default_threads(),
               "epilogue": "C" if kernel.native_epilogue(np.float32) else "numpy", "stages": {}}

        def stage(name, fn, vf):
            out, dt = _timed(fn)
            # peak RSS of this process so far (cumulative: the end-to-end line is the one that counts)
            res["stages"][name] = {"seconds": dt, "mvf_per_s": (vf / dt / 1e6) if vf else None, "peak_rss_mb": _rss_mb()}
            return out

        def load():
            a = gltfbake.load(rig)
            g = a.geometry(0, 0)
            return a, g

        asset, geom = stage("load", load, 0)
        v = geom.vertex_count
        res["rig"]["vertices"] = v
        clip = asset.clip(0)
        t = fps_times(clip.duration, fps)
        f = len(t)
        vf = f * v
        res["rig"]["frames"] = f
        hier = asset.hierarchy
        world = stage("hierarchy", lambda: hier.world_matrices(hier.local_matrices(t, clip)), 0)
        inst = asset.instances()[0]
        jn, ibm, jidx, w = _skin_data(asset, 0, geom, inst, "")

        def skin():
            mats = skinning.joint_matrices(world, jn, ibm)
            plan = kernel.SkinPlan(jidx, w, geom.positions, geom.normals)
            pos = np.empty((f, v, 3), np.float32)
            nrm = np.empty((f, v, 3), np.float32)
            kernel.skin_frames(plan, mats, normal_matrices(mats), None, pos, nrm, threads=threads)
            return pos, nrm, mats

        def repeated(name, fn):
            """``fn`` timed ``repeat`` times: median and best (a shared machine's speed drifts
            from run to run).  Returns the last run's value."""
            runs, out = [], None
            for _ in range(max(1, repeat)):
                out = None  # the previous run's arrays are freed first
                out = stage(name, fn, vf)
                runs.append(res["stages"][name]["seconds"])
            med = float(np.median(runs))
            res["stages"][name].update(seconds=med, mvf_per_s=vf / med / 1e6, runs=runs, best_seconds=min(runs),
                                       best_mvf_per_s=vf / min(runs) / 1e6)
            return out

        # in memory: into new [F, V, 3] arrays, as gltfbake.bake() returns them
        pos, nrm, mats = repeated("skin positions+normals", skin)

        def streamed():
            # as the file writers run it: the whole Bake (hierarchy included), chunk by chunk
            # into one reused set of buffers
            from gltfbake.bake import Bake
            from gltfbake.writers import chunk_frames

            job = Bake(asset, times=t)
            for _ in job.chunks(chunk_frames(job)):
                pass
            return chunk_frames(job)

        chunk = repeated("skin streamed chunks", streamed)
        res["stages"]["skin streamed chunks"]["frames_per_chunk"] = chunk
        out_bytes = pos.nbytes + nrm.nbytes
        npz = os.path.join(tmp, "out.npz")

        from gltfbake.bake import BakedPrimitive, BakeResult
        from gltfbake.writers.npz import write_npz

        arrays = BakeResult(t, {"p": BakedPrimitive("p", 0, 0, 0, pos, nrm, geom.triangles)}, {})  # just skinned
        stage("write NPZ", lambda: write_npz(arrays, npz), vf)
        res["output_mb"] = out_bytes / 1e6
        fresh, warm = write_bandwidth(out_bytes)
        skin_s = res["stages"]["skin positions+normals"]["seconds"]  # the median
        res["write_bandwidth"] = {"fresh_gb_per_s": fresh / 1e9, "warm_gb_per_s": warm / 1e9,
                                  "limit_mvf_per_s_fresh": fresh / 24 / 1e6, "limit_mvf_per_s_warm": warm / 24 / 1e6}
        res["skin_fraction_of_limit"] = {"fresh": (vf / skin_s) / (fresh / 24), "warm": (vf / skin_s) / (warm / 24)}
        del pos, nrm

        nf = min(naive_frames, f)
        (_, _), dt = _timed(lambda: naive_skin(geom.positions, geom.normals, jidx, w, mats, nf))
        naive_s = dt * f / nf
        res["naive"] = {"frames_timed": nf, "seconds_extrapolated": naive_s, "mvf_per_s": vf / naive_s / 1e6,
                        "speedup": naive_s / skin_s}

        # The child reports its own peak RSS: RUSAGE_CHILDREN would include this process's
        # pages inherited at fork.
        rss_file = os.path.join(tmp, "rss")
        code = ("import sys\nfrom gltfbake.bench import peak_rss_kb\nfrom gltfbake.cli import main\n"
                "try:\n    main(sys.argv[2:], prog_name='gltfbake')\nexcept SystemExit as e:\n    code = e.code\n"
                "open(sys.argv[1], 'w').write(str(peak_rss_kb()))\nsys.exit(code)\n")

        def cli(*extra):
            out = os.path.join(tmp, "cli%d.npz" % len(extra))  # a new name: replacing a file costs its unlink
            cmd = [sys.executable, "-c", code, rss_file, "bake", rig, "-o", out, "--fps", str(fps), "-q", *extra]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True)
            e2e = time.perf_counter() - t0
            size = os.path.getsize(out)
            os.unlink(out)
            with open(rss_file, encoding="utf-8") as fh:
                child_rss = int(fh.read()) / 1024.0
            return {"command": " ".join(["gltfbake bake rig.glb -o out.npz --fps %g" % fps, *extra]), "seconds": e2e,
                    "mvf_per_s": vf / e2e / 1e6, "peak_rss_mb": child_rss,
                    "peak_rss_over_output": child_rss / (size / 2**20)}

        res["end_to_end"] = cli()
        res["end_to_end_positions_only"] = cli("--no-normals")
        e2e = res["end_to_end_positions_only"]["seconds"]
        if three:
            res["three"] = _three(three, rig, fps, tmp, e2e, vf)
        return res
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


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


def format_table(r: dict) -> str:
    rig = r["rig"]
    lines = [f"rig: {rig['vertices']} vertices, {rig['joints']} joints, {rig['influences']} influences, "
             f"{rig['frames']} frames ({rig['duration']:g} s at {rig['fps']:g} fps); output {r['output_mb']:.0f} MB; "
             f"threads {r['threads']}; epilogue {r['epilogue']}",
             f"{'stage':<26}{'seconds':>9}{'M vertex-frames/s':>19}{'peak RSS MB':>13}"]
    for name, s in r["stages"].items():
        mvf = f"{s['mvf_per_s']:.1f}" if s["mvf_per_s"] else "-"
        lines.append(f"{name:<26}{s['seconds']:>9.3f}{mvf:>19}{s['peak_rss_mb']:>13.0f}")
        if "runs" in s and len(s["runs"]) > 1:
            chunk = f"; {s['frames_per_chunk']} frames per chunk" if "frames_per_chunk" in s else ""
            lines.append(f"  (median of {len(s['runs'])} runs; best {s['best_seconds']:.3f} s = {s['best_mvf_per_s']:.1f} "
                         f"M vertex-frames/s{chunk})")
    bw = r["write_bandwidth"]
    fr = r["skin_fraction_of_limit"]
    lines.append(f"write bandwidth: {bw['fresh_gb_per_s']:.2f} GB/s fresh pages ({bw['limit_mvf_per_s_fresh']:.0f} M vf/s at "
                 f"24 B), {bw['warm_gb_per_s']:.2f} GB/s warm ({bw['limit_mvf_per_s_warm']:.0f} M vf/s)")
    lines.append(f"skinning at {fr['fresh']:.0%} of the fresh-page limit, {fr['warm']:.0%} of the warm limit")
    n = r["naive"]
    lines.append(f"naive per-frame, per-joint loop: {n['mvf_per_s']:.2f} M vf/s (timed on {n['frames_timed']} frames); "
                 f"kernel speed-up {n['speedup']:.0f}x")
    for e in (r["end_to_end"], r["end_to_end_positions_only"]):
        lines.append(f"end to end `{e['command']}`: {e['seconds']:.2f} s, {e['mvf_per_s']:.1f} M vf/s, peak RSS "
                     f"{e['peak_rss_mb']:.0f} MB = {e['peak_rss_over_output']:.2f}x the output file")
    if "three" in r:
        t = r["three"]
        lines.append(f"three.js `{t['command']}`: {t['wall_seconds']:.2f} s wall, {t['eval_seconds']:.2f} s evaluating; "
                     f"gltfbake end to end (positions only, like three) is "
                     f"{t['gltfbake_end_to_end_speedup_vs_three_wall']:.1f}x faster than its wall "
                     f"time, {t['gltfbake_end_to_end_speedup_vs_three_eval'] or 0:.1f}x than its evaluation alone")
    return "\n".join(lines)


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
    a = ap.parse_args(argv)
    r = run(a.vertices, a.joints, a.influences, a.duration, a.fps, a.three, threads=a.threads, repeat=a.repeat)
    print(json.dumps(r, indent=1) if a.json else format_table(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
