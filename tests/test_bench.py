"""The benchmark runs and reports every figure (timings are read by people, never asserted)."""
import numpy as np
import pytest

from gltfbake import bench


def test_benchmark_reports_every_stage_on_a_small_rig():
    r = bench.run(vertices=2_500, joints=8, duration=1.0, fps=10, naive_frames=2, repeat=2)
    assert r["rig"]["frames"] == 11 and r["rig"]["vertices"] == 2_500
    assert set(r["stages"]) == {"load", "hierarchy", "skin positions+normals", "skin dual quaternions",
                                "skin streamed chunks", "write NPZ"}
    assert r["stages"]["skin streamed chunks"]["frames_per_chunk"] >= 1
    assert len(r["stages"]["skin positions+normals"]["runs"]) == 2
    # the reported ratios are the reported times' ratios (how fast is read by people, not asserted)
    skin = r["stages"]["skin positions+normals"]
    assert r["naive"]["speedup"] == pytest.approx(r["naive"]["seconds_extrapolated"] / skin["seconds"])
    assert skin["seconds"] == pytest.approx(float(np.median(skin["runs"])))
    e2e = r["end_to_end"]
    assert e2e["mvf_per_s"] == pytest.approx(11 * 2_500 / e2e["seconds"] / 1e6)
    assert 0 < e2e["peak_rss_mb"] < 2_000  # a child's own peak, in MB (not KB, not the parent's)
    pair = r["compact_against_exact"]  # in turn, the ratio of the best of each
    assert pair["runs"] == 2 and r["end_to_end_compact"]["seconds"] == min(pair["compact_seconds"])
    assert pair["ratio_of_best"] == pytest.approx(min(pair["compact_seconds"]) / min(pair["exact_seconds"]))
    text = bench.format_table(r)
    assert "naive per-frame, per-joint loop" in text and "end to end `gltfbake bake rig.glb" in text
    assert "compact replay against the exact one, 2 runs of each in turn" in text
