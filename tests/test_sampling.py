"""Animation samplers against values worked out by hand (glTF 2.0 Appendix C), and the times a bake
samples: the --fps grid, --frames, --keys, --cycle, --start and --end, and parsed --times."""
import numpy as np
import pytest

import gltfbake
from gltfbake.evaluate.animation import Sampler
from gltfbake.evaluate.times import TimeSpec, fps_times, parse_times
from shared import ARM

KEYS = np.array([1.0, 2.0, 4.0])  # uneven spacing on purpose
VALS = np.array([[0.0], [10.0], [30.0]])


@pytest.mark.parametrize("t,expected", [
    (0.0, 0.0), (1.0, 0.0), (1.5, 5.0), (2.0, 10.0), (3.0, 20.0), (3.5, 25.0), (4.0, 30.0), (9.0, 30.0)])
def test_linear_on_between_and_outside_keys(t, expected):
    assert Sampler(KEYS, VALS, "LINEAR").evaluate(np.array([t]))[0, 0] == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("t,expected", [
    (0.5, 0.0), (1.0, 0.0), (1.999, 0.0), (2.0, 10.0), (3.9, 10.0), (4.0, 30.0), (5.0, 30.0)])
def test_step_holds_until_next_key(t, expected):
    assert Sampler(KEYS, VALS, "STEP").evaluate(np.array([t]))[0, 0] == expected


def test_cubicspline_hermite_with_tangents_scaled_by_key_interval():
    # keys at 1 and 4 (interval 3): v0 = 0, out-tangent b0 = 2; v1 = 6, in-tangent a1 = -1
    keys = np.array([1.0, 4.0])
    vals = np.array([[[9.0], [0.0], [2.0]], [[-1.0], [6.0], [9.0]]])  # [a, v, b] per key
    s = Sampler(keys, vals, "CUBICSPLINE")
    t = np.array([0.0, 1.0, 2.5, 4.0, 7.0])
    got = s.evaluate(t)[:, 0]
    # Hand computation at u = 0.5: h00 = .5, h10 = .125, h01 = .5, h11 = -.125, dt = 3
    mid = 0.5 * 0 + 0.125 * 3 * 2 + 0.5 * 6 + (-0.125) * 3 * (-1)
    np.testing.assert_allclose(got, [0.0, 0.0, mid, 6.0, 6.0], atol=1e-12)


def test_slerp_takes_the_shorter_arc_and_hits_keys_exactly():
    # 0 degrees and 270 degrees about z; q(270) = -q(-90): the short way is -90 degrees.
    q0 = [0, 0, 0, 1]
    a = np.radians(270) / 2
    q1 = [0, 0, np.sin(a), np.cos(a)]
    s = Sampler(np.array([0.0, 1.0]), np.array([q0, q1]), "LINEAR")
    mid = s.evaluate(np.array([0.5]), rotation=True)[0]
    expected = np.array([0, 0, np.sin(np.radians(-45) / 2), np.cos(np.radians(-45) / 2)])
    assert np.allclose(mid, expected) or np.allclose(mid, -expected)
    on_key = s.evaluate(np.array([1.0]), rotation=True)[0]
    assert np.allclose(np.abs(on_key @ np.array(q1)), 1.0)


def test_slerp_is_constant_angular_speed():
    a = np.radians(120)
    s = Sampler(np.array([0.0, 1.0]), np.array([[0, 0, 0, 1], [0, 0, np.sin(a / 2), np.cos(a / 2)]]), "LINEAR")
    q = s.evaluate(np.array([0.25]), rotation=True)[0]
    assert 2 * np.degrees(np.arctan2(q[2], q[3])) == pytest.approx(30.0)


def test_cubicspline_rotation_is_normalised():
    vals = np.zeros((2, 3, 4))
    vals[0, 1] = [0, 0, 0, 1]
    vals[1, 1] = [0, 0, 1, 0]
    vals[0, 2] = [0, 0, 3, 0]  # a large tangent pushes the spline off the unit sphere
    q = Sampler(np.array([0.0, 1.0]), vals, "CUBICSPLINE").evaluate(np.linspace(0, 1, 7), rotation=True)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)


def test_single_key_is_constant():
    s = Sampler(np.array([2.0]), np.array([[3.0, 4.0, 5.0]]), "LINEAR")
    np.testing.assert_array_equal(s.evaluate(np.array([0.0, 2.0, 7.0])), [[3, 4, 5]] * 3)


def test_fps_grid_ends_exactly_at_the_duration():
    t = fps_times(np.float32(3.4166667), 30)
    assert len(t) == 104 and t[-1] == float(np.float32(3.4166667)) and t[-2] == pytest.approx(3.4)
    np.testing.assert_allclose(t[:103], np.arange(103) / 30)
    # a grid point within 1e-6 of the end becomes the end, no near-duplicate sample
    t = fps_times(np.float32(0.6666667), 30)
    assert len(t) == 21 and t[-1] == float(np.float32(0.6666667))
    assert list(fps_times(1.0, 4)) == [0, 0.25, 0.5, 0.75, 1.0]
    assert list(fps_times(0.0, 30)) == [0.0]


def test_parse_times_keeps_order_and_refuses_bad_values():
    assert list(parse_times("1, 0.5,0")) == [1.0, 0.5, 0.0]
    for bad in ("-1", "x", "nan", "", "0,,1", "0,1,", ",0"):
        with pytest.raises(ValueError):
            parse_times(bad)


@pytest.fixture(scope="module")
def arm():
    return gltfbake.load(ARM)


def test_start_end_are_clamped_and_end_exactly(arm):
    clip = arm.clip("bend")  # 0 .. 1 s
    t, rule, _ = TimeSpec(fps=10, start=0.25, end=5.0).resolve(clip)
    np.testing.assert_allclose(t, [0.25, 0.35, 0.45, 0.55, 0.65, 0.75, 0.85, 0.95, 1.0])
    assert t[-1] == 1.0
    t, _, _ = TimeSpec(fps=10, start=-3, end=0.2).resolve(clip)
    np.testing.assert_allclose(t, [0.0, 0.1, 0.2])


def test_frame_count_key_times_and_cycle_give_the_expected_times(arm):
    clip = arm.clip("bend")
    t, _, _ = TimeSpec(frames=5).resolve(clip)
    np.testing.assert_allclose(t, [0, 0.25, 0.5, 0.75, 1.0])
    t, _, _ = TimeSpec(keys=True).resolve(clip)  # elbow 0, 0.4, 1; shoulder 0, 1; wrist 0, 0.5
    np.testing.assert_allclose(t, [0.0, 0.4, 0.5, 1.0], atol=1e-7)
    # bend does not loop: --cycle keeps its last sample; wave returns to its first pose
    assert len(TimeSpec(fps=10, cycle=True).resolve(clip)[0]) == 11
    t, rule, _ = TimeSpec(fps=10, cycle=True).resolve(arm.clip("wave"))
    assert len(t) == 20 and t[-1] == pytest.approx(1.9) and "--cycle" in rule
