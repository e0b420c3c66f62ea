"""One naming rule for baked primitives in every format (OBJ objects, point-cache and VAT files,
USD prims), read back from the files themselves; NPZ members keep the key.  The expected names
are written out by hand from the rule: the glTF node's and mesh's names joined by ``_``, made
letters, digits and ``_``, unique case-insensitively, else the key."""
import json
import os
import struct

import numpy as np
import pytest

from gltfbake.gltf.builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfBuilder
from shared import TETRA, TETRA_FACES, invoke, outputs, parse_obj

# (node name, mesh name) of each node; "body" has two primitives
NODES = [("Hero Body", "body"), ("hero body", "body"), (None, "prop"), ("CON", None), (None, None)]
NAMES = {"node0_mesh0_prim0": "Hero_Body_body", "node0_mesh0_prim1": "Hero_Body_body_2",
         "node1_mesh0_prim0": "hero_body_body_3",  # case-insensitively unique: one folder holds them all
         "node1_mesh0_prim1": "hero_body_body_4", "node2_mesh1_prim0": "prop", "node3_mesh2_prim0": "_CON",
         "node4_mesh3_prim0": "node4_mesh3_prim0"}


def named_asset(path):
    """Tetrahedra at five nodes named as in NODES, each moving 1 unit along x over 1 s."""
    b = GltfBuilder()
    meshes: dict = {}  # mesh name (or node index, unnamed) -> mesh index; mesh m sits at z = 2 m
    for i, (node, mesh) in enumerate(NODES):
        label = mesh or i
        if label not in meshes:
            prims = [{"attributes": {"POSITION": b.accessor(TETRA + [0, 2 * p, 2 * len(meshes)], target=ARRAY_BUFFER)},
                      "indices": b.accessor(TETRA_FACES.reshape(-1), target=ELEMENT_ARRAY_BUFFER, minmax=False)}
                     for p in range(2 if mesh == "body" else 1)]
            meshes[label] = b.add("meshes", {"primitives": prims, **({"name": mesh} if mesh else {})})
        n = b.node(root=True, mesh=meshes[label], **({"name": node} if node else {}))
        b.clip(f"move{i}" if i else "move", [(n, "translation", [0.0, 1.0], [[3.0 * i, 0, 0], [3.0 * i + 1, 0, 0]],
                                             "LINEAR")])
    b.save(path)
    return path


def test_every_format_names_primitives_by_one_rule(tmp_path):
    src = named_asset(tmp_path / "h.glb")
    opts = ("-a", "move", "--frames", 3)
    for fmt in ("obj", "pc2", "mdd", "vat"):
        r = invoke("bake", src, "-o", tmp_path / fmt, "--format", fmt, *opts, *(("--vat-encoding", "png16")
                                                                             if fmt == "vat" else ()))
        assert r.exit_code == 0, r.stderr
    *_, objects = parse_obj(tmp_path / "obj" / "h_0000.obj")
    assert objects == list(NAMES.values())
    text = open(tmp_path / "obj" / "h_0000.obj").read()
    assert [ln[len("# key "):] for ln in text.splitlines() if ln.startswith("# key ")] == list(NAMES)
    for fmt in ("pc2", "mdd"):
        assert sorted(outputs(tmp_path / fmt)) == sorted(f"h_{n}.{e}" for n in NAMES.values() for e in (fmt, "obj"))
        *_, rest = parse_obj(tmp_path / fmt / "h_prop.obj")
        assert rest == ["prop"]
    with open(tmp_path / "vat" / "vat.json") as fh:
        entries = json.load(fh)["primitives"]
    assert {e["key"]: e["name"] for e in entries} == NAMES
    assert {e["key"]: e["position_texture"] for e in entries} == {k: f"{n}.position.png" for k, n in NAMES.items()}
    # no normal textures: the tetrahedra have no NORMAL (flat shading)
    assert sorted(outputs(tmp_path / "vat")) == sorted(["mesh.glb", "vat.json", *(f"{n}.position.png" for n in
                                                                                NAMES.values())])
    # NPZ is keyed data: its members keep the key
    assert invoke("bake", src, "-o", tmp_path / "h.npz", *opts).exit_code == 0
    with np.load(tmp_path / "h.npz") as d:
        assert sorted(k.split("/")[0] for k in d.files if k.endswith("/positions")) == sorted(NAMES)


def test_usd_prims_follow_the_same_rule_with_the_key_kept(tmp_path):
    pytest.importorskip("pxr", reason='usd-core is not installed (pip install "gltfbake[usd]")')
    from pxr import Usd, UsdGeom

    src = named_asset(tmp_path / "h.glb")
    assert invoke("bake", src, "-o", tmp_path / "h.usda", "-a", "move", "--frames", 3).exit_code == 0
    stage = Usd.Stage.Open(str(tmp_path / "h.usda"))
    got = {p.GetCustomDataByKey("gltfbake:key"): p.GetName() for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)}
    assert got == NAMES


def test_point_cache_file_holds_the_primitive_it_is_named_after(tmp_path):
    """The PC2 named after mesh "prop" holds the prop's tetrahedron (the second mesh, at z = 2),
    moved by its own clip channel (node 2: x from 6 to 7)."""
    src = named_asset(tmp_path / "h.glb")
    assert invoke("bake", src, "-o", tmp_path / "pc", "--format", "pc2", "-a", "move2", "--times", "0,1").exit_code == 0
    data = open(tmp_path / "pc" / "h_prop.pc2", "rb").read()
    assert struct.unpack_from("<i", data, 16)[0] == 4
    body = np.frombuffer(data, "<f4", offset=32).reshape(2, 4, 3)
    np.testing.assert_allclose(body[0], TETRA + [6, 0, 2], atol=1e-6)
    np.testing.assert_allclose(body[1], TETRA + [7, 0, 2], atol=1e-6)


def test_many_instances_of_one_name_are_named_in_linear_time():
    """Names for 100,000 primitives of one node and mesh (GPU instances) take well under a second
    (the suffix search remembers where each name got to) and are all distinct."""
    import time
    from types import SimpleNamespace

    from gltfbake.io.names import primitive_names

    prims = [SimpleNamespace(key=f"node0_mesh0_prim0_inst{i}", info=SimpleNamespace(node_name="crowd", mesh_name="man"))
             for i in range(100_000)]
    start = time.perf_counter()
    names = primitive_names(prims)
    assert time.perf_counter() - start < 5.0
    assert len(set(names.values())) == 100_000
    assert names["node0_mesh0_prim0_inst0"] == "crowd_man" and names["node0_mesh0_prim0_inst99999"] == "crowd_man_100000"


@pytest.mark.parametrize("ext", [".gltf", ".glb"])
def test_batch_refuses_two_inputs_whose_clip_files_collide(tmp_path, monkeypatch, ext):
    """a's clip "x_y" and a_x's clip "y" both make out/a_x_y.usda: refused before any bake (from
    each input's JSON, a GLB's too), naming both inputs, and nothing is written."""
    from gltfbake.samples import arm2d

    for name, clip in (("a", "x_y"), ("a_x", "y")):
        b = arm2d(segments=4)
        b.gltf["animations"][0]["name"] = clip
        b.save(tmp_path / f"{name}{ext}")
    monkeypatch.chdir(tmp_path)
    before = sorted(os.listdir(tmp_path))
    r = invoke("batch", f"a{ext}", f"a_x{ext}", "-o", "out/{stem}.usda", "--all-animations")
    assert r.exit_code == 2, r.stderr
    assert f"a{ext} and a_x{ext} would both write out/a_x_y.usda" in r.stderr and len(r.stderr.splitlines()) == 1
    assert sorted(os.listdir(tmp_path)) == before
    # without --all-animations there is one file per input, and no collision
    r = invoke("batch", f"a{ext}", f"a_x{ext}", "-o", "out/{stem}.npz")
    assert r.exit_code == 0, r.stderr


def test_planned_clips_are_the_labels_the_bake_uses(tmp_path):
    """The batch's check reads only the JSON; its labels must be the bake's own (made safe and
    unique the same way), or the check would guard other names than those written."""
    import gltfbake
    from gltfbake.cli.pipeline import clip_labels, planned_clips
    from gltfbake.samples import arm2d

    b = arm2d(segments=4)
    b.gltf["animations"][0]["name"] = "Walk Cycle"
    b.gltf["animations"][1]["name"] = "walk cycle"
    for ext in (".gltf", ".glb"):
        b.save(tmp_path / f"w{ext}")
        assert planned_clips(tmp_path / f"w{ext}") == clip_labels(gltfbake.load(tmp_path / f"w{ext}")) == \
            ["Walk_Cycle", "walk_cycle_2"]
    (tmp_path / "bad.glb").write_bytes(b"glTF\x02\x00\x00\x00")
    assert planned_clips(tmp_path / "bad.glb") is None and planned_clips(tmp_path / "none.gltf") is None
