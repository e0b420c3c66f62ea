"""Properties of the samplers and of skinning over random inputs (hypothesis)."""
import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from gltfbake.evaluate.animation import Sampler
from gltfbake.evaluate.transforms import normalize

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False, width=32)


@st.composite
def keyed(draw, width=3):
    n = draw(st.integers(2, 12))
    gaps = draw(arrays(np.float64, n, elements=st.floats(1e-3, 5.0)))
    times = np.cumsum(gaps) - gaps[0]
    values = draw(arrays(np.float64, (n, width), elements=finite))
    return times, values


@settings(max_examples=200, deadline=None)
@given(keyed(), st.sampled_from(["LINEAR", "STEP"]))
def test_keys_are_hit_and_values_stay_between_neighbours(kv, interp):
    times, values = kv
    s = Sampler(times, values, interp)
    np.testing.assert_allclose(s.evaluate(times), values, rtol=0, atol=1e-9 * (1 + np.abs(values).max()))
    mid = (times[:-1] + times[1:]) / 2
    got = s.evaluate(mid)
    lo, hi = np.minimum(values[:-1], values[1:]), np.maximum(values[:-1], values[1:])
    assert np.all(got >= lo - 1e-9 * (1 + np.abs(values).max())) and np.all(got <= hi + 1e-9 * (1 + np.abs(values).max()))
    # clamped outside the key range
    np.testing.assert_array_equal(s.evaluate(np.array([times[0] - 1, times[-1] + 1])), values[[0, -1]])


@settings(max_examples=150, deadline=None)
@given(keyed(width=4))
def test_slerp_stays_unit_and_hits_normalised_keys(kv):
    times, values = kv
    assume(np.all(np.linalg.norm(values, axis=1) >= 1e-3))  # rotation keys are never near zero (refused)
    s = Sampler(times, values, "LINEAR")
    t = np.linspace(times[0] - 0.5, times[-1] + 0.5, 37)
    q = s.evaluate(t, rotation=True)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    on = s.evaluate(times, rotation=True)
    # q and -q are one rotation: compare up to sign
    dots = np.abs(np.sum(on * normalize(values), axis=1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 6), st.integers(1, 40), st.integers(1, 3), st.integers(0, 2**31 - 1))
def test_blocked_kernel_equals_the_weighted_sum_of_joint_transforms(njoints, nverts, influences, seed):
    """Random joints, weights and block sizes: the kernel's result is sum_i w_i M_ji p, computed
    here vertex by vertex with einsum (no blocking, no expansion)."""
    from gltfbake.skin import kernel
    from gltfbake.samples import quat_axis_angle
    from gltfbake.evaluate.transforms import compose_trs

    rng = np.random.default_rng(seed)
    pts = rng.uniform(-2, 2, (nverts, 3))
    joints = rng.integers(0, njoints, (nverts, influences))
    w = rng.uniform(0.0, 1.0, (nverts, influences))
    w[:, 0] += 0.1
    w /= w.sum(1, keepdims=True)
    mats = compose_trs(rng.uniform(-5, 5, (3, njoints, 3)),
                       quat_axis_angle(rng.normal(size=3), rng.uniform(-180, 180, (3, njoints))),
                       rng.uniform(0.5, 2.0, (3, njoints, 3)))
    plan = kernel.SkinPlan(joints, w, pts, dtype=np.float64, block=int(rng.integers(1, 9)))
    out = np.empty((3, nverts, 3), np.float32)
    kernel.skin_frames(plan, mats, None, None, out, None)
    ph = np.concatenate([pts, np.ones((nverts, 1))], 1)
    expected = np.einsum("vi,fvirc,vc->fvr", w, mats[:, joints][..., :3, :], ph)
    np.testing.assert_allclose(out, expected, atol=2e-5 * (1 + np.abs(expected).max()))
