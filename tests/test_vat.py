"""Vertex animation textures: the textures read by an independent decoder (OpenCV's
own OpenEXR 2 and libpng, BGR order and all) and by gltfbake.inspect.vat.decode give the NPZ bake within
each encoding's bound at every frame and vertex; mesh.glb is valid and its TEXCOORD_1 (read by
pygltflib) addresses each vertex's texel."""
import json
import os

import numpy as np
import pytest

from shared import ARM_GLB, TWIST, asset_file, full_disk, outputs, shared_dir, signal_when
from shared import run_capped as capped
from shared import invoke as cli
from tools import validate

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")  # before cv2 is imported: its EXR reader is opt-in
cv2 = pytest.importorskip("cv2", reason="opencv-python-headless (the independent image reader) is not installed")
pytest.importorskip("OpenEXR", reason='OpenEXR is not installed (pip install "gltfbake[vat]")')
import pygltflib  # noqa: E402

import gltfbake.inspect.vat  # noqa: E402


def sources():
    out = [("arm", ARM_GLB, ("-a", "wave", "--fps", 12)), ("twist", TWIST, ("--fps", 10))]
    if shared_dir():
        out += [("fox", asset_file("Fox"), ("-a", "Run", "--fps", 15)),
                ("character", asset_file("character"), ("-a", "walk", "--frames", 9)),
                ("morph", asset_file("AnimatedMorphCube"), ("--frames", 7))]
    return out


def read_independently(path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img is not None, f"OpenCV cannot read {path}"
    return img[..., ::-1].astype(np.float64)  # OpenCV's channel order is BGR


def gltf_accessor(g: pygltflib.GLTF2, index: int) -> np.ndarray:
    acc = g.accessors[index]
    view = g.bufferViews[acc.bufferView]
    width = {"VEC2": 2, "VEC3": 3}[acc.type]
    data = g.binary_blob()[view.byteOffset + (acc.byteOffset or 0):][: acc.count * width * 4]
    return np.frombuffer(data, np.float32).reshape(acc.count, width)


def bound(encoding, p, entry):
    """The per-component bound each encoding promises (vat.py's docstring), with float32 slack."""
    slack = np.abs(p) * 2.0**-23
    if encoding == "float32":
        return np.zeros_like(p)
    if encoding == "float16":
        return np.abs(p) * 2.0**-11 + 2.0**-25
    return np.asarray(entry["bounds"]["size"]) / 131070.0 + slack + 1e-12


@pytest.mark.parametrize("name,src,opts", sources(), ids=[s[0] for s in sources()])
@pytest.mark.parametrize("encoding", ["float16", "float32", "png16"])
def test_textures_give_the_npz_within_the_encoding_bound(tmp_path, name, src, opts, encoding):
    out = tmp_path / "vat"
    r = cli("bake", src, "-o", out, "--format", "vat", "--vat-encoding", encoding, *opts)
    assert r.returncode == 0, r.stderr
    assert cli("bake", src, "-o", tmp_path / "ref.npz", *opts).returncode == 0
    meta = json.loads((out / "vat.json").read_text())
    assert meta["encoding"] == encoding and meta["frames"] == len(meta["times"])
    decoded = gltfbake.inspect.vat.decode(out)
    with np.load(tmp_path / "ref.npz") as d:
        np.testing.assert_array_equal(decoded["times"], d["times"])
        keys = [k[: -len("/positions")] for k in d.files if k.endswith("/positions")]
        assert sorted(e["key"] for e in meta["primitives"]) == sorted(keys)
        for e in meta["primitives"]:
            key, w, rows = e["key"], e["width"], e["rows_per_frame"]
            p = d[f"{key}/positions"].astype(np.float64)
            f, v, _ = p.shape
            assert (e["height"], w) == (f * rows, w) and w * rows >= v
            image = read_independently(out / e["position_texture"])
            assert image.shape == (f * rows, w, 3)
            vid = np.arange(v)
            texels = image.reshape(f, rows * w, 3)[:, vid]  # the layout vat.json documents, by hand
            if encoding == "png16":
                texels = np.asarray(e["bounds"]["min"]) + np.asarray(e["bounds"]["size"]) * texels / 65535.0
            tol = bound(encoding, p, e)
            assert np.all(np.abs(texels - p) <= tol), float(np.abs(texels - p).max())
            assert np.all(np.abs(decoded["primitives"][key]["positions"] - p) <= tol + np.abs(p) * 2.0**-23)
            if encoding == "png16":  # as a vector, within diagonal / 65535 (the bound)
                err = np.linalg.norm(texels - p, axis=-1).max()
                assert err <= np.linalg.norm(e["bounds"]["size"]) / 65535.0
            if f"{key}/normals" in d.files:
                n = d[f"{key}/normals"].astype(np.float64)
                nimg = read_independently(out / e["normal_texture"]).reshape(f, rows * w, 3)[:, vid]
                assert np.abs(nimg * 2 / 65535 - 1 - n).max() <= 1 / 65535 + 1e-7
                assert np.abs(decoded["primitives"][key]["normals"] - n).max() <= 1 / 65535 + 1e-6
                assert 0 <= e["max_normal_error_degrees"] < 0.01
            else:
                assert e["normal_texture"] is None and decoded["primitives"][key]["normals"] is None


@pytest.mark.parametrize("name,src,opts", sources(), ids=[s[0] for s in sources()])
def test_mesh_glb_is_valid_and_its_texcoord_addresses_each_vertex_texel(tmp_path, name, src, opts):
    out = tmp_path / "vat"
    assert cli("bake", src, "-o", out, "--format", "vat", "--vat-encoding", "png16", "--vat-width", 16,
               *opts).returncode == 0
    assert cli("bake", src, "-o", tmp_path / "ref.npz", *opts).returncode == 0
    (report,) = validate(out / "mesh.glb")
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, report["issues"]["messages"][:5]
    meta = json.loads((out / "vat.json").read_text())
    g = pygltflib.GLTF2().load(str(out / "mesh.glb"))
    with np.load(tmp_path / "ref.npz") as d:
        for e in meta["primitives"]:
            prim = g.meshes[g.nodes[e["glb_node"]].mesh].primitives[0]
            uv = gltf_accessor(g, getattr(prim.attributes, e["texcoord"].replace("TEXCOORD", "TEXCOORD")))
            w, h, rows = e["width"], e["height"], e["rows_per_frame"]
            assert w == 16 and (e["vertices"] <= 16 or rows > 1)  # the narrow width wraps rows
            x, y = np.floor(uv[:, 0] * w).astype(int), np.floor(uv[:, 1] * h).astype(int)
            # texel centres, not edges: a shader's nearest fetch cannot slip to a neighbour
            np.testing.assert_allclose(uv[:, 0] * w - x, 0.5, atol=1e-3)
            image = read_independently(out / e["position_texture"])
            p = d[f"{e['key']}/positions"].astype(np.float64)
            lo, size = np.asarray(e["bounds"]["min"]), np.asarray(e["bounds"]["size"])
            for f in range(len(p)):  # frame f: the same texel, f * rows_per_frame rows down
                got = lo + size * image[y + f * rows, x] / 65535.0
                assert np.abs(got - p[f]).max() <= size.max() / 131070 + 1e-5
            base = gltf_accessor(g, prim.attributes.POSITION)
            np.testing.assert_array_equal(base, d[f"{e['key']}/positions"][0])


def test_same_bake_gives_the_same_vat_bytes(tmp_path):
    for k in (1, 2):
        for enc in ("float16", "png16"):
            assert cli("bake", TWIST, "-o", tmp_path / f"{enc}{k}", "--format", "vat", "--vat-encoding", enc,
                       "--fps", 5).returncode == 0
    for enc in ("float16", "png16"):
        names = sorted(outputs(tmp_path / f"{enc}1"))
        assert names == sorted(outputs(tmp_path / f"{enc}2"))
        for n in names:
            assert (tmp_path / f"{enc}1" / n).read_bytes() == (tmp_path / f"{enc}2" / n).read_bytes(), n


def test_all_animations_write_a_vat_per_clip(tmp_path):
    out = tmp_path / "vat"
    r = cli("bake", ARM_GLB, "-o", out, "--format", "vat", "--all-animations", "--fps", 6, "--vat-encoding", "png16")
    assert r.returncode == 0, r.stderr
    clips = sorted(outputs(out))
    assert len(clips) >= 2
    for c in clips:
        assert (out / c / "vat.json").is_file() and (out / c / "mesh.glb").is_file()
        assert gltfbake.inspect.vat.decode(out / c)["times"].size >= 2


def test_float16_out_of_range_is_a_usage_error(tmp_path):
    from gltfbake.gltf.builder import ARRAY_BUFFER, GltfBuilder

    b = GltfBuilder()
    pts = np.array([[1e5, 0, 0], [1e5 + 1, 0, 0], [1e5, 1, 0]], np.float32)
    b.gltf["meshes"].append({"primitives": [{"attributes": {"POSITION": b.accessor(pts, target=ARRAY_BUFFER)}}]})
    b.node(root=True, mesh=0)
    b.save(tmp_path / "far.glb")
    r = cli("bake", tmp_path / "far.glb", "-o", tmp_path / "vat", "--format", "vat", "--vat-encoding", "float16")
    assert r.returncode == 2 and "float16" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "vat").exists()
    assert cli("bake", tmp_path / "far.glb", "-o", tmp_path / "vat", "--format", "vat",
               "--vat-encoding", "float32").returncode == 0


def test_without_openexr_the_error_names_the_extra(tmp_path, monkeypatch):
    import sys

    from gltfbake.errors import UsageError
    from gltfbake.engine.options import WriteOptions
    from gltfbake.cli.pipeline import bake_file

    monkeypatch.setitem(sys.modules, "OpenEXR", None)
    with pytest.raises(UsageError, match=r"gltfbake\[vat\]"):
        bake_file(TWIST, tmp_path / "vat", write=WriteOptions(format="vat", vat_encoding="float16"))
    assert not (tmp_path / "vat").exists()
    bake_file(TWIST, tmp_path / "vat", write=WriteOptions(format="vat"))  # the default, png16, needs none
    assert json.loads((tmp_path / "vat" / "vat.json").read_text())["encoding"] == "png16"
    assert (tmp_path / "vat" / "vat.json").is_file()


@pytest.mark.parametrize("name,src,opts", [s for s in sources() if s[0] in ("twist", "fox", "character")],
                         ids=[s[0] for s in sources() if s[0] in ("twist", "fox", "character")])
@pytest.mark.parametrize("encoding", ["float16", "float32"])
def test_three_js_vertex_shader_plays_the_npz(tmp_path, name, src, opts, encoding):
    """examples/vat in headless Chromium: three.js's EXRLoader reads the texture and the page's
    vertex shader fetches every vertex at every frame (read back from a float render target)."""
    from shared import REPO
    from tools import NODE_DIR, _npm_ci, browser_result

    _npm_ci(NODE_DIR, "three")
    out = tmp_path / "vat"
    assert cli("bake", src, "-o", out, "--format", "vat", "--vat-encoding", encoding, "--vat-width", 512,
               *opts).returncode == 0
    assert cli("bake", src, "-o", tmp_path / "ref.npz", *opts).returncode == 0
    got = browser_result("/examples/vat/index.html?vat=/data/&readback=1",
                         {"/examples/vat/": os.path.join(REPO, "examples", "vat"), "/data/": str(out),
                          "/three/": os.path.join(NODE_DIR, "node_modules", "three")})
    assert "error" not in got, got.get("error")
    meta = json.loads((out / "vat.json").read_text())
    with np.load(tmp_path / "ref.npz") as d:
        for e in meta["primitives"]:
            p = d[f"{e['key']}/positions"].astype(np.float64)
            shader = np.asarray(got[e["key"]], np.float64).reshape(p.shape)
            assert np.all(np.abs(shader - p) <= bound(encoding, p, e) + np.abs(p) * 2.0**-23), \
                float(np.abs(shader - p).max())


def test_a_full_disk_is_one_line_exit_3_and_leaves_nothing(tmp_path):
    with full_disk(tmp_path / "full") as full:
        for enc in ("float16", "float32", "png16"):
            out = full / f"v_{enc}"
            r = cli("bake", ARM_GLB, "-o", out, "--format", "vat", "--vat-encoding", enc, "--fps", 240)
            assert r.returncode == 3, r.stderr
            assert r.stderr.strip() == f"error: cannot write {out}: No space left on device"
            assert os.listdir(full) == []


def test_sigterm_halfway_and_a_second_run_into_the_same_folder(tmp_path):
    import signal

    from gltfbake.samples import scalable_rig

    rig = tmp_path / "rig.glb"
    scalable_rig(vertices=30_000, joints=16, duration=20.0).save(rig)
    out = tmp_path / "vat"

    def old_output():
        assert cli("bake", ARM_GLB, "-o", out, "--format", "vat", "--fps", 5, "--vat-encoding", "float16").returncode == 0

    def underway(err):  # its temporary folder exists beside the output: the bake has begun, nothing is in place
        return any(n.startswith(".gltfbake-") for n in os.listdir(tmp_path))

    old_output()
    before = {n: (out / n).read_bytes() for n in outputs(out)}
    # a real process (signal_when): SIGTERM is delivered to it; a run that finishes first is retried
    code, err = signal_when(["bake", rig, "-o", out, "--format", "vat"], underway, signal.SIGTERM, again=old_output)
    assert code == 143 and err.splitlines()[-1].startswith("error: interrupted"), err
    assert {n: (out / n).read_bytes() for n in outputs(out)} == before  # the old output, untouched
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".gltfbake-")]
    # a second run replaces the folder whole: nothing of the first (its EXR) remains
    assert cli("bake", ARM_GLB, "-o", out, "--format", "vat", "--fps", 5, "--vat-encoding", "png16").returncode == 0
    assert sorted(outputs(out)) == ["arm_mesh_arm.normal.png", "arm_mesh_arm.position.png", "mesh.glb", "vat.json"]


def test_textures_count_in_the_output_limit_before_the_bake(tmp_path):
    """The arm's 93 vertices at --vat-width 16384: a row of 16,384 texels a frame.  20,000 frames
    are 2 x 20,000 x 16,384 x 3 x 2 bytes = 3.9 GB of textures uncompressed for a 45 MB bake:
    refused at once with --max-output-gb 1, in a 600 MB address space.  2,000 frames (393 MB of
    png16 textures uncompressed, 0.37 GiB) are refused within 0.3 and written within 0.4, in
    the same 600 MB: the PNG rows are encoded and deflated a chunk at a time, never held whole."""
    from shared import ARM

    r = capped(["bake", ARM, "-o", tmp_path / "v", "--format", "vat", "--vat-width", 16384, "--frames", 20000,
                "--max-output-gb", 1], 600, timeout=60)
    assert r.returncode == 2 and "--max-output-gb" in r.stderr and len(r.stderr.splitlines()) == 1, r.stderr
    args = ["bake", ARM, "-o", tmp_path / "v", "--format", "vat", "--vat-width", 16384, "--frames", 2000,
            "--vat-encoding", "png16", "-q"]
    r = capped(args + ["--max-output-gb", 0.3], 600, timeout=60)
    assert r.returncode == 2 and "VAT textures" in r.stderr, r.stderr
    assert not (tmp_path / "v").exists()
    r = capped(args + ["--max-output-gb", 0.4], 600)
    assert r.returncode == 0, r.stderr
    with open(tmp_path / "v" / "vat.json") as fh:
        (entry,) = json.load(fh)["primitives"]
    assert (entry["width"], entry["height"], entry["vertices"]) == (16384, 2000, 93)


@pytest.mark.parametrize("deflate", ["zlib", "isal"])
def test_png_writer_gives_the_same_bytes_however_the_rows_come_and_opencv_reads_them(tmp_path, monkeypatch, deflate):
    """io.png.PngWriter: rows handed in one block or in uneven pieces give the same file (its
    IDAT chunks cut by the stream alone; ISA-L's input cut into the same pieces), with the Up
    filter or without, with zlib's deflate or ISA-L's; OpenCV (libpng) and read_png both read
    back the pixels."""
    import io

    from gltfbake.io import png
    from gltfbake.io.png import PngWriter, read_png

    if deflate == "isal":
        pytest.importorskip("isal", reason="isal is not installed")
        monkeypatch.setattr(png, "PIECE", 1001)  # many pieces, cut inside rows and blocks
    monkeypatch.setattr(png, "IDAT_BYTES", 997)  # many IDAT chunks, cut inside deflate's pieces
    rng = np.random.default_rng(3)
    img = np.cumsum(rng.integers(0, 300, (700, 33, 3)), axis=0).astype(np.uint16)  # rows alike, as frames are
    for up in (False, True):
        files = []
        for pieces in ([700], [1, 255, 256, 3, 185], [300, 400]):
            buf = io.BytesIO()
            w = PngWriter(buf, 33, 700, up=up, deflate=deflate)
            s = 0
            for n in pieces:
                w.write(img[s:s + n])
                s += n
            w.close()
            files.append(buf.getvalue())
        assert files[0] == files[1] == files[2]
        assert files[0].count(b"IDAT") > 5
        path = tmp_path / f"up{up}.png"
        path.write_bytes(files[0])
        np.testing.assert_array_equal(cv2.imread(str(path), cv2.IMREAD_UNCHANGED)[..., ::-1], img)
        np.testing.assert_array_equal(read_png(str(path)), img)


def _exr_whole(openexr, img) -> bytes:
    import io

    buf = io.BytesIO()
    with openexr.File({"compression": openexr.ZIP_COMPRESSION, "type": openexr.scanlineimage}, {"RGB": img}) as f:
        f.write(buf)
    return buf.getvalue()


@pytest.mark.parametrize("dtype", ["float16", "float32"])
def test_exr_writer_gives_openexrs_bytes_of_the_whole_image_however_the_rows_come(dtype):
    """io.exr.ExrWriter: rows handed in pieces (one at a time, uneven, inside and across the
    16-row ZIP blocks) give the very file OpenEXR writes from the whole image."""
    import io

    import OpenEXR

    from gltfbake.io.exr import ExrWriter

    rng = np.random.default_rng(5)
    for h, w in ((1, 1), (15, 3), (16, 7), (17, 64), (203, 129)):
        img = np.cumsum(rng.standard_normal((h, w, 3)), axis=0).astype(dtype)  # rows alike, as frames are
        want = _exr_whole(OpenEXR, img)
        for pieces in ([h], [1] * min(h, 40), [16, 16, 1, 31, 2, 100]):
            buf, s = io.BytesIO(), 0
            writer = ExrWriter(OpenEXR, buf, w, h, img.dtype)
            for n in pieces:
                if s < h:
                    writer.write(img[s:s + n])
                    s += n
            if s < h:
                writer.write(img[s:])
            writer.close()
            assert buf.getvalue() == want, (h, w, pieces)


def test_vat_exr_written_a_chunk_at_a_time_is_openexrs_whole_image(tmp_path, monkeypatch):
    """The position EXR of a bake walked in many small chunks (CHUNK_BYTES made tiny) is the
    file OpenEXR writes from its pixels whole."""
    import OpenEXR

    from gltfbake.engine import frames

    monkeypatch.setattr(frames, "CHUNK_BYTES", 4096)
    for enc in ("float16", "float32"):
        out = tmp_path / enc
        assert cli("bake", TWIST, "-o", out, "--format", "vat", "--vat-encoding", enc, "--fps", 120).returncode == 0
        (exr,) = [p for p in out.iterdir() if p.suffix == ".exr"]
        with OpenEXR.File(str(exr)) as f:
            img = f.channels()["RGB"].pixels
        assert img.shape[0] > 32 and img.dtype == np.dtype(enc)
        assert exr.read_bytes() == _exr_whole(OpenEXR, img)


def test_png_writer_honours_a_level_or_strategy_isal_does_not_have():
    """ISA-L (the default deflate where installed) has levels 0 to 3 and no strategies: a
    caller's level 6 or Z_HUFFMAN_ONLY goes to zlib (before: ValueError, and the strategy
    ignored), the bytes zlib gives for them; and whatever the deflate, OpenCV reads the pixels."""
    import io
    import zlib

    from gltfbake.io import png

    img = (np.arange(64 * 8 * 3) % 251).astype(np.uint16).reshape(64, 8, 3)
    for level, strategy in ((6, None), (9, None), (1, zlib.Z_HUFFMAN_ONLY)):
        got, want = io.BytesIO(), io.BytesIO()
        png.write_png(got, img, level=level, strategy=strategy)
        png.write_png(want, img, level=level, strategy=strategy, deflate="zlib")
        assert got.getvalue() == want.getvalue()
        decoded = cv2.imdecode(np.frombuffer(got.getvalue(), np.uint8), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(decoded[..., ::-1], img)


def test_exr_writer_refuses_an_empty_image():
    """OpenEXR refuses an image of no rows; the piecewise writer wrote an empty file for it."""
    import io

    from gltfbake.io.exr import ExrWriter

    with pytest.raises(ValueError, match="at least 1 x 1"):
        ExrWriter(None, io.BytesIO(), 4, 0, np.float16)
