"""Primitive topology: strips and fans to triangles, skipped modes, flat normals (per face, also in
the frames a Bake hands out without output buffers)."""
import os

import numpy as np
import pytest

import gltfbake
from gltfbake.gltf.builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfBuilder
from gltfbake.skin.primitives import triangles_from
from shared import tetra_asset


def test_strip_alternates_winding_and_fan_pivots_on_the_first_vertex():
    idx = np.arange(5)
    np.testing.assert_array_equal(triangles_from(5, idx), [[0, 1, 2], [1, 3, 2], [2, 3, 4]])
    np.testing.assert_array_equal(triangles_from(6, idx), [[1, 2, 0], [2, 3, 0], [3, 4, 0]])
    np.testing.assert_array_equal(triangles_from(4, np.arange(6)), [[0, 1, 2], [3, 4, 5]])


def _asset(tmp_path, mode, indices=None, normals=False):
    b = GltfBuilder()
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    prim = {"attributes": {"POSITION": b.accessor(pos, target=ARRAY_BUFFER)}, "mode": mode}
    if indices is not None:
        prim["indices"] = b.accessor(np.asarray(indices, np.uint16), target=ELEMENT_ARRAY_BUFFER, minmax=False)
    m = b.add("meshes", {"primitives": [prim]})
    b.node(root=True, mesh=m)
    b.save(tmp_path / "p.glb")
    return gltfbake.load(tmp_path / "p.glb")


def test_strip_primitive_bakes_as_triangles(tmp_path):
    res = gltfbake.bake(_asset(tmp_path, 5), animation=None).result()
    np.testing.assert_array_equal(res["node0_mesh0_prim0"].indices, [[0, 1, 2], [1, 3, 2]])
    # both triangles face +z (the strip's winding formula keeps them front-facing): flat, per face
    assert res["node0_mesh0_prim0"].normals is None
    np.testing.assert_allclose(res["node0_mesh0_prim0"].face_normals[0], [[0, 0, 1]] * 2, atol=1e-7)


def test_points_and_lines_are_skipped_with_a_warning_and_nothing_is_an_error(tmp_path):
    with pytest.warns(gltfbake.GltfWarning, match="LINES primitive skipped"):
        with pytest.raises(gltfbake.GltfError, match="nothing to bake"):
            gltfbake.bake(_asset(tmp_path, 1), animation=None).result()


def test_flat_normals_of_shared_vertices_are_per_face(tmp_path):
    # triangle 0 faces +z; triangle 1 (reusing vertices 1 and 2) faces -z: a shared vertex
    # cannot hold both, so flat normals are one per face
    res = gltfbake.bake(_asset(tmp_path, 4, indices=[0, 1, 2, 1, 2, 3]), animation=None).result()
    np.testing.assert_allclose(res["node0_mesh0_prim0"].face_normals[0], [[0, 0, 1], [0, 0, -1]], atol=1e-7)


def test_a_partial_triangle_is_dropped_with_a_warning(tmp_path):
    with pytest.warns(gltfbake.GltfWarning, match="4 indices are not a whole number of triangles"):
        res = gltfbake.bake(_asset(tmp_path, 4, indices=[0, 1, 2, 3]), animation=None).result()
    np.testing.assert_array_equal(res["node0_mesh0_prim0"].indices, [[0, 1, 2]])


def test_frames_without_buffers_shape_flat_normals_per_face(tmp_path):
    import gltfbake
    from gltfbake import Bake

    job = Bake(gltfbake.load(tetra_asset(tmp_path / "t.glb")), times=[0.0, 0.5])
    pos, fn = job.frames(0, 2)["node0_mesh0_prim0"]
    assert pos.shape == (2, 4, 3) and fn.shape == (2, 4, 3)  # 4 vertices, 4 faces
    np.testing.assert_allclose(np.linalg.norm(fn, axis=-1), 1, atol=1e-6)


def test_a_primitive_left_without_triangles_is_one_line_for_meshes_and_baked_elsewhere(tmp_path):
    """A strip of two indices (valid glTF: the validator only warns) has no whole triangle: the
    formats that write a mesh refuse it in one line naming it (an accessor of no element is
    invalid glTF), before writing anything; the NPZ holds its vertices."""
    from shared import invoke

    _asset(tmp_path, 5, indices=[0, 1])
    for args in (["-o", "a.glb"], ["-o", "a.gltf"], ["-o", "a.glb", "--tolerance", "1e-3"], ["-o", "v", "--format", "vat"]):
        r = invoke("bake", tmp_path / "p.glb", *[str(tmp_path / a) if a in ("a.glb", "a.gltf", "v") else a for a in args])
        assert r.exit_code == 1 and r.stderr.splitlines() == [
            f"error: {tmp_path / 'p.glb'}: /meshes/0/primitives/0: primitive node0_mesh0_prim0 has no whole triangle: "
            f"{'vat' if 'vat' in args else args[1][-4:].lstrip('.')} output cannot hold it (npz, obj, pc2, mdd and usd can)"], r.stderr
    assert sorted(os.listdir(tmp_path)) == ["p.glb"]
    assert invoke("bake", tmp_path / "p.glb", "-o", tmp_path / "a.npz", "-q").exit_code == 0
    with np.load(tmp_path / "a.npz") as d:
        assert d["node0_mesh0_prim0/positions"].shape[1:] == (4, 3)
