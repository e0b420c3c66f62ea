"""Draco- and meshopt-compressed inputs, made from the shared assets by the tools users
run (glTF-Transform's ``draco`` and ``meshopt``, gltfpack ``-c``/``-cc``, default settings):

1. the bake of each compressed file equals the bake of the same file decoded by glTF-Transform
   (its own Draco and meshopt decoders, tests/node/decompress.mjs): exactly, except where a
   meshopt filter ran, whose results the extension specifies only to 1 ULP;
2. it equals the bake of the uncompressed source within the quantisation the compressor
   applied, computed from its bits below, for every clip (vertices matched by their whole
   trajectories: compressors reorder and weld vertices).
"""
import json
import os

import numpy as np
import pytest

from shared import asset_file, diag, read_gltf, require_shared, write_gltf
from shared import invoke as cli
from tools import compressed, decompressed

pytest.importorskip("DracoPy", reason='DracoPy is not installed (pip install "gltfbake[draco]")')
pytest.importorskip("meshoptimizer", reason='meshoptimizer is not installed (pip install "gltfbake[meshopt]")')
from scipy.spatial import cKDTree  # noqa: E402

import gltfbake  # noqa: E402

ASSETS = ["Fox", "character", "SimpleSkin", "quad_skin"]

# Bits each compressor keeps with its default settings (their documentation): POSITION, skin
# weights, animated rotations and translations (None: left as float32).  gltfpack also resamples
# animation at 30 Hz, so the bakes below sample at 30 fps, on its keys.
BITS = {
    "draco": {"position": 14, "weights": 12, "rotation": None, "translation": None},
    "meshopt": {"position": 14, "weights": 8, "rotation": 16, "translation": 16},
    "gltfpack-c": {"position": 14, "weights": 8, "rotation": 12, "translation": 16},
    "gltfpack-cc": {"position": 14, "weights": 8, "rotation": 12, "translation": 16},
    "gltfpack-khr": {"position": 14, "weights": 8, "rotation": 12, "translation": 16},
}
FPS = 30


def glb_json(path) -> dict:
    return read_gltf(path)[0]


def source_json(path) -> dict:
    return read_gltf(path)[0]


def chain_depth(doc: dict) -> int:
    """The most joints (animated nodes) on one root-to-leaf path: how many rotation errors add up."""
    parent = {c: i for i, n in enumerate(doc.get("nodes", [])) for c in n.get("children", [])}
    depth = 0
    for i in range(len(doc.get("nodes", []))):
        d, j = 0, i
        while j is not None:
            d, j = d + 1, parent.get(j)
        depth = max(depth, d)
    return depth


def quantisation_bound(src_doc: dict, bits: dict, extent: float, d: float, influences: int) -> float:
    """How far the compressor's rounding can move a baked vertex (absolute units).

    POSITION: each component to half a step of ``extent / (2^b - 1)`` (Draco and gltfpack both
    quantise over the largest extent), moved by the skin's matrices (no joint here scales by
    more than 2).  Weights: each of ``influences`` rounded to half of 1 / (2^b - 1); as weights sum
    to one, the change is a combination of differences between joint-transformed positions, at
    most the bake's diagonal ``d`` apart.  Rotations: a component of a signed b-bit quaternion to
    half of 1 / (2^(b-1) - 1), a rotation error of at most 4 times that, per joint on the chain,
    each moving the vertex by at most ``d``; translations likewise (per component, a lever of 1).
    """
    b = bits["position"]
    out = 2 * np.sqrt(3) / 2 * extent / (2**b - 1)
    out += influences * 0.5 / (2 ** bits["weights"] - 1) * d
    depth = chain_depth(src_doc)
    if bits["rotation"]:
        out += depth * 4 * 0.5 / (2 ** (bits["rotation"] - 1) - 1) * d
    if bits["translation"]:
        out += depth * np.sqrt(3) * 0.5 / (2 ** (bits["translation"] - 1) - 1) * d
    return float(out)


def bake(path, clip, tmp, name):
    out = os.path.join(tmp, f"{name}.npz")
    r = cli("bake", path, "-o", out, "-a", clip, "--fps", FPS)
    assert r.returncode == 0, r.stderr
    with np.load(out) as f:
        man = json.loads(f["manifest"].item())
        return {k: f[f"{k}/positions"].astype(np.float64) for k in man["primitives"]}, man


def clips(path) -> list:
    return [str(i) for i in range(len(source_json(path).get("animations", [])))] or ["none"]


@pytest.mark.parametrize("variant", list(BITS))
@pytest.mark.parametrize("asset", ASSETS)
def test_compressed_bake_equals_glTF_Transform_decoding(tmp_path, asset, variant):
    src = asset_file(asset)
    comp = compressed(src, variant)
    plain = decompressed(comp, str(tmp_path / "plain.glb"))
    doc = glb_json(comp)
    filtered = any((ext or {}).get("filter", "NONE") != "NONE" for bv in doc.get("bufferViews", [])
                   for name, ext in (bv.get("extensions") or {}).items() if name.endswith("meshopt_compression"))
    for clip in clips(src):
        mine, man = bake(comp, clip, tmp_path, "comp")
        theirs, _ = bake(plain, clip, tmp_path, "plain")
        assert sorted(mine) == sorted(theirs)
        for key, p in mine.items():
            expected = {"draco": "KHR_draco_mesh_compression", "gltfpack-khr": "KHR_meshopt_compression"}.get(
                variant, "EXT_meshopt_compression")
            assert expected in man["primitives"][key].get("compression", ""), man["primitives"][key]
            if filtered:  # 1 ULP of a 16-bit quaternion (1/32767) per joint on the chain, at most d away
                tol = chain_depth(doc) * 4 / 32767 * diag(theirs[key])
                assert np.abs(p - theirs[key]).max() <= tol, (clip, key)
            else:
                np.testing.assert_array_equal(p, theirs[key], err_msg=f"clip {clip}, {key}")


@pytest.mark.parametrize("variant", list(BITS))
@pytest.mark.parametrize("asset", ASSETS)
def test_compressed_bake_equals_the_source_within_the_quantisation(tmp_path, asset, variant):
    src = asset_file(asset)
    comp = compressed(src, variant)
    src_doc = source_json(src)
    src_asset = gltfbake.load(src)
    for clip in clips(src):
        ref, man = bake(src, clip, tmp_path, "src")
        got, _ = bake(comp, clip, tmp_path, "comp")
        # every source primitive's trajectories, together (compressors may merge primitives)
        s_all = np.concatenate([p.transpose(1, 0, 2).reshape(p.shape[1], -1) for p in ref.values()])
        d = diag(np.concatenate([p.reshape(-1, 3) for p in ref.values()]))
        extent = max(float(np.ptp(src_asset.geometry(i["mesh"], i["primitive"]).positions, axis=0).max())
                     for i in man["primitives"].values())
        influences = max(i["influences"] for i in man["primitives"].values()) or 1
        bound = quantisation_bound(src_doc, BITS[variant], extent, d, influences)
        tree = cKDTree(s_all)
        for key, p in got.items():
            _, idx = tree.query(p.transpose(1, 0, 2).reshape(p.shape[1], -1))
            err = np.linalg.norm(p - s_all[idx].reshape(len(idx), p.shape[0], 3).transpose(1, 0, 2), axis=-1).max()
            assert err <= bound, (clip, key, err / d, bound / d)
        assert len(got) >= 1


def test_corrupt_compressed_streams_are_one_line_naming_the_element(tmp_path):
    require_shared()
    for variant, pointer in (("meshopt", "/bufferViews/"), ("draco", "/extensions/KHR_draco_mesh_compression")):
        comp = compressed(asset_file("Fox"), variant)
        doc, binary = read_gltf(comp)
        data = bytearray(binary)
        if variant == "meshopt":
            ext = next(bv["extensions"]["EXT_meshopt_compression"] for bv in doc["bufferViews"]
                       if "extensions" in bv and bv["extensions"]["EXT_meshopt_compression"]["mode"] == "ATTRIBUTES")
        else:
            ext = doc["bufferViews"][doc["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]
                                     ["bufferView"]]
        start = ext.get("byteOffset", 0)
        data[start:start + ext["byteLength"]] = bytes([0xA5]) * ext["byteLength"]
        bad = tmp_path / f"bad_{variant}.glb"
        write_gltf(bad, doc, bytes(data))
        r = cli("bake", bad, "-o", tmp_path / "out.npz", "--frames", 2)
        assert r.returncode == 1, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and pointer in r.stderr, r.stderr
        assert not (tmp_path / "out.npz").exists()


def test_fallback_buffer_is_never_read(tmp_path):
    """A meshopt fallback buffer names a file that does not exist: the bake never opens it."""
    require_shared()
    comp = compressed(asset_file("Fox"), "meshopt")
    plain_bin = tmp_path / "data.bin"
    doc, binary = read_gltf(comp)
    plain_bin.write_bytes(binary)
    doc["buffers"][0]["uri"] = "data.bin"
    fallback = [b for b in doc["buffers"] if (b.get("extensions") or {}).get("EXT_meshopt_compression")]
    assert fallback
    for b in fallback:
        b["uri"] = "no-such-file.bin"
    (tmp_path / "fox.gltf").write_text(json.dumps(doc))
    r = cli("bake", tmp_path / "fox.gltf", "-o", tmp_path / "out.npz", "--frames", 3)
    assert r.returncode == 0, r.stderr
    r = cli("bake", tmp_path / "fox.gltf", "-o", tmp_path / "out.npz", "--frames", 3, "--depfile", tmp_path / "d")
    assert "no-such-file" not in (tmp_path / "d").read_text()


def test_missing_decoder_names_the_extra(tmp_path, monkeypatch):
    import sys

    require_shared()
    from gltfbake.gltf import meshopt

    monkeypatch.setitem(sys.modules, "DracoPy", None)
    with pytest.raises(gltfbake.GltfError, match=r"gltfbake\[draco\]"):
        gltfbake.bake(gltfbake.load(compressed(asset_file("Fox"), "draco")), animation=0, times=[0.0, 0.5]).result()
    monkeypatch.setitem(sys.modules, "meshoptimizer", None)
    monkeypatch.setitem(sys.modules, "meshoptimizer._loader", None)
    meshopt._lib.cache_clear()
    try:
        with pytest.raises(gltfbake.GltfError, match=r"gltfbake\[meshopt\]"):
            gltfbake.bake(gltfbake.load(compressed(asset_file("Fox"), "meshopt")), animation=0, times=[0.0, 0.5]).result()
    finally:
        meshopt._lib.cache_clear()


def _draco_glb(path, stream: bytes) -> None:
    """One primitive whose POSITION (3 vertices declared) comes from the Draco ``stream``."""
    from gltfbake.gltf.builder import GltfBuilder

    b = GltfBuilder()
    view = b.view(stream)
    b.gltf["accessors"].append({"componentType": 5126, "count": 3, "type": "VEC3"})
    ext = {"KHR_draco_mesh_compression": {"bufferView": view, "attributes": {"POSITION": 0}}}
    b.gltf["meshes"].append({"primitives": [{"attributes": {"POSITION": 0}, "extensions": ext}]})
    b.node(root=True, mesh=0)
    b.gltf["extensionsUsed"] = b.gltf["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    b.save(path)


def test_a_draco_point_cloud_is_refused_from_its_header(tmp_path, monkeypatch):
    """Byte 7 of a Draco stream is its encoder type (0 point cloud, 1 triangular mesh): a point
    cloud is refused before it is decoded (a few hundred bytes can decode to 10^8 points)."""
    import DracoPy

    from shared import invoke

    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    cloud, mesh = DracoPy.encode(tri), DracoPy.encode(tri, faces=np.array([[0, 1, 2]]))
    assert cloud[:5] == mesh[:5] == b"DRACO" and (cloud[7], mesh[7]) == (0, 1)
    _draco_glb(tmp_path / "cloud.glb", cloud)
    _draco_glb(tmp_path / "mesh.glb", mesh)
    calls = []
    real = DracoPy.decode
    monkeypatch.setattr(DracoPy, "decode", lambda data: calls.append(len(data)) or real(data))
    r = invoke("bake", tmp_path / "cloud.glb", "-o", tmp_path / "c.npz")
    assert r.exit_code == 1 and calls == [], (r.output, calls)
    assert r.stderr.splitlines() == [f"error: {tmp_path / 'cloud.glb'}: /meshes/0/primitives/0/extensions/"
                                     "KHR_draco_mesh_compression: "
                                     "the Draco stream is a point cloud, not a triangle mesh (only triangle meshes "
                                     "are decoded)"]
    r = invoke("bake", tmp_path / "mesh.glb", "-o", tmp_path / "m.npz")
    assert r.exit_code == 0 and calls == [len(mesh)], r.output
    with np.load(tmp_path / "m.npz") as z:
        np.testing.assert_allclose(np.sort(z["node0_mesh0_prim0/positions"][0], 0), np.sort(tri, 0), atol=1e-3)
