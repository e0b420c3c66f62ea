"""pytest helpers for golden-file tests of baked animation (a pytest plugin, registered by
gltfbake's entry point, so installing gltfbake is enough):

    def test_walk(gltfbake_golden):
        gltfbake_golden("assets/fox.glb", "tests/golden/fox_walk.npz", animation="Walk", fps=10)

or without the fixture, ``assert_bake_matches(asset, golden, ...)``.  A missing or outdated
golden file fails with the worst primitive, frame and vertex; ``pytest --gltfbake-update-golden``
(re)writes the golden files instead, as pytest-regressions' ``--force-regen`` does.
"""
from __future__ import annotations

import os

from .defaults import GOLDEN_RTOL
from .engine.options import BakeOptions

_D = BakeOptions()  # the defaults

UPDATE_ENV = "GLTFBAKE_UPDATE_GOLDEN"


class GoldenMismatch(AssertionError):
    pass


def assert_bake_matches(asset, golden, animation=_D.animation, times=None, fps: float = _D.fps, rtol: float = GOLDEN_RTOL,
                        update: bool | None = None, label: str | None = None, **bake_options) -> None:
    """Bake ``asset`` (a path or a loaded :class:`gltfbake.Asset`) and compare its positions with
    the NPZ ``golden`` within ``rtol`` of each primitive's bounding-box diagonal (a position
    that is not finite on either side is a mismatch).

    With ``update`` (default: the ``--gltfbake-update-golden`` option, or GLTFBAKE_UPDATE_GOLDEN=1)
    the golden file is written instead, once a session: a later test with the same golden file
    is compared with what the first wrote (a bake that differs fails, rather than silently
    replacing the first's golden; options that cannot change the result pass).  ``label``
    names the picture of a difference (default: the golden file's name; the fixture passes the
    test's, so that tests sharing a golden file do not write over each other's picture).
    """
    import gltfbake

    from .formats.npz_reader import Clip, read_npz
    from .inspect.compare import diff, format_report
    from .errors import GltfError

    _check_rtol(rtol)
    if update is None:
        update = _update_option or os.environ.get(UPDATE_ENV) == "1"
    source = _where(asset) if not isinstance(asset, gltfbake.Asset) else asset.name
    if not isinstance(asset, gltfbake.Asset):
        asset = gltfbake.load(asset)
    given = os.fspath(golden)
    golden = os.path.abspath(given)
    from .io.atomic import refuse_protected

    # the CLI's refusal: a golden file that is the input (or a buffer or image of it) is never
    # compared, so no failure suggests rewriting it, and never written
    refuse_protected(given, asset.input.referenced_files())
    result = gltfbake.bake(asset, animation=animation, times=times, fps=fps, **bake_options).result()
    if update and os.path.realpath(golden) not in _written:  # (once a session: later tests compare with it)
        _written.add(os.path.realpath(golden))
        os.makedirs(os.path.dirname(golden), exist_ok=True)
        from .formats.npz import save

        save(result, golden)
        return
    if not os.path.exists(golden):
        raise GoldenMismatch(f"golden file {_where(given)} does not exist (the bake of {source} was to be compared "
                             "with it); run pytest --gltfbake-update-golden to create it")
    try:
        clips = read_npz(golden)
    except GltfError as exc:
        raise GoldenMismatch(f"golden file {_where(given)} cannot be read ({exc.message}); run pytest "
                             "--gltfbake-update-golden to rewrite it") from None
    ours = Clip(None, result.times, {k: p.positions for k, p in result.primitives.items()},
                triangles={k: p.indices for k, p in result.primitives.items()})
    rep = diff(clips[0].times, clips[0].positions, ours.times, ours.positions, tolerance=rtol)
    if not rep.ok(rtol):
        worst = rep.worst()
        head = (f"bake of {source} differs from golden file {_where(given)}" +
                (f": worst {worst.key}, frame {worst.frame} (t = {worst.time:.6g} s), vertex {worst.vertex}, "
                 f"{worst.max_rel:.3g} of the diagonal (rtol {rtol:g})"
                 if worst and worst.max_rel is not None and not rep.problems else ""))
        raise GoldenMismatch(head + "\n" + format_report(rep, rtol, "golden", "bake") +
                             _picture(golden, rep, clips[0], ours, label) +
                             "\n(run pytest --gltfbake-update-golden to accept the new bake)")


def _check_rtol(rtol) -> None:
    import numbers

    if not (isinstance(rtol, numbers.Real) and not isinstance(rtol, bool) and 0 < float(rtol) < float("inf")):
        from .errors import ParameterError

        raise ParameterError("{rtol} must be a positive, finite fraction of the diagonal, not {value!r}", "rtol",
                             value=rtol)


def _where(path) -> str:
    """``path`` as given, and where it resolved to when that differs (a relative path is read
    from the working folder, which pytest does not fix)."""
    path = os.fspath(path)
    full = os.path.abspath(path)
    return path if full == path else f"{path} (resolved to {full} from the working folder {os.getcwd()})"


_written: set = set()  # golden files (real paths) written in this session (this process: not across xdist workers)


def _picture(golden: str, rep, golden_clip, ours, label: str | None = None) -> str:
    """A line naming the error map of the bake against ``golden`` (``compare --plot``'s picture),
    written to GLTFBAKE_DIFF_DIR (made if missing) or the temporary folder, never over the golden
    file; or why there is none."""
    import tempfile

    from .errors import GltfbakeError

    try:
        from .inspect.compare import difference_picture, plottable
        from .io.atomic import transaction

        chosen = plottable(rep, [(golden_clip, ours)])
        if isinstance(chosen, str):
            return f"\n(no picture: {chosen})"
        folder = os.path.abspath(os.environ.get("GLTFBAKE_DIFF_DIR") or tempfile.gettempdir())
        os.makedirs(folder, exist_ok=True)
        import re

        name = re.sub(r"[^A-Za-z0-9._-]+", "_", label or os.path.splitext(os.path.basename(golden))[0])[:120]
        path = os.path.join(folder, f"gltfbake-diff-{name}.png")
        with transaction(protect=[os.path.realpath(golden)]):
            difference_picture(*chosen, path, title=os.path.basename(golden))
        return f"\npicture of the difference: {path}"
    except (GltfbakeError, OSError) as exc:  # no Pillow, an unwritable folder
        return f"\n(no picture: {exc})"


# -- pytest plugin --------------------------------------------------------------------------------

def pytest_addoption(parser):
    parser.getgroup("gltfbake").addoption(
        "--gltfbake-update-golden", action="store_true", default=False,
        help="Rewrite gltfbake golden NPZ files with the current bakes instead of comparing.")


_update_option = False  # set from --gltfbake-update-golden, in this plugin only (not os.environ)


def pytest_configure(config):
    global _update_option
    _update_option = bool(config.getoption("--gltfbake-update-golden", default=False))


try:
    import pytest

    @pytest.fixture
    def gltfbake_golden(request):
        """``gltfbake_golden(asset, golden_npz, animation=..., times=..., rtol=...)``."""
        update = request.config.getoption("--gltfbake-update-golden", default=False)

        def check(asset, golden, **kwargs):
            kwargs.setdefault("update", update or None)
            kwargs.setdefault("label", request.node.nodeid)  # (test_walk of two modules: two pictures)
            assert_bake_matches(asset, golden, **kwargs)

        return check
except ImportError:  # pragma: no cover - the helpers work without pytest
    pass
