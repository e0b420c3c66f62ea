"""Mutated real assets either bake to finite output or are refused with a gltfbake error: never
a crash, a hang or a non-finite result.  The CI run is a few thousand cases; for a long run:

    python tests/fuzzing.py --cases 100000 --seed 7
"""
import os

import fuzzing

CASES = int(os.environ.get("GLTFBAKE_FUZZ_CASES", "4000"))


def test_mutated_assets_bake_or_are_refused(tmp_path):
    lines = []
    r = fuzzing.fuzz(CASES, seed=20261213, folder=str(tmp_path), time_limit=5.0, report=lines.append)
    assert not r["failures"], "\n".join(lines[:20])
    # the mutations must exercise both outcomes, or the test proves nothing
    assert r["ok"] > CASES // 10 and r["refused"] > CASES // 10, r


def test_cli_option_values_never_crash(tmp_path):
    lines = []
    r = fuzzing.fuzz_cli(int(os.environ.get("GLTFBAKE_FUZZ_CLI_CASES", "300")), seed=20261215, folder=str(tmp_path),
                         report=lines.append)
    assert not r["failures"], "\n".join(lines[:20])
    assert r[0] > 10 and r[2] > 10, r  # both accepted and refused values were exercised
