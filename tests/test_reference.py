"""Every shared third-party asset against the three.js reference bakes (independent code)."""
import numpy as np
import pytest

import gltfbake
from shared import asset_file, read_ref, reference_cases

CASES = reference_cases()


def _rotation_key_deviation(asset, clip) -> float:
    """How far the clip's rotation keys are from unit length.  three.js slerps the raw keys; the
    glTF spec says they are unit quaternions, so gltfbake normalises them.  The two results
    differ by about this much, relative to the asset's size (reference README)."""
    if clip is None:
        return 0.0
    devs = [np.abs(np.linalg.norm(ch.sampler.values.reshape(-1, 4), axis=1) - 1).max()
            for ch in clip.channels if ch.path == "rotation"]
    return float(max(devs, default=0.0))


@pytest.mark.skipif(not CASES, reason="../shared is not beside this clone (reference bakes absent)")
@pytest.mark.parametrize("asset_name,case", CASES, ids=[f"{a}/{c}" for a, c in CASES])
def test_bake_of_a_shared_asset_matches_its_threejs_reference(asset_name, case):
    ref, man = read_ref(f"{asset_name}/{case}")
    asset = gltfbake.load(asset_file(asset_name))
    anim = None if man["animation"] is None else man["animation"]["index"]
    with _nowarn():
        result = gltfbake.bake(asset, animation=anim, times=man["times"]).result()
    assert set(result.primitives) == set(ref), "same primitives baked as three.js"
    np.testing.assert_array_equal(result.times, np.asarray(man["times"]))
    dev = _rotation_key_deviation(asset, asset.clip(anim))
    for key, r in ref.items():
        got = result[key]
        p = r["positions"]
        diag = float(np.linalg.norm(p.reshape(-1, 3).max(0) - p.reshape(-1, 3).min(0)))
        tol = 1e-4 + 4 * dev  # 1e-4 of the diagonal, plus the documented three.js deviation
        err = np.abs(got.positions - p).max() / diag
        assert err < tol, f"{key}: position error {err:.3g} of the diagonal (tolerance {tol:.3g})"
        assert got.positions.dtype == np.float32 and got.positions.shape == p.shape
        if r["normals_it"] is not None:
            # three's shader convention and the inverse-transpose agree for rigid joints; the
            # spec-following result is the inverse-transpose one.
            nerr = np.abs(got.normals - r["normals_it"]).max()
            assert nerr < 1e-3 + 4 * dev, f"{key}: normal error {nerr:.3g}"


class _nowarn:
    """Baking a valid shared asset must not warn, except where the asset really is off."""

    def __enter__(self):
        import warnings

        self._cm = warnings.catch_warnings(record=True)
        self.log = self._cm.__enter__()
        warnings.simplefilter("always")
        return self

    def __exit__(self, *exc):
        self._cm.__exit__(*exc)
        msgs = [str(w.message) for w in self.log if issubclass(w.category, gltfbake.GltfWarning)]
        assert not msgs, msgs
        return False
