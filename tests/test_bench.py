"""The benchmark runs and reports every figure (timings are read by people, never asserted)."""
from gltfbake import bench


def test_benchmark_reports_every_stage_on_a_small_rig():
    r = bench.run(vertices=2_500, joints=8, duration=1.0, fps=10, naive_frames=2, repeat=2)
    assert r["rig"]["frames"] == 11 and r["rig"]["vertices"] == 2_500
    assert set(r["stages"]) == {"load", "hierarchy", "skin positions+normals", "skin streamed chunks", "write NPZ"}
    assert r["stages"]["skin streamed chunks"]["frames_per_chunk"] >= 1
    assert len(r["stages"]["skin positions+normals"]["runs"]) == 2
    assert r["naive"]["speedup"] > 0 and r["end_to_end"]["peak_rss_mb"] > 0
    text = bench.format_table(r)
    assert "naive per-frame, per-joint loop" in text and "end to end `gltfbake bake rig.glb" in text
