"""The bundled samples, read by another reader (trimesh): every triangle is wound
counter-clockwise as seen from the side its normals point to (glTF's front face), so viewers that
cull back faces show the outside."""
import os

import numpy as np
import pytest

from shared import REPO

SAMPLES = [f for f in sorted(os.listdir(os.path.join(REPO, "samples"))) if f.endswith((".glb", ".gltf"))]


@pytest.mark.parametrize("name", SAMPLES)
def test_triangles_face_the_way_their_normals_point(name):
    import trimesh

    scene = trimesh.load(os.path.join(REPO, "samples", name), force="scene", process=False)
    assert scene.geometry
    for mesh in scene.geometry.values():
        normals = mesh.vertex_normals  # NORMAL as stored in the file
        tri = mesh.vertices[mesh.faces]
        face = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        facing = np.einsum("ij,ij->i", face, normals[mesh.faces].sum(axis=1))
        assert np.all(facing > 0), f"{name}: {int(np.sum(facing <= 0))} of {len(facing)} triangles are wound inside out"


def test_many_primitives_sample_is_what_it_says(tmp_path):
    """The benchmark's many-primitive character, read by trimesh and the glTF-Validator: the
    primitives asked for, vertex counts within the range (a grid rounds up by less than a row),
    one skin shared by every mesh node, weights that sum to 1."""
    import trimesh

    from gltfbake.samples import many_primitives
    from tools import validate

    b = many_primitives(primitives=12, joints=10, vertices=(50, 400), duration=2.0)
    path = tmp_path / "many.glb"
    b.save(str(path))
    scene = trimesh.load(str(path), force="scene", process=False)
    counts = [len(m.vertices) for m in scene.geometry.values()]
    assert len(counts) == 12
    assert all(50 <= c < 400 + 21 for c in counts), counts  # 21: sqrt(400) + 1, a row of the largest grid
    gltf = b.gltf
    assert len(gltf["skins"]) == 1 and len(gltf["skins"][0]["joints"]) == 10
    assert {n.get("skin") for n in gltf["nodes"] if "mesh" in n} == {0}
    assert sum(len(m["primitives"]) for m in gltf["meshes"]) == 12
    weights = [np.frombuffer(bytes(b.binary), np.float32, a["count"] * 4,
                             gltf["bufferViews"][a["bufferView"]]["byteOffset"]).reshape(-1, 4)
               for m in gltf["meshes"] for p in m["primitives"] for a in [gltf["accessors"][p["attributes"]["WEIGHTS_0"]]]]
    assert all(np.allclose(w.sum(1), 1.0, atol=1e-6) for w in weights)
    report = validate(path)[0]
    assert not [i for i in report["issues"]["messages"] if i["severity"] == 0], report
