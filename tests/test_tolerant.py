"""Real files that break a glTF MUST but play in every viewer bake with a warning (``--strict``
refuses them), played as three.js plays them: key times that do not strictly increase, and
Draco streams that decode to more vertices than their accessors declare."""
import warnings

import numpy as np
import pytest

import gltfbake
from gltfbake.gltf.builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfBuilder
from shared import invoke as cli
from tools import three_bake

TRIANGLE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
TIMES = np.round(np.arange(0.0, 1.3, 0.05), 6)  # every key time, between them, and past the end


def _rotations(n):
    angles = np.linspace(0.0, 2.5, n)  # about z, under 180 degrees apart
    return np.stack([np.zeros(n), np.zeros(n), np.sin(angles / 2), np.cos(angles / 2)], axis=1)


def _animated_triangle(path, times, interpolation="LINEAR"):
    """One triangle on a node whose translation and rotation share ``times`` (as stored)."""
    b = GltfBuilder()
    pos = b.accessor(TRIANGLE, target=ARRAY_BUFFER)
    b.gltf["meshes"].append({"primitives": [{"attributes": {"POSITION": pos}}]})
    node = b.node(root=True, mesh=0)
    n = len(times)
    moves = np.stack([np.arange(n) ** 2, np.arange(n) % 2, np.zeros(n)], axis=1) * 1.0
    b.clip("unordered", [(node, "translation", times, moves, interpolation),
                         (node, "rotation", times, _rotations(n), interpolation)])
    b.save(path)
    return path


def _bake(path, times):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = gltfbake.bake(gltfbake.load(path), animation=0, times=times, normals=False).result()
    return result, [str(w.message) for w in caught if issubclass(w.category, gltfbake.GltfWarning)]


@pytest.mark.parametrize("times", [
    [0.0, 0.25, 0.5, 0.5, 1.0],  # two keys at 0.5: the later holds from 0.5 on
    [0.0, 0.5, 0.5, 0.5, 1.0, 1.0],  # three equal, and the last two equal (the end)
    [0.0, 0.0, 0.4, 1.0],  # equal at the start
    [0.0, 0.6, 0.4, 1.0],  # back in time: the first interval holding t, in file order
    [0.0, 1.0, 0.2, 0.8, 1.2],
])
@pytest.mark.parametrize("interpolation", ["LINEAR", "STEP"])
def test_key_times_that_do_not_increase_play_as_in_threejs(tmp_path, times, interpolation):
    src = _animated_triangle(tmp_path / "keys.glb", times, interpolation)
    result, warned = _bake(src, TIMES)
    assert len(warned) == 1 and "do not strictly increase" in warned[0] and "/animations/0" in warned[0]
    assert ("decreasing" in warned[0]) == bool(np.any(np.diff(times) < 0))
    played = three_bake(src, tmp_path / "three", TIMES)
    (ours,), (theirs,) = result.primitives.values(), played.values()
    np.testing.assert_allclose(ours.positions, theirs, atol=2e-6)


def test_unordered_keys_warn_and_strict_refuses(tmp_path):
    src = _animated_triangle(tmp_path / "keys.glb", [0.0, 0.5, 0.5, 1.0])
    r = cli("bake", src, "-o", tmp_path / "a.npz")
    assert r.exit_code == 0, r.stderr
    assert f"warning: {src}: /animations/0: 2 sampler(s) have key times that do not strictly increase" in r.stderr
    r = cli("bake", src, "-o", tmp_path / "b.npz", "--strict")
    assert r.exit_code == 1 and not (tmp_path / "b.npz").exists()
    assert r.stderr.startswith(f"error: {src}: /animations/0: ")
    r = cli("info", src)
    assert r.exit_code == 0 and "animation 0 'unordered': duration 1 s" in r.stdout


def test_decreasing_key_times_report_the_first_offending_key(tmp_path):
    src = _animated_triangle(tmp_path / "keys.glb", [0.0, 0.75, 0.25, 1.0])
    _, warned = _bake(src, [0.0])
    assert "/animations/0/samplers/0/input key 2 at 0.25 s after 0.75 s" in warned[0]
    assert "2 sampler(s)" in warned[0]


def _draco_file(path, decoded, declared_vertices, declared_indices=None):
    """A Draco-compressed triangle fan whose POSITION accessor declares ``declared_vertices``,
    on a node that moves (the stream's own vertices are what a viewer draws)."""
    import DracoPy

    points, faces = decoded
    b = GltfBuilder()
    stream = DracoPy.encode(points, faces, quantization_bits=14, preserve_order=True)
    view = b.view(stream)
    b.gltf["accessors"] += [
        {"componentType": 5126, "count": declared_vertices, "type": "VEC3",
         "min": points.min(0).tolist(), "max": points.max(0).tolist()},
        {"componentType": 5125, "count": declared_indices or int(faces.size), "type": "SCALAR"}]
    b.gltf["meshes"].append({"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "extensions": {
        "KHR_draco_mesh_compression": {"bufferView": view, "attributes": {"POSITION": 0}}}}]})
    b.gltf["extensionsUsed"] = b.gltf["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    node = b.node(root=True, mesh=0)
    b.clip("move", [(node, "translation", [0.0, 1.0], [[0, 0, 0], [2, 1, 0]], "LINEAR")])
    b.save(path)
    return path, stream


def test_draco_decoding_more_vertices_than_declared_bakes_them_as_threejs(tmp_path):
    DracoPy = pytest.importorskip("DracoPy")
    points, faces = _fan()
    src, stream = _draco_file(tmp_path / "draco.glb", (points, faces), declared_vertices=7)
    decoded = DracoPy.decode(stream)
    stream_points = np.asarray(decoded.points, np.float32).reshape(-1, 3)
    assert len(stream_points) == 9  # more than the 7 declared, as in the Khronos Draco samples

    result, warned = _bake(src, TIMES)
    assert any("decodes to 9 vertices, accessor 0 declares 7; the decoded count is used" in w for w in warned)
    (ours,) = result.primitives.values()
    assert ours.positions.shape == (len(TIMES), 9, 3)

    # three.js draws the stream's vertices: the same geometry uncompressed, played by three.js
    b = GltfBuilder()
    pos = b.accessor(stream_points, target=ARRAY_BUFFER)
    idx = b.accessor(np.asarray(decoded.faces, np.uint32).reshape(-1), target=ELEMENT_ARRAY_BUFFER)
    b.gltf["meshes"].append({"primitives": [{"attributes": {"POSITION": pos}, "indices": idx}]})
    node = b.node(root=True, mesh=0)
    b.clip("move", [(node, "translation", [0.0, 1.0], [[0, 0, 0], [2, 1, 0]], "LINEAR")])
    b.save(tmp_path / "plain.glb")
    (theirs,) = three_bake(tmp_path / "plain.glb", tmp_path / "three", TIMES).values()
    np.testing.assert_allclose(ours.positions, theirs, atol=2e-6)

    r = cli("bake", src, "-o", tmp_path / "s.npz", "--strict")
    assert r.exit_code == 1 and not (tmp_path / "s.npz").exists()
    assert f"error: {src}: /meshes/0/primitives/0/extensions/KHR_draco_mesh_compression/attributes/POSITION: " \
           in r.stderr


def _fan():
    ring = np.linspace(0, 2 * np.pi, 9)[:-1]
    points = np.concatenate([[[0, 0, 0]], np.stack([np.cos(ring), np.sin(ring), np.zeros(8)], 1)]).astype(np.float32)
    return points, np.array([[0, 1 + i, 1 + (i + 1) % 8] for i in range(8)], np.uint32)


def test_draco_decoding_more_indices_than_declared_bakes_every_triangle(tmp_path):
    pytest.importorskip("DracoPy")
    points, faces = _fan()
    src, _ = _draco_file(tmp_path / "draco.glb", (points, faces), declared_vertices=9, declared_indices=21)
    result, warned = _bake(src, [0.0])
    assert warned == [f"{src}: /meshes/0/primitives/0/extensions/KHR_draco_mesh_compression: the Draco stream "
                      "decodes to 24 indices, accessor 1 declares 21; the decoded count is used (as three.js does)"]
    (ours,) = result.primitives.values()
    assert ours.indices.shape == (8, 3)


def test_draco_decoding_fewer_vertices_than_declared_is_an_error(tmp_path):
    pytest.importorskip("DracoPy")
    points = TRIANGLE
    src, _ = _draco_file(tmp_path / "short.glb", (points, np.array([[0, 1, 2]], np.uint32)), declared_vertices=5)
    r = cli("bake", src, "-o", tmp_path / "s.npz")
    assert r.exit_code == 1 and "Draco decoded 3 x 3 values, accessor 0 declares 5 x 3" in r.stderr
