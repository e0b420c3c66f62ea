"""The rigid-body maths against an independent oracle: scipy's Rotation (quaternions in the
same x, y, z, w order glTF uses) for rotation matrices, slerp, composition and decomposition."""
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation, Slerp

from gltfbake.evaluate.transforms import compose_trs, decompose, normal_matrices, quat_to_matrix3, slerp

finite = st.floats(-1.0, 1.0, allow_nan=False, width=64)
quats = arrays(np.float64, (8, 4), elements=finite).filter(lambda q: np.all(np.linalg.norm(q, axis=1) > 0.1))


@settings(max_examples=100, deadline=None)
@given(quats)
def test_rotation_matrices_are_scipys(q):
    np.testing.assert_allclose(quat_to_matrix3(q), Rotation.from_quat(q).as_matrix(), atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(quats, quats, arrays(np.float64, 8, elements=st.floats(0, 1)))
def test_slerp_is_scipys_along_the_shorter_arc(a, b, u):
    got = slerp(a, b, u)
    for i in range(len(a)):
        qa, qb = a[i] / np.linalg.norm(a[i]), b[i] / np.linalg.norm(b[i])
        if qa @ qb < 0:  # glTF: the shorter arc (scipy's Slerp takes the shorter one too, as rotations)
            qb = -qb
        expect = Slerp([0, 1], Rotation.from_quat([qa, qb]))([u[i]]).as_matrix()[0]
        np.testing.assert_allclose(Rotation.from_quat(got[i]).as_matrix(), expect, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(quats, arrays(np.float64, (8, 3), elements=st.floats(-10, 10)),
       arrays(np.float64, (8, 3), elements=st.floats(0.1, 3)))
def test_trs_composes_and_decomposes_as_scipy_says(q, t, s):
    m = compose_trs(t, q, s)
    expect = np.tile(np.eye(4), (8, 1, 1))
    expect[:, :3, :3] = Rotation.from_quat(q).as_matrix() * s[:, None, :]  # T * R * S: columns scaled
    expect[:, :3, 3] = t
    np.testing.assert_allclose(m, expect, atol=1e-12)
    for i in range(8):
        t2, r2, s2 = decompose(m[i])
        np.testing.assert_allclose(t2, t[i], atol=1e-9)
        np.testing.assert_allclose(s2, s[i], rtol=1e-9)
        np.testing.assert_allclose(Rotation.from_quat(r2).as_matrix(), Rotation.from_quat(q[i]).as_matrix(), atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(quats, arrays(np.float64, (8, 3), elements=st.floats(0.1, 3)))
def test_normal_matrices_are_the_inverse_transpose(q, s):
    m = compose_trs(np.zeros((8, 3)), q, s)
    np.testing.assert_allclose(normal_matrices(m), np.linalg.inv(m[:, :3, :3]).transpose(0, 2, 1), rtol=1e-9, atol=1e-12)
