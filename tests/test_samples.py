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
