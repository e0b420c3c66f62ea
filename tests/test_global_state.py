"""gltfbake as a library inside someone else's process: what it changes stays scoped to the call."""
import os
import threading
import warnings

import numpy as np

import gltfbake
from shared import ARM


def test_the_cli_leaves_the_warning_machinery_as_it_found_it(tmp_path):
    from click.testing import CliRunner

    from gltfbake.cli import main

    before = warnings.showwarning, list(warnings.filters)
    r = CliRunner().invoke(main, ["bake", ARM, "-o", str(tmp_path / "a.npz"), "--strict"])
    assert r.exit_code == 0, r.output
    assert (warnings.showwarning, list(warnings.filters)) == before


def test_two_bakes_on_two_threads_give_the_bytes_of_one(tmp_path):
    """BLAS is held to one thread while either bake runs its products (a counted, process-wide
    limit), so neither's summation order, and so neither's output, depends on the other."""
    from gltfbake.samples import scalable_rig

    scalable_rig(vertices=40_000, joints=16, duration=2.0).save(tmp_path / "rig.glb")
    asset = gltfbake.load(tmp_path / "rig.glb")
    alone = gltfbake.bake(asset, fps=30).result()["node16_mesh0_prim0"].positions
    out = [None, None]

    def run(i):
        out[i] = gltfbake.bake(gltfbake.load(tmp_path / "rig.glb"), fps=30).result()["node16_mesh0_prim0"].positions

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for o in out:
        assert np.array_equal(o, alone)


def test_bad_thread_count_in_the_environment_is_a_usage_error(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "gltfbake", "bake", ARM, "-o", tmp_path / "a.npz"], capture_output=True,
                       text=True, env={**os.environ, "GLTFBAKE_THREADS": "abc"})
    assert r.returncode == 2 and r.stderr.startswith("error: GLTFBAKE_THREADS")


def test_the_pytest_plugin_does_not_set_environment_variables():
    from gltfbake.testing import UPDATE_ENV

    assert UPDATE_ENV not in os.environ
