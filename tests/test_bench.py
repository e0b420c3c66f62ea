"""The benchmark runs and reports every figure (timings are read by people, never asserted)."""
import os
import sys

from gltfbake import bench

STAGES = ("load", "hierarchy", "skin positions+normals", "skin positions only", "skin dual quaternions",
          "skin streamed chunks", "streamed, positions only", "write NPZ")


def test_benchmark_reports_every_stage_on_a_tiny_rig(monkeypatch):
    # without its batch section, which starts three Dask clusters (test_dask.py runs batches on one)
    monkeypatch.setitem(sys.modules, "distributed", None)
    tiny = {"primitives": 5, "joints": 6, "vertices": (30, 90), "duration": 1.0}  # the format rows' asset, small
    before = dict(os.environ)
    r = bench.run(vertices=2_500, joints=8, duration=1.0, fps=10, naive_frames=2, repeat=1, many=tiny)
    assert r["rig"]["frames"] == 11 and r["rig"]["vertices"] == 2_500
    assert set(r["stages"]) == set(STAGES)
    assert r["stages"]["skin streamed chunks"]["frames_per_chunk"] >= 1
    assert 0 < r["end_to_end"]["peak_rss_mb"] < 2_000  # a child's own peak, in MB (not KB, not the parent's)
    text = bench.format_table(r)
    lines = text.splitlines()
    for stage in STAGES:
        assert any(line.startswith(stage) for line in lines), stage
    for figure in ("naive per-frame, per-joint loop", "normals add", "end to end `gltfbake bake rig.glb", "compact replay against",
                   "skinned replay against", "--replay skin",
                   "write bandwidth", "preview: one frame", "many primitives (samples.many_primitives): 5 primitives",
                   "compact replay / exact replay", "dual quaternions (NPZ, end to end) at",
                   "normals add", "to the streamed bake into reused buffers",
                   "text formats, the first 11 frames; numpy's fastest formatting", "x numpy's",
                   "streamed bake in one process (no start-up, no writing), 3 runs of each",
                   "a Python process that only writes the positions-only bake's"):
        assert figure in text, figure
    floor = r["write_floor"]
    assert len(floor["floor_seconds"]) == len(floor["bake_seconds"]) == 3 and floor["output_mb"] > 0
    rows = r["many_primitives"]["rows"]
    assert ("children's bytecode cached" in text) == bool(before.get("PYTHONDONTWRITEBYTECODE"))
    for key in ("PYTHONDONTWRITEBYTECODE", "PYTHONPYCACHEPREFIX"):  # the children's bytecode cache is theirs alone
        assert os.environ.get(key) == before.get(key)
    assert list(rows) == [name for name, _, _ in bench.FORMAT_ROWS]
    assert r["many_primitives"]["asset"]["frames"] == 11
    text_rows = r["many_primitives"]["text"]
    assert list(text_rows["rows"]) == ["obj", "usda"] and text_rows["numpy"]["mb_per_s"] > 0
    assert all(e["output_mb"] > 0 and e["mb_per_s"] > 0 for e in text_rows["rows"].values())
    assert rows["npz"]["over_npz"] == 1.0 and all(e["output_mb"] > 0 and e["peak_rss_mb"] > 0 for e in rows.values())


def test_the_write_floor_writes_exactly_the_bytes_asked_for(tmp_path):
    for n in (0, 5, bench.FLOOR_BUFFER + 3):  # (less than a float, more than one buffer)
        assert bench.write_floor(str(tmp_path), n) > 0  # (it checks the size before removing the file)
    assert os.listdir(tmp_path) == []
