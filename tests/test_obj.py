"""OBJ sequences: one file per frame that trimesh loads with the bake's vertices and faces, UVs,
materials (names made safe and unique) and vertex colours, faces that point only at lines that
exist, and flat-shaded primitives with one normal per face (NPZ face_normals and OBJ vn)."""
import json

import numpy as np
import pytest

import gltfbake
from gltfbake import Bake
from gltfbake.formats import write
from gltfbake.gltf.builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfBuilder
from shared import ARM, TETRA, TETRA_FACES, TIMES, asset_file, outputs, parse_obj, shared_dir, tetra_asset
from shared import invoke as cli


def test_obj_sequence_loads_in_trimesh(tmp_path):
    import trimesh

    job = Bake(gltfbake.load(ARM), animation="bend", times=TIMES)
    ref = job.result()
    (key,) = ref.primitives
    info = write(job, tmp_path / "obj", format="obj", frame_start=1)
    names = sorted(outputs(tmp_path / "obj"))
    assert names == [f"arm2d_{k:04d}.obj" for k in range(1, len(TIMES) + 1)]
    assert len(info.files) == len(TIMES) and info.accessors is None
    for k, name in enumerate(names):
        mesh = trimesh.load(str(tmp_path / "obj" / name), process=False, maintain_order=True)
        np.testing.assert_allclose(mesh.vertices, ref[key].positions[k], rtol=1e-7, atol=1e-7)
        np.testing.assert_array_equal(mesh.faces, ref[key].indices)


@pytest.mark.skipif(not shared_dir(), reason="../shared is not beside this clone")
def test_obj_carries_uvs_and_materials(tmp_path):
    import trimesh

    job = Bake(gltfbake.load(asset_file("character")), animation="walk", times=[0.0, 0.2])
    write(job, tmp_path / "c", format="obj")
    files = sorted(outputs(tmp_path / "c"))
    assert "character.mtl" in files and any(f.endswith(".png") for f in files)
    mtl = open(tmp_path / "c" / "character.mtl").read()
    assert "map_Kd character_texture0.png" in mtl
    text = open(tmp_path / "c" / "character_0000.obj").read()
    assert text.count("\no ") + text.startswith("o ") == 6 and "\nvt " in text and "usemtl colormap" in text  # the glTF material's name
    scene = trimesh.load(str(tmp_path / "c" / "character_0001.obj"), process=False, group_material=False,
                         split_object=True)
    assert len(scene.geometry) == 6


def test_obj_faces_index_only_lines_that_exist(tmp_path):
    """Textured and untextured primitives in one OBJ: each face points at its own vt lines."""
    b = GltfBuilder()
    for i, with_uv in enumerate((False, True, False, True)):
        pos = TETRA + [2.0 * i, 0, 0]
        attrs = {"POSITION": b.accessor(pos.astype(np.float32), target=ARRAY_BUFFER)}
        if with_uv:
            attrs["TEXCOORD_0"] = b.accessor(pos[:, :2].astype(np.float32), target=ARRAY_BUFFER, minmax=False)
        prim = {"attributes": attrs, "indices": b.accessor(TETRA_FACES.reshape(-1), target=ELEMENT_ARRAY_BUFFER,
                                                            minmax=False)}
        b.node(root=True, mesh=b.add("meshes", {"primitives": [prim]}))
    b.save(tmp_path / "mix.glb")
    assert cli("bake", tmp_path / "mix.glb", "-o", tmp_path / "o", "--format", "obj").returncode == 0
    v, vt, vn, faces, objects = parse_obj(tmp_path / "o" / "mix_0000.obj")
    assert len(objects) == 4 and len(vt) == 8 and len(v) == 16
    assert faces[:, :, 0].max() <= len(v) and faces[:, :, 1].max() <= len(vt) and faces[:, :, 2].max() <= len(vn)
    # the untextured objects' faces carry no vt at all (v//vn), the textured ones their own
    assert np.all(faces[0:4, :, 1] == 0) and np.all(faces[4:8, :, 1] > 0)
    import trimesh

    scene = trimesh.load(tmp_path / "o" / "mix_0000.obj", process=False, split_object=True, group_material=False,
                         force="scene")
    assert sum(len(g.faces) for g in scene.geometry.values()) == 16  # another reader takes every face


def test_obj_vertex_colours_and_material_names(tmp_path):
    import trimesh

    src = tetra_asset(tmp_path / "c.glb", colours=True)
    assert cli("bake", src, "-o", tmp_path / "o", "--format", "obj", "-a", "none").returncode == 0
    mesh = trimesh.load(tmp_path / "o" / "c_0000.obj", process=False, maintain_order=True)
    rgba = np.linspace(0, 1, 16).reshape(4, 4)
    np.testing.assert_allclose(mesh.visual.vertex_colors[:, :3] / 255.0, rgba[:, :3], atol=1 / 255 + 1e-6)
    b = GltfBuilder()
    for i, name in enumerate(["Skin Tone", "skin tone", "../x", None]):
        b.gltf.setdefault("materials", []).append({"name": name} if name else {})
        prim = {"attributes": {"POSITION": b.accessor(TETRA + [i, 0, 0], target=ARRAY_BUFFER)}, "material": i}
        b.node(root=True, mesh=b.add("meshes", {"primitives": [prim]}))
    b.save(tmp_path / "m.glb")
    assert cli("bake", tmp_path / "m.glb", "-o", tmp_path / "m", "--format", "obj").returncode == 0
    mtl = open(tmp_path / "m" / "m.mtl").read()
    assert [ln.split()[1] for ln in mtl.splitlines() if ln.startswith("newmtl")] == \
        ["Skin_Tone", "skin_tone_2", "_x", "material3"]


def test_flat_normals_are_per_face_in_npz_and_obj(tmp_path):
    src = tetra_asset(tmp_path / "t.glb")
    assert cli("bake", src, "-o", tmp_path / "t.npz", "--frames", 4).returncode == 0
    with np.load(tmp_path / "t.npz") as d:
        key = "node0_mesh0_prim0"
        assert f"{key}/normals" not in d.files
        pos, fn = d[f"{key}/positions"], d[f"{key}/face_normals"]
        man = json.loads(d["manifest"].item())
    assert fn.shape == (4, 4, 3) and man["primitives"][key]["normals"].startswith("flat")
    tri = pos[:, TETRA_FACES.astype(int)]
    cross = np.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0])
    np.testing.assert_allclose(fn, cross / np.linalg.norm(cross, axis=-1, keepdims=True), atol=1e-6)
    centre = pos.mean(axis=1, keepdims=True)
    assert np.all(np.einsum("fti,fti->ft", fn, tri.mean(axis=2) - centre) > 0)  # outward
    r = cli("bake", src, "-o", tmp_path / "o", "--format", "obj", "--frames", 4)
    assert r.returncode == 0, r.stderr
    v, _, vn, faces, _ = parse_obj(tmp_path / "o" / "t_0002.obj")
    assert len(v) == 4 and len(vn) == 4  # one vn per face
    for k, corners in enumerate(faces):
        a, b_, c = (np.array(v[i - 1]) for i, _, _ in corners)
        expect = np.cross(b_ - a, c - a)
        for _, _, n in corners:
            got = np.array(vn[n - 1])
            angle = np.degrees(np.arccos(np.clip(got @ expect / np.linalg.norm(expect), -1, 1)))
            assert angle < 0.01, (k, angle)
