"""``gltfbake info`` says how big things are (as glTF-Transform's ``inspect`` does): vertex and
triangle counts, keys and channels per clip, the scene's bounding box at rest and bytes by kind,
from the declarations, checked against pygltflib's and trimesh's reading and hand-computed values;
as text and as --json."""
import json
import os

import numpy as np
import pytest

from gltfbake.gltf.builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfBuilder
from shared import invoke as cli
from shared import ARM, require_shared


def _info(path):
    r = cli("info", path, "--json")
    assert r.exit_code == 0, r.stderr
    return json.loads(r.stdout)


def test_fox_sizes_match_pygltflib_and_trimesh():
    pygltflib = pytest.importorskip("pygltflib")
    trimesh = pytest.importorskip("trimesh")
    fox = os.path.join(require_shared(), "assets", "Fox", "Fox.glb")
    s = _info(fox)
    g = pygltflib.GLTF2().load(fox)
    acc = g.accessors
    for m, mesh in zip(s["meshes"], g.meshes):
        for p, prim in zip(m["primitives"], mesh.primitives):
            assert p["vertices"] == acc[prim.attributes.POSITION].count
            corners = acc[prim.indices].count if prim.indices is not None else acc[prim.attributes.POSITION].count
            assert p["triangles"] == corners // 3
        assert m["vertices"] == sum(p["vertices"] for p in m["primitives"])
    for a, anim in zip(s["animations"], g.animations):
        assert a["channel_count"] == len(anim.channels)
        assert a["keys"] == sum(acc[sm.input].count for sm in anim.samplers)
        assert a["duration"] == pytest.approx(max(acc[sm.input].max[0] for sm in anim.samplers))
    np.testing.assert_allclose([s["bounds"]["min"], s["bounds"]["max"]], trimesh.load(fox).bounds, atol=1e-4)

    def views(accessors):
        return {acc[i].bufferView for i in accessors}
    geometry = views([i for mesh in g.meshes for p in mesh.primitives
                      for i in [*p.attributes.__dict__.values(), p.indices] if isinstance(i, int)])
    animation = views([i for a in g.animations for sm in a.samplers for i in (sm.input, sm.output)]) - geometry
    images = {im.bufferView for im in g.images} - geometry - animation
    length = {i: v.byteLength for i, v in enumerate(g.bufferViews)}
    assert s["bytes"] == {"geometry": sum(length[i] for i in geometry), "animation": sum(length[i] for i in animation),
                          "images": sum(length[i] for i in images),
                          "other": sum(n for i, n in length.items() if i not in geometry | animation | images)}


def _scene(tmp_path, minmax=True):
    """Hand-sized: a quad (4 vertices, 6 uint16 indices) under a parent at x=10 scaled 2, a strip
    of 5 indices (3 triangles), points (no triangles), two channels of 3 and 2 keys, one image
    in a buffer view (10 bytes) and one beside the file (7 bytes)."""
    b = GltfBuilder()
    quad = np.array([[0, 0, 0], [1, 0, 0], [1, 2, 0], [0, 2, -1]], np.float32)
    pos = b.accessor(quad, target=ARRAY_BUFFER, minmax=minmax)
    idx = b.accessor(np.array([0, 1, 2, 0, 2, 3], np.uint16), target=ELEMENT_ARRAY_BUFFER)
    strip = b.accessor(np.array([0, 1, 2, 3, 0], np.uint16), target=ELEMENT_ARRAY_BUFFER)
    b.gltf["meshes"] += [{"primitives": [{"attributes": {"POSITION": pos}, "indices": idx},
                                         {"attributes": {"POSITION": pos}, "indices": strip, "mode": 5}]},
                         {"primitives": [{"attributes": {"POSITION": pos}, "mode": 0}]}]
    child = b.node(mesh=0)
    parent = b.node(root=True, translation=[10, 0, 0], scale=[2, 2, 2], children=[child])
    b.node(root=True, mesh=1, translation=[0, -5, 0])
    b.clip("move", [(parent, "translation", [0, 0.5, 1.5], [[10, 0, 0]] * 3, "LINEAR"),
                    (child, "scale", [0, 1], [[1, 1, 1]] * 2, "STEP")])
    b.gltf["images"] = [{"bufferView": b.view(b"0123456789"), "mimeType": "image/png"}, {"uri": "tex.png"}]
    (tmp_path / "tex.png").write_bytes(b"1234567")
    path = tmp_path / "scene.gltf"
    b.save(path)
    return path


def test_hand_computed_sizes(tmp_path):
    s = _info(_scene(tmp_path))
    quad, points = s["meshes"]
    assert [(p["vertices"], p["triangles"]) for p in quad["primitives"]] == [(4, 2), (4, 3)]
    assert (quad["vertices"], quad["triangles"]) == (8, 5)
    assert points["primitives"][0]["triangles"] is None and points["triangles"] == 0
    (clip,) = s["animations"]
    assert (clip["duration"], clip["keys"], clip["channel_count"]) == (1.5, 5, 2)
    # the quad at 10 + 2 x (0..1, 0..2, -1..0); the points at (0..1, -5..-3, -1..0)
    assert s["bounds"] == {"min": [0.0, -5.0, -2.0], "max": [12.0, 4.0, 0.0]}
    # positions 48, indices 12 + 10; times 12 + 8, values 36 + 24; images 10 + 7
    assert s["bytes"] == {"geometry": 70, "animation": 80, "images": 17, "other": 0}
    text = cli("info", tmp_path / "scene.gltf").stdout
    assert "mesh 0: 2 primitive(s), 8 vertices, 5 triangles, at node(s) [0]" in text
    assert "  primitive 1: 4 vertices, 3 triangles, mode 5, " in text
    assert "animation 0 'move': duration 1.5 s, 2 channel(s), 5 keys" in text
    assert "bounds at rest: min (0, -5, -2), max (12, 4, 0)" in text
    assert "bytes: geometry 70, animation 80, images 17, other 0" in text


def test_bounds_computed_where_min_and_max_are_not_declared(tmp_path):
    s = _info(_scene(tmp_path, minmax=False))
    assert s["bounds"] == {"min": [0.0, -5.0, -2.0], "max": [12.0, 4.0, 0.0]}


def test_counts_and_declared_bounds_need_no_vertex_data(tmp_path):
    path = _scene(tmp_path)
    doc = json.loads(path.read_text())
    del doc["animations"]  # key times are read (the clip's duration); vertex data is not
    path.write_text(json.dumps(doc))
    os.remove(tmp_path / "scene.bin")
    s = _info(path)
    assert s["meshes"][0]["triangles"] == 5
    assert s["bounds"] == {"min": [0.0, -5.0, -2.0], "max": [12.0, 4.0, 0.0]}


def test_info_text_and_json():
    r = cli("info", ARM)
    assert r.returncode == 0 and "skin 0 'arm': 3 joints" in r.stdout and "STEP" in r.stdout
    r = cli("info", ARM, "--json")
    s = json.loads(r.stdout)
    assert [a["name"] for a in s["animations"]] == ["bend", "wave"]
    ch = s["animations"][0]["channels"][0]
    assert ch == {"node": 1, "node_name": "elbow", "path": "rotation", "interpolation": "LINEAR", "keys": 3,
                  "first": 0.0, "last": 1.0, "pointer": None}
