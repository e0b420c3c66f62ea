"""Accessor decoding: component types, normalization, strides, matrix padding, sparse data."""
import numpy as np
import pytest

import gltfbake
from gltfbake.gltf.builder import ARRAY_BUFFER, GltfBuilder


def _asset_with(b, tmp_path, name="a.glb"):
    b.node(root=True)
    b.save(tmp_path / name)
    return gltfbake.load(tmp_path / name)


@pytest.mark.parametrize("dtype,raw,expected", [
    (np.int8, [-128, -127, 0, 127], [-1.0, -1.0, 0.0, 1.0]),
    (np.uint8, [0, 51, 255, 1], [0.0, 0.2, 1.0, 1 / 255]),
    (np.int16, [-32768, -32767, 16384, 32767], [-1.0, -1.0, 16384 / 32767, 1.0]),
    (np.uint16, [0, 65535, 13107, 1], [0.0, 1.0, 0.2, 1 / 65535]),
])
def test_normalized_integers_follow_the_spec(tmp_path, dtype, raw, expected):
    b = GltfBuilder()
    i = b.accessor(np.array([raw], dtype), normalized=True)
    a = _asset_with(b, tmp_path)
    np.testing.assert_allclose(a.accessors.floats(i)[0], expected, rtol=1e-12)


def test_interleaved_byte_stride(tmp_path):
    b = GltfBuilder()
    rows = np.zeros(3, dtype=[("p", "<f4", 3), ("pad", "<f4"), ("n", "<f4", 3)])
    rows["p"] = [[1, 2, 3], [4, 5, 6], [7, 8, 9]]
    rows["n"] = [[0, 0, 1]] * 3
    view = b.view(rows.tobytes(), ARRAY_BUFFER, stride=28)
    b.gltf["accessors"] += [{"bufferView": view, "componentType": 5126, "count": 3, "type": "VEC3"},
                            {"bufferView": view, "byteOffset": 16, "componentType": 5126, "count": 3, "type": "VEC3"}]
    a = _asset_with(b, tmp_path)
    np.testing.assert_array_equal(a.accessors.get(0), rows["p"])
    np.testing.assert_array_equal(a.accessors.get(1), rows["n"])


def test_mat3_of_bytes_has_padded_columns(tmp_path):
    b = GltfBuilder()
    # each 3-byte column padded to 4: [1 2 3 _ 4 5 6 _ 7 8 9 _]
    data = bytes([1, 2, 3, 0, 4, 5, 6, 0, 7, 8, 9, 0])
    view = b.view(data)
    b.gltf["accessors"].append({"bufferView": view, "componentType": 5121, "count": 1, "type": "MAT3"})
    a = _asset_with(b, tmp_path)
    np.testing.assert_array_equal(a.accessors.get(0)[0], np.arange(1, 10))


def test_mat4_is_column_major(tmp_path):
    b = GltfBuilder()
    m = np.eye(4)
    m[:3, 3] = [5, 6, 7]  # a translation lives in the last column
    i = b.accessor(m[None], type="MAT4")
    a = _asset_with(b, tmp_path)
    np.testing.assert_array_equal(a.accessors.get(i)[0, 12:15], [5, 6, 7])


def test_sparse_over_zeros_and_over_a_base_view(tmp_path):
    b = GltfBuilder()
    base = np.arange(12, dtype=np.float32).reshape(4, 3)
    base_acc = b.accessor(base)
    over_zeros = b.sparse_accessor(4, [1, 3], [[9, 9, 9], [7, 7, 7]])
    over_base = b.sparse_accessor(4, [0], [[-1, -2, -3]], base=b.gltf["accessors"][base_acc]["bufferView"])
    a = _asset_with(b, tmp_path)
    np.testing.assert_array_equal(a.accessors.get(over_zeros), [[0, 0, 0], [9, 9, 9], [0, 0, 0], [7, 7, 7]])
    expected = base.copy()
    expected[0] = [-1, -2, -3]
    np.testing.assert_array_equal(a.accessors.get(over_base), expected)


def test_quantized_positions_with_node_scale(tmp_path):
    """KHR_mesh_quantization: int16 normalized positions, dequantised by the node's scale."""
    b = GltfBuilder()
    q = np.array([[32767, 0, 0], [0, -32767, 0], [0, 0, 16384]], np.int16)
    pos = b.accessor(q, normalized=True, target=ARRAY_BUFFER)
    m = b.add("meshes", {"primitives": [{"attributes": {"POSITION": pos}}]})
    b.node(root=True, mesh=m, scale=[4.0, 4.0, 4.0])
    b.gltf["extensionsUsed"] = b.gltf["extensionsRequired"] = ["KHR_mesh_quantization"]
    b.save(tmp_path / "q.glb")
    p = gltfbake.bake(gltfbake.load(tmp_path / "q.glb"), animation=None).result()["node0_mesh0_prim0"].positions[0]
    np.testing.assert_allclose(p, [[4, 0, 0], [0, -4, 0], [0, 0, 4 * 16384 / 32767]], rtol=1e-6)


def test_gltf_with_external_bin_and_data_uri(tmp_path):
    from gltfbake.samples import arm2d

    arm2d().save(tmp_path / "ext.gltf")
    arm2d().save(tmp_path / "emb.gltf", embed=True)
    arm2d().save(tmp_path / "bin.glb")
    results = [gltfbake.bake(gltfbake.load(tmp_path / n), times=[0.7]).result()["node3_mesh0_prim0"].positions
               for n in ("ext.gltf", "emb.gltf", "bin.glb")]
    np.testing.assert_array_equal(results[0], results[1])
    np.testing.assert_array_equal(results[0], results[2])


def test_sparse_index_type_is_named_as_in_the_spec(tmp_path):
    b = GltfBuilder()
    i = b.sparse_accessor(4, [1, 3], [[9, 9, 9], [7, 7, 7]])
    b.gltf["accessors"][i]["sparse"]["indices"]["componentType"] = 5126
    a = _asset_with(b, tmp_path)
    with pytest.raises(gltfbake.GltfError, match=r"sparse indices componentType FLOAT must be UNSIGNED_BYTE, "
                                                  r"UNSIGNED_SHORT or UNSIGNED_INT$"):
        a.accessors.get(i)


def test_a_dense_block_is_the_accessors_one_by_one():
    """GltfBuilder.dense_block: the same GLB bytes and document as an accessor (with the given
    bounds) per row, after a view that leaves the buffer unaligned."""
    rng = np.random.default_rng(3)
    rows = rng.standard_normal((5, 7, 3)).astype(np.float32)
    lo, hi = rows.min(axis=1).tolist(), rows.max(axis=1).tolist()
    one, block = GltfBuilder(), GltfBuilder()
    for b in (one, block):
        b.view(b"\1\2")
        b.accessor(np.arange(4.0), minmax=True)
    for i in range(5):
        one.accessor(rows[i], target=ARRAY_BUFFER, bounds=(lo[i], hi[i]))
    assert block.dense_block(rows, lo, hi) == 1
    assert block.glb_bytes() == one.glb_bytes()
    assert block.document() == one.document()
    assert all(isinstance(a, dict) for a in block.document()["accessors"])


def test_a_dense_block_encoded_by_the_c_module_is_the_same_document():
    """dense_block with ``encode`` (the C module's bounds_json, as the glTF replay passes it):
    the same GLB bytes as the block encoded here, from arrays as from lists."""
    from gltfbake.skin import kernel

    encode = getattr(kernel.NATIVE, "bounds_json", None)
    if encode is None:
        pytest.skip("the optional C module (gltfbake/skin/_interleave.c) is not built here")
    rows = (np.random.default_rng(4).standard_normal((6, 5, 3)) * [1e-6, 1.0, 3e17]).astype(np.float32)
    lo, hi = rows.min(axis=1), rows.max(axis=1)
    here, there = GltfBuilder(), GltfBuilder()
    here.dense_block(rows, lo.tolist(), hi.tolist())
    there.dense_block(rows, lo, hi, encode=encode)
    assert here.glb_bytes() == there.glb_bytes()
