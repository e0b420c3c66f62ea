"""gltfbake as a library inside someone else's process: what it changes stays scoped to the call."""
import os
import threading
import warnings

import numpy as np

import gltfbake
from shared import ARM
from shared import invoke as cli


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
    r = cli("bake", ARM, "-o", tmp_path / "a.npz", env={"GLTFBAKE_THREADS": "abc"})
    assert r.returncode == 2 and r.stderr.startswith("error: GLTFBAKE_THREADS")
    assert os.listdir(tmp_path) == []


def test_the_update_option_stays_inside_the_pytest_plugin(tmp_path, request):
    """--gltfbake-update-golden reaches the plugin's own golden checks but is not put into the
    environment, where it would leak into the child processes of the tests under it."""
    from types import SimpleNamespace

    from gltfbake import testing

    before = dict(os.environ)
    given = SimpleNamespace(getoption=lambda name, default=None: name == "--gltfbake-update-golden")
    try:
        testing.pytest_configure(given)
        assert dict(os.environ) == before
        testing.assert_bake_matches(ARM, tmp_path / "g.npz", times=[0, 1])  # written, not compared
    finally:
        testing.pytest_configure(request.config)  # this session's own option again
    assert (tmp_path / "g.npz").exists()


def test_a_command_in_this_process_leaves_signal_handlers_and_warning_filters_in_force(tmp_path):
    """Most tests run the command in their own process (CliRunner): SIGTERM, SIGHUP and SIGINT
    get their handlers back, and pytest's filters (GltfWarning is an error) hold again, while the
    command's own warning still reached its stderr."""
    import signal

    import pytest

    from gltfbake.errors import GltfWarning

    sigs = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)
    before = [signal.getsignal(s) for s in sigs]
    r = cli("bake", ARM, "-o", tmp_path / "pc", "--format", "pc2", "-a", "wave", "--fps", 4.4)
    assert r.returncode == 0 and "warning: " in r.stderr and "off the 4.4 fps grid" in r.stderr, r.stderr
    assert [signal.getsignal(s) for s in sigs] == before
    with pytest.raises(GltfWarning):
        warnings.warn("still an error here", GltfWarning, stacklevel=1)
