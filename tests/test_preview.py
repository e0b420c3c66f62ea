"""Preview pictures and error maps, checked by content: read back with OpenCV (not the
Pillow that wrote them), the framing computed here from the documented rule (an orthographic
view of the whole bake's bounding box, 6% margin, centred)."""
import json
import os

import numpy as np
import pytest

from shared import ARM, ARM_GLB, SAMPLES, full_disk, run
from shared import run_capped as limited
from shared import invoke as cli

pytest.importorskip("PIL", reason='Pillow is not installed (pip install "gltfbake[preview]")')
cv2 = pytest.importorskip("cv2", reason="opencv-python-headless (the independent image reader) is not installed")

from gltfbake.gltf.builder import ARRAY_BUFFER, GltfBuilder  # noqa: E402
from gltfbake.render.raster import rasterize  # noqa: E402
from gltfbake.samples import arm2d, quat_axis_angle  # noqa: E402

WHITE = np.array([255, 255, 255])
LABEL = 16  # the label strip atop each cell (documented)


def read(path):
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None, path
    return img[..., ::-1].astype(int)


def frame_pixels(bounds_lo, bounds_hi, w, h, margin=0.06):
    """World (x, y) -> pixel (column, row) of a front view framing the bounds in w x h."""
    du, dv = bounds_hi[0] - bounds_lo[0], bounds_hi[1] - bounds_lo[1]
    s = min((1 - 2 * margin) * w / du, (1 - 2 * margin) * h / dv)
    cu, cv = (bounds_lo[0] + bounds_hi[0]) / 2, (bounds_lo[1] + bounds_hi[1]) / 2
    return lambda x, y: ((x - cu) * s + w / 2, h / 2 - (y - cv) * s)


def quad_asset(path, lo=(0.0, 0.0), hi=(2.0, 1.0)):
    b = GltfBuilder()
    pts = np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]], np.float32)
    b.gltf["meshes"].append({"primitives": [{"attributes": {"POSITION": b.accessor(pts, target=ARRAY_BUFFER)},
                                             "indices": b.accessor(np.array([0, 1, 2, 0, 2, 3], np.uint16))}]})
    b.node(root=True, mesh=0)
    b.save(path)


def test_contact_sheet_has_the_asked_size_and_covers_the_projected_box(tmp_path):
    quad_asset(tmp_path / "quad.glb")
    r = cli("preview", tmp_path / "quad.glb", "-o", tmp_path / "q.png", "--size", "300x200", "--frames", 1, "-a", "none")
    assert r.returncode == 0, r.stderr
    img = read(tmp_path / "q.png")
    assert img.shape == (200, 300, 3)
    px = frame_pixels((0, 0), (2, 1), 300, 200 - LABEL)
    (x0, y1), (x1, y0) = px(0, 0), px(2, 1)
    rows, cols = np.mgrid[0:200 - LABEL, 0:300] + 0.5
    inside = (cols > x0 + 1) & (cols < x1 - 1) & (rows > y0 + 1) & (rows < y1 - 1)
    outside = (cols < x0 - 1) | (cols > x1 + 1) | (rows < y0 - 1) | (rows > y1 + 1)
    body = img[LABEL:]
    drawn = np.any(body != WHITE, axis=-1)
    assert drawn[inside].all()  # the quad covers its projected box
    assert not drawn[outside].any()  # and nothing else is touched
    assert np.any(img[:LABEL] != WHITE)  # the time label


def test_a_known_pose_has_its_silhouette_where_it_must_be(tmp_path):
    """The arm with its elbow at exactly 90 degrees at t = 1: the forearm (x 1..3 at rest)
    points up from the elbow to y = 2, so (0.5, 0), (1, 1.5) and (1, 1.9) are arm; (0.5, 1.5),
    (0.3, 1.8) and (0.5, 0.8), inside the frame, are not (nor is anything right of x = 1.15, where the
    straight forearm was: the frame ends there)."""
    b = arm2d(segments=30)
    b.gltf["animations"] = []
    b.clip("right angle", [(1, "rotation", [0.0, 1.0], quat_axis_angle([0, 0, 1], [0, 90]), "LINEAR")])
    b.save(tmp_path / "arm.glb")
    assert cli("bake", tmp_path / "arm.glb", "-o", tmp_path / "arm.npz", "--times", "1").returncode == 0
    with np.load(tmp_path / "arm.npz") as d:
        p = d["node3_mesh0_prim0/positions"][0]
    r = cli("preview", tmp_path / "arm.npz", "-o", tmp_path / "arm.png", "--size", "400x416", "--frames", 1)
    assert r.returncode == 0, r.stderr
    body = read(tmp_path / "arm.png")[LABEL:]
    drawn = np.any(body != WHITE, axis=-1)
    px = frame_pixels(p.min(0), p.max(0), 400, 400)
    assert p[:, 0].max() < 1.2 and p[:, 1].max() > 1.99
    for (x, y), arm in [((0.5, 0.0), True), ((1.0, 1.5), True), ((1.0, 1.9), True), ((0.3, 1.8), False),
                        ((0.5, 1.5), False), ((0.5, 0.8), False)]:
        c, rw = px(x, y)
        assert drawn[int(rw), int(c)] == arm, (x, y)


@pytest.mark.parametrize("order", [(0, 1), (1, 0)])
def test_depth_order_holds_on_two_overlapping_quads(order):
    """Quad A at depth 2 (far), quad B at depth 1 (near) overlapping it: B shows in the overlap
    whichever comes first in the triangle list."""
    pts = np.array([[10, 10, 2], [60, 10, 2], [60, 60, 2], [10, 60, 2],       # A
                    [40, 40, 1], [90, 40, 1], [90, 90, 1], [40, 90, 1]], float)  # B
    quads = [np.array([[0, 1, 2], [0, 2, 3]]), np.array([[4, 5, 6], [4, 6, 7]])]
    colours = [np.array([[255, 0, 0]] * 2), np.array([[0, 0, 255]] * 2)]
    tri = np.concatenate([quads[i] for i in order])
    col = np.concatenate([colours[i] for i in order])
    img, owner = rasterize(pts, tri, col, 100, 100)
    assert tuple(img[50, 50]) == (0, 0, 255)  # overlap: the near quad
    assert tuple(img[20, 20]) == (255, 0, 0) and tuple(img[80, 80]) == (0, 0, 255)
    assert tuple(img[5, 95]) == (255, 255, 255) and owner[5, 95] == -1


def test_gif_has_one_frame_per_baked_time(tmp_path):
    from PIL import Image

    r = cli("preview", ARM_GLB, "-o", tmp_path / "a.gif", "-a", "wave", "--fps", 5, "--size", "160x120")
    assert r.returncode == 0, r.stderr
    assert cli("bake", ARM_GLB, "-o", tmp_path / "a.npz", "-a", "wave", "--fps", 5).returncode == 0
    with np.load(tmp_path / "a.npz") as d:
        frames = len(d["times"])
    cap = cv2.VideoCapture(str(tmp_path / "a.gif"))  # OpenCV's own GIF reader counts the frames
    n = 0
    while cap.read()[0]:
        n += 1
    if n == 0:  # an OpenCV built without its GIF decoder: count with Pillow instead
        n = Image.open(tmp_path / "a.gif").n_frames
    assert n == frames
    with Image.open(tmp_path / "a.gif") as im:
        assert im.size == (160, 120) and im.n_frames == frames


def test_preview_of_an_npz_equals_preview_of_its_source(tmp_path):
    assert cli("preview", ARM_GLB, "-o", tmp_path / "a.png", "-a", "bend", "--fps", 10).returncode == 0
    assert cli("bake", ARM_GLB, "-o", tmp_path / "a.npz", "-a", "bend", "--fps", 10).returncode == 0
    assert cli("preview", tmp_path / "a.npz", "-o", tmp_path / "b.png").returncode == 0
    assert np.array_equal(read(tmp_path / "a.png"), read(tmp_path / "b.png"))


def test_preview_refuses_to_overwrite_its_input_and_bad_sizes(tmp_path):
    assert cli("bake", ARM_GLB, "-o", tmp_path / "a.npz", "--fps", 5).returncode == 0
    before = (tmp_path / "a.npz").read_bytes()
    os.symlink(tmp_path / "a.npz", tmp_path / "link.png")
    r = cli("preview", tmp_path / "a.npz", "-o", tmp_path / "link.png")
    assert r.returncode == 2 and "overwrite" in r.stderr
    assert (tmp_path / "a.npz").read_bytes() == before
    for size in ("0x10", "big", "100000x100"):
        r = cli("preview", tmp_path / "a.npz", "-o", tmp_path / "x.png", "--size", size)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = cli("preview", tmp_path / "a.npz", "-o", tmp_path / "x.jpg")
    assert r.returncode == 2 and ".png" in r.stderr
    r = cli("preview", ARM_GLB, "-o", tmp_path / "x.gif", "-a", "wave", "--fps", 5000)  # 10,001 frames
    assert r.returncode == 2 and "at most" in r.stderr and not (tmp_path / "x.gif").exists()


def test_compare_plot_draws_the_worst_frame_and_the_error_curve(tmp_path):
    a, b = tmp_path / "lbs.npz", tmp_path / "dqs.npz"
    assert cli("bake", ARM_GLB, "-o", a, "-a", "bend", "--fps", 10).returncode == 0
    assert cli("bake", ARM_GLB, "-o", b, "-a", "bend", "--fps", 10, "--skinning", "dqs").returncode == 0
    r = cli("compare", a, b, "--plot", tmp_path / "diff.png")
    assert r.returncode == 4  # the report's verdict is unchanged by the picture
    img = read(tmp_path / "diff.png")
    assert img.shape[0] > 200 and img.shape[1] > 400
    yellowish = (img[..., 0] > 180) & (img[..., 1] > 180) & (img[..., 2] < 120)  # viridis' top: the worst vertices
    red = (img[..., 0] > 150) & (img[..., 1] < 80) & (img[..., 2] < 80)  # the per-frame curve
    assert yellowish.sum() > 10 and red.sum() > 50


def test_golden_mismatch_names_a_picture(tmp_path, monkeypatch):
    from gltfbake.testing import GoldenMismatch, assert_bake_matches

    golden = tmp_path / "golden.npz"
    assert_bake_matches(ARM_GLB, golden, animation="bend", fps=10, update=True)
    monkeypatch.setenv("GLTFBAKE_DIFF_DIR", str(tmp_path))
    with pytest.raises(GoldenMismatch) as info:
        assert_bake_matches(ARM_GLB, golden, animation="bend", fps=10, skinning="dqs")
    line = [ln for ln in str(info.value).splitlines() if ln.startswith("picture of the difference: ")]
    assert line and os.path.isfile(line[0].split(": ", 1)[1])
    assert json.loads(json.dumps(str(info.value)))  # a plain message, printable in any report


def test_the_readme_contact_sheet_is_what_the_script_makes_now(tmp_path):
    import importlib.util

    from shared import SAMPLES

    spec = importlib.util.spec_from_file_location("contact_sheet", os.path.join(SAMPLES, "contact_sheet.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    args = list(mod.ARGS)
    args[args.index("-o") + 1] = str(tmp_path / "sheet.png")
    assert cli(*args).returncode == 0
    assert np.array_equal(read(tmp_path / "sheet.png"), read(mod.OUT)), "run python samples/contact_sheet.py"


def test_per_corner_colours_are_interpolated_across_a_triangle():
    pts = np.array([[0, 0, 0], [99, 0, 0], [0, 99, 0]], float)
    corners = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255]]], float)
    img, owner = rasterize(pts, np.array([[0, 1, 2]]), corners, 100, 100)
    # the pixel whose centre is (33.5, 33.5): barycentric weights (1 - 67/99, 33.5/99, 33.5/99)
    w1 = w2 = 33.5 / 99
    expected = np.array([255 * (1 - w1 - w2), 255 * w1, 255 * w2])
    assert np.abs(img[33, 33].astype(float) - expected).max() <= 1
    assert tuple(img[0, 0]) == (250, 3, 3) or img[0, 0][0] > 245  # next to the red corner
    assert owner[90, 90] == -1  # outside the triangle: background


def test_preview_full_disk_sigterm_and_a_second_run(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    from gltfbake.samples import scalable_rig

    with full_disk(tmp_path / "full") as full:
        r = run("preview", ARM_GLB, "-o", full / "a.gif", "--fps", 50)
        assert r.returncode == 3 and r.stderr.strip() == f"error: cannot write {full / 'a.gif'}: No space left on device"
        assert os.listdir(full) == []
    out = tmp_path / "a.gif"
    out.write_bytes(b"old")
    rig = tmp_path / "rig.glb"
    scalable_rig(vertices=30_000, joints=8, duration=10.0).save(rig)  # hundreds of frames to draw
    p = subprocess.Popen([sys.executable, "-m", "gltfbake", "preview", str(rig), "-o", str(out)],
                         stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    # the GIF's hidden temporary appears once the bake is done and the frames are being written
    while p.poll() is None and len(os.listdir(tmp_path)) == 3 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert p.poll() is None and len(os.listdir(tmp_path)) == 4, "the preview ended before it wrote a frame"
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 143 and err.strip().startswith("error: interrupted"), err
    assert out.read_bytes() == b"old" and sorted(os.listdir(tmp_path)) == ["a.gif", "full", "rig.glb"]
    for size in ("120x90", "160x100"):  # a second run replaces the first
        assert run("preview", ARM_GLB, "-o", out, "--fps", 5, "--size", size).returncode == 0
    assert read(out).shape[:2] == (100, 160)


@pytest.mark.parametrize("fps", [30, 24, 50])
def test_gif_delays_add_up_to_the_baked_times(tmp_path, fps):
    """GIF delays are whole centiseconds: read back (Pillow), the frames start within 5 ms of
    their baked times and the clip lasts exactly its baked length."""
    from PIL import Image

    from shared import invoke

    gif = tmp_path / "a.gif"
    r = invoke("preview", ARM_GLB, "-o", gif, "-a", "wave", "--fps", fps, "--size", "64x48")
    assert r.exit_code == 0, r.stderr
    times = np.arange(0, 2 * fps + 1) / fps  # the wave clip lasts 2 s
    with Image.open(gif) as im:
        ms = []
        for i in range(im.n_frames):
            im.seek(i)
            ms.append(im.info["duration"])
    assert len(ms) == len(times)
    starts = np.concatenate([[0], np.cumsum(ms[:-1])]) / 1000.0
    np.testing.assert_allclose(starts, times, atol=0.005)
    assert sum(ms[:-1]) == 2000 and set(ms) <= {int(1000 / fps) // 10 * 10, int(1000 / fps) // 10 * 10 + 10}
    assert "warning" not in r.stderr


def test_gif_faster_than_50_fps_warns(tmp_path):
    from shared import invoke

    r = invoke("preview", ARM_GLB, "-o", tmp_path / "a.gif", "-a", "wave", "--fps", 60, "--size", "64x48")
    assert r.exit_code == 0 and "warning: frames 60 per second apart play slower in a GIF" in r.stderr


def test_a_view_that_shows_nothing_warns_and_names_one_that_does(tmp_path):
    from shared import invoke

    r = invoke("preview", ARM_GLB, "-o", tmp_path / "top.gif", "-a", "wave", "--fps", 2, "--view", "top",
               "--size", "64x48")
    assert r.exit_code == 0 and "warning: the top view shows nothing" in r.stderr and "--view front" in r.stderr
    r = invoke("preview", ARM_GLB, "-o", tmp_path / "top1.gif", "--times", 0, "--view", "top", "--size", "64x48")
    assert r.exit_code == 0 and "warning: the top view shows nothing" in r.stderr  # a GIF of one frame too
    r = invoke("preview", ARM_GLB, "-o", tmp_path / "side.png", "--view", "side", "--size", "128x96")
    assert r.exit_code == 0 and "warning: the side view shows nothing" in r.stderr
    r = invoke("preview", ARM_GLB, "-o", tmp_path / "front.png", "--size", "128x96")
    assert r.exit_code == 0 and "warning" not in r.stderr


def test_a_gif_is_written_a_frame_at_a_time_as_pillow_would_write_it(tmp_path):
    """501 frames of 256 x 256 (100 MB as RGB frames) in a 300 MB address space (the interpreter,
    numpy and Pillow take about 200): every frame is there, and the file is byte for byte what
    Pillow's own save_all writes holding every frame."""
    from PIL import Image

    out = tmp_path / "a.gif"
    r = limited(["preview", ARM_GLB, "-o", out, "--size", "256x256", "--fps", 500, "-q"], 300)
    assert r.returncode == 0, r.stderr
    from gltfbake.render.preview import Frames, gif_delays, gif_frames

    with Image.open(out) as im:
        assert im.size == (256, 256) and im.n_frames == 501
    import gltfbake

    frames = Frames.from_bake(gltfbake.bake(ARM_GLB, fps=500, normals=False).result())
    ims = list(gif_frames(frames, (256, 256)))
    with pytest.warns(gltfbake.GltfWarning, match="play slower in a GIF"):  # 500 fps: 2 cs frames at least
        delays = gif_delays(frames.times)
    with open(tmp_path / "pillow.gif", "wb") as fh:
        ims[0].save(fh, format="GIF", save_all=True, append_images=ims[1:], loop=0, duration=delays,
                    disposal=1, optimize=False)
    assert out.read_bytes() == (tmp_path / "pillow.gif").read_bytes()


@pytest.mark.parametrize("sample", ["twist_bar.glb", "arm2d.glb"])
def test_gif_frames_are_the_rgb_pictures_within_a_palette_step(tmp_path, sample):
    """Each frame Pillow decodes from the GIF is the RGB picture the contact sheet's renderer
    draws, label included, within the palette's steps: half a level of the mesh's shades plus
    rounding (1), half a step of the labels' 65 greys plus rounding (2).  The twisted bar turns
    its faces through every shade; the arm faces the viewer."""
    from PIL import Image, ImageDraw, ImageFont

    import gltfbake
    from gltfbake.render.preview import BACKGROUND, LABEL, TEXT, Camera, Frames, render

    out, path = tmp_path / "a.gif", os.path.join(SAMPLES, sample)
    assert cli("preview", path, "-o", out, "--size", "200x160", "--fps", 10, "-q").exit_code == 0
    frames = Frames.from_bake(gltfbake.bake(path, fps=10, normals=False).result())
    camera = Camera(frames.bounds(), 200, 160 - LABEL, "front")
    font = ImageFont.load_default(size=12)
    with Image.open(out) as gif:
        assert gif.n_frames == len(frames.times)
        for f in range(gif.n_frames):
            gif.seek(f)
            got = np.asarray(gif.convert("RGB"), np.int64)
            want = Image.new("RGB", (200, 160), BACKGROUND)
            want.paste(Image.fromarray(render(frames, f, camera)[0]), (0, LABEL))
            ImageDraw.Draw(want).text((3, 1), f"t = {frames.times[f]:.3f} s  ({f + 1}/{len(frames.times)})",
                                      fill=TEXT, font=font)
            diff = np.abs(got - np.asarray(want, np.int64))
            assert diff[LABEL:].max() <= 1 and diff[:LABEL].max() <= 2, f
            assert (diff[LABEL:] > 0).mean() < 0.5  # (most pixels exact, not a uniform shift within the bound)


def gltfbake_load(path):
    import gltfbake

    return gltfbake.load(path)


def test_a_contact_sheet_bakes_only_the_frames_it_draws(tmp_path):
    """A 30,000-vertex rig at 500 fps: 5,001 frames, 1.8 GB of positions; its sheet of 12 frames
    is drawn in a 1 GB address space, the same picture as the sheet of a bake of those 12 times."""
    from gltfbake import Bake
    from gltfbake.samples import scalable_rig

    rig = tmp_path / "rig.glb"
    scalable_rig(vertices=30_000, joints=8, duration=10.0).save(rig)
    times = Bake(gltfbake_load(rig), fps=500, normals=False).times
    assert len(times) == 5001
    shown = times[np.unique(np.round(np.linspace(0, len(times) - 1, 12)).astype(int))]  # evenly spaced, ends included
    r = limited(["preview", rig, "-o", tmp_path / "sheet.png", "--fps", 500, "-q"], 1000)
    assert r.returncode == 0, r.stderr
    assert run("bake", rig, "-o", tmp_path / "twelve.npz", "--times", ",".join(map(repr, shown.tolist()))).returncode == 0
    assert run("preview", tmp_path / "twelve.npz", "-o", tmp_path / "twelve.png").returncode == 0
    a, b = read(tmp_path / "sheet.png"), read(tmp_path / "twelve.png")
    assert a.shape == (768, 1024, 3) and np.any(a != WHITE)
    # the two bakes group their frames differently (last-bit differences can move an edge pixel)
    assert np.mean(np.any(a != b, axis=-1)) < 1e-3


def test_pictures_count_in_the_output_limit_and_bad_names_cost_nothing(tmp_path):
    """A GIF of 101 frames at 8192 x 8192 is 20 GB of RGB: refused at once by the default 16 GiB
    limit, as a sheet that size is with --max-output-gb 1; a .jpg is refused before the 1.8 GB
    bake."""
    from gltfbake.samples import scalable_rig

    r = limited(["preview", ARM_GLB, "-o", tmp_path / "a.gif", "--size", "8192x8192", "--fps", 100], 600, timeout=60)
    assert r.returncode == 2 and "--max-output-gb" in r.stderr and len(r.stderr.splitlines()) == 1, r.stderr
    r = limited(["preview", ARM_GLB, "-o", tmp_path / "a.png", "--size", "8192x8192", "--max-output-gb", 1], 600,
                timeout=60)
    assert r.returncode == 2 and "--max-output-gb" in r.stderr and len(r.stderr.splitlines()) == 1, r.stderr
    rig = tmp_path / "rig.glb"
    scalable_rig(vertices=30_000, joints=8, duration=10.0).save(rig)
    r = limited(["preview", rig, "-o", tmp_path / "x.jpg", "--fps", 500], 600, timeout=60)
    assert r.returncode == 2 and ".png" in r.stderr and len(r.stderr.splitlines()) == 1, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["rig.glb"]


def small_npz(path, times, positions, indices):
    np.savez(path, times=np.asarray(times, np.float64), **{"node0_mesh0_prim0/positions": positions,
                                                           "node0_mesh0_prim0/indices": indices})


@pytest.mark.parametrize("case", ["1-D indices", "0-D indices", "float indices", "no vertices", "no frames"])
def test_npz_a_picture_cannot_be_drawn_from_is_one_line_exit_1(tmp_path, case):
    from shared import invoke

    quad = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]], np.float32)
    tris = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
    times, pos, idx = {
        "1-D indices": ([0.0], quad, tris.ravel()),
        "0-D indices": ([0.0], quad, np.array(0, np.uint32)),
        "float indices": ([0.0], quad, tris.astype(np.float32)),
        "no vertices": ([0.0], np.zeros((1, 0, 3), np.float32), np.zeros((0, 3), np.uint32)),
        "no frames": (np.zeros(0), np.zeros((0, 4, 3), np.float32), tris),
    }[case]
    small_npz(tmp_path / "b.npz", times, pos, idx)
    for out in ("b.png", "b.gif"):
        r = invoke("preview", tmp_path / "b.npz", "-o", tmp_path / out)
        assert r.exit_code == 1, (r.exit_code, r.stderr, r.exception)
        assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("error: b.npz: "), r.stderr
    assert sorted(os.listdir(tmp_path)) == ["b.npz"]


def test_a_gif_frame_longer_than_a_gif_holds_is_shortened_with_a_warning(tmp_path):
    from PIL import Image

    from shared import invoke

    r = invoke("preview", ARM_GLB, "-o", tmp_path / "a.gif", "--times", "0,700", "--size", "64x64")
    assert r.exit_code == 0, (r.stderr, r.exception)
    assert "655.35 s" in r.stderr and r.stderr.startswith("warning: ")
    with Image.open(tmp_path / "a.gif") as im:  # a GIF delay is 16 bits of hundredths of a second
        delays = []
        for n in range(im.n_frames):
            im.seek(n)
            delays.append(im.info["duration"])
    assert delays == [655350, 655350]


def test_non_finite_vertices_are_left_out_of_the_framing_with_a_warning(tmp_path):
    """A quad and a fifth vertex that is NaN, used by one more triangle: the picture is the
    quad's alone, framed by its own box (checked against the documented rule, as above)."""
    from shared import invoke

    quad = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], np.float32)
    tris = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
    small_npz(tmp_path / "q.npz", [0.0], quad[None], tris)
    nan = np.concatenate([quad, [[np.nan, 5, 0]]]).astype(np.float32)[None]
    small_npz(tmp_path / "n.npz", [0.0], nan, np.concatenate([tris, [[0, 1, 4]]]).astype(np.uint32))
    for name in ("q", "n"):
        r = invoke("preview", tmp_path / f"{name}.npz", "-o", tmp_path / f"{name}.png", "--size", "300x200")
        assert r.exit_code == 0, (r.stderr, r.exception)
    assert "warning: n.npz: 1 vertex-frame(s) have a NaN" in r.stderr
    # a real process: numpy's warnings reach its stderr as a user sees them
    r = run("preview", tmp_path / "n.npz", "-o", tmp_path / "n.gif", "--size", "300x200")  # (--fps, which did nothing, is refused)
    assert r.returncode == 0 and r.stderr.splitlines() == [
        "warning: n.npz: 1 vertex-frame(s) have a NaN or an infinite coordinate: they frame nothing, "
        "and the triangles that use them are not drawn", f"wrote {tmp_path / 'n.gif'}: GIF, 1 frame(s), 300x200"], r.stderr
    img = read(tmp_path / "n.png")
    assert np.array_equal(img, read(tmp_path / "q.png"))
    px = frame_pixels((0, 0), (2, 1), 300, 200 - LABEL)
    (x0, y1), (x1, y0) = px(0, 0), px(2, 1)
    drawn = np.any(img[LABEL:] != WHITE, axis=-1)
    assert drawn[int(y0) + 2:int(y1) - 2, int(x0) + 2:int(x1) - 2].all()
    all_nan = np.full((1, 4, 3), np.nan, np.float32)
    small_npz(tmp_path / "all.npz", [0.0], all_nan, tris)
    r = invoke("preview", tmp_path / "all.npz", "-o", tmp_path / "all.png")
    assert r.exit_code == 1 and r.stderr.strip() == "error: all.npz: nothing to draw: no vertex is finite"


def test_an_error_map_draws_a_nan_vertex_as_the_worst(tmp_path):
    """B has a NaN where A has a vertex: the error map (drawn on A) colours it viridis' top."""
    quad = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]], np.float32)
    tris = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
    small_npz(tmp_path / "a.npz", [0.0], quad, tris)
    nan = quad.copy()
    nan[0, 1] = np.nan
    small_npz(tmp_path / "b.npz", [0.0], nan, tris)
    r = run("compare", tmp_path / "a.npz", tmp_path / "b.npz", "--plot", tmp_path / "d.png")
    assert r.returncode in (0, 4) and "Traceback" not in r.stderr and "internal error" not in r.stderr, r.stderr
    img = read(tmp_path / "d.png")[40:500, 10:470]  # the drawing (460 x 460 at (10, 40)), not the colour bar
    yellowish = (img[..., 0] > 230) & (img[..., 1] > 210) & (img[..., 2] < 80)  # viridis' top: (253, 231, 37)
    assert yellowish.sum() > 20


def test_long_previews_say_how_far_they_are(tmp_path, monkeypatch):
    """Drawing reports each frame (and the baking of a sheet's frames each group), so a long
    preview shows a progress line; --progress forces it off a terminal."""
    from gltfbake.cli import progress
    from gltfbake.render.preview import Frames, save
    from shared import invoke

    import gltfbake

    frames = Frames.from_bake(gltfbake.bake(ARM_GLB, animation="bend", fps=10, normals=False).result())
    calls = []
    save(frames, str(tmp_path / "a.gif"), size=(48, 40), progress=lambda done, total: calls.append((done, total)))
    assert calls == [(k, 11) for k in range(1, 12)]
    real = progress.Progress.__init__
    monkeypatch.setattr(progress.Progress, "__init__", lambda self, *a, **k: real(self, *a, **{**k, "delay": 0.0}))
    r = invoke("preview", ARM_GLB, "-o", tmp_path / "b.png", "--size", "200x150", "--progress")
    assert r.exit_code == 0, r.stderr
    assert "baking [" in r.stderr and "12/12 frames" in r.stderr and "drawing [" in r.stderr
    r = invoke("preview", ARM_GLB, "-o", tmp_path / "c.png", "--size", "200x150", "--no-progress")
    assert r.exit_code == 0 and "[" not in r.stderr
    r = invoke("preview", ARM_GLB, "-o", tmp_path / "d.png", "--progress", "-q")  # as bake refuses it
    assert r.exit_code == 2 and r.stderr.startswith("error: --progress does nothing with --quiet")
    assert not (tmp_path / "d.png").exists()


def _brute_force(screen, tri, width, height):
    """Every pixel centre against every triangle, one at a time: inside (edges included, either
    winding) by the signs of the three edge functions, the nearest depth winning, then the lower
    triangle; the owner per pixel (-1: none)."""
    owner = np.full((height, width), -1)
    depth = np.full((height, width), np.inf)
    ys, xs = np.mgrid[0:height, 0:width] + 0.5
    for t, (a, b, c) in enumerate(screen[tri]):
        area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        if area == 0:
            continue
        w0 = ((b[0] - xs) * (c[1] - ys) - (b[1] - ys) * (c[0] - xs)) / area
        w1 = ((c[0] - xs) * (a[1] - ys) - (c[1] - ys) * (a[0] - xs)) / area
        w2 = 1 - w0 - w1
        z = w0 * a[2] + w1 * b[2] + w2 * c[2]
        win = (w0 >= 0) & (w1 >= 0) & (w2 >= 0) & (z < depth)
        owner[win], depth[win] = t, z[win]
    return owner


@pytest.mark.parametrize("kernel", ["native", "numpy"])
def test_the_rasteriser_draws_what_testing_every_pixel_draws(monkeypatch, kernel):
    """Large, small, sliver and off-picture triangles, ties in depth on shared edges: the owner
    of every pixel is the brute-force owner, with the C loop and with the numpy path."""
    from gltfbake.skin import kernel as k

    if kernel == "native" and not hasattr(k.NATIVE, "raster"):
        pytest.skip("the optional C module (gltfbake/skin/_interleave.c) is not built here")
    if kernel == "numpy":
        monkeypatch.setenv("GLTFBAKE_KERNEL", "numpy")
    rng = np.random.default_rng(5)
    w, h, n = 64, 48, 120
    big = np.column_stack([rng.uniform(-10, w + 10, (n, 2)).reshape(-1, 2)[:n], rng.normal(size=n)])
    pts = np.concatenate([big, np.column_stack([rng.integers(0, w, n) + 0.5, rng.integers(0, h, n) + 0.5,
                                                 rng.integers(0, 2, n).astype(float)])])
    tri = rng.integers(0, len(pts), (300, 3))
    sliver = np.array([[0, 1, 2]]) + len(pts)
    pts = np.concatenate([pts, [[3.0, 5.0, 0.0], [60.0, 5.0 + 1e-9, 0.0], [3.0, 5.0 + 2e-9, 0.0]]])
    tri = np.concatenate([tri, sliver])
    image, owner = rasterize(pts, tri, rng.uniform(0, 255, (len(tri), 3)), w, h)
    np.testing.assert_array_equal(owner, _brute_force(pts, tri, w, h))


# -- a GIF's times: they must increase, and only a typical step under 2 cs warns ---------------------

@pytest.mark.parametrize("times", ["0,0,0", "0,0", "0.5,0.5", "2,1,0", "0,0.5,0.5,1"])
def test_a_gif_of_times_that_do_not_increase_is_refused_in_one_line(tmp_path, times):
    """A GIF plays its frames in order, each for its step to the next: equal or decreasing times
    have no step.  Exit 2 with one line before anything is drawn (a sheet of them is fine)."""
    from shared import one_line

    r = run("preview", ARM_GLB, "-o", tmp_path / "a.gif", "--times", times, "--size", "64x48")
    assert r.returncode == 2, r.stderr
    assert "increase" in one_line(r) and "(.png)" in one_line(r)
    assert os.listdir(tmp_path) == []
    r = cli("preview", ARM_GLB, "-o", tmp_path / "a.png", "--times", times, "--size", "128x96")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr


def test_a_gif_of_an_npz_whose_times_decrease_is_refused(tmp_path):
    from shared import one_line

    assert cli("bake", ARM_GLB, "-o", tmp_path / "back.npz", "--times", "1,0.5,0").returncode == 0
    r = cli("preview", tmp_path / "back.npz", "-o", tmp_path / "a.gif", "--size", "64x48")
    assert r.returncode == 2 and "increase" in one_line(r)
    assert sorted(os.listdir(tmp_path)) == ["back.npz"]


def test_one_short_last_step_does_not_warn(tmp_path):
    """A 10 fps bake whose clip ends 5 ms past its last grid point (as a 30 fps bake of Fox's Walk
    ends 1/120 s after its last): the typical step is 10 cs, so nothing warns; one frame per time."""
    from PIL import Image

    r = cli("preview", ARM_GLB, "-o", tmp_path / "a.gif", "-a", "wave", "--fps", 10, "--end", 0.905,
            "--size", "64x48")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    with Image.open(tmp_path / "a.gif") as im:
        assert im.n_frames == 11  # 0, 0.1, ..., 0.9 and 0.905


def test_a_typical_step_under_2_cs_warns_once_with_its_rate(tmp_path):
    """Steps of 1 cs but a last one of 10 cs (the median is what counts, not the shortest)."""
    times = ",".join(f"{t:g}" for t in [*np.arange(0, 0.2, 0.01), 0.3])
    r = cli("preview", ARM_GLB, "-o", tmp_path / "a.gif", "-a", "wave", "--times", times, "--size", "64x48")
    assert r.returncode == 0
    assert [x for x in r.stderr.splitlines() if x.startswith("warning")] == [
        "warning: frames 100 per second apart play slower in a GIF, whose frames last at least 2 cs (50 per "
        "second): bake fewer with --fps for true speed"], r.stderr


# -- an NPZ INPUT: -a chooses its clip; what would bake it again is refused; --frames for a GIF too --------

def pixels(path):
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


@pytest.fixture(scope="module")
def arm_npzs(tmp_path_factory):
    """The arm's two clips (bend, wave) in one NPZ, and each in its own."""
    folder = tmp_path_factory.mktemp("npzs")
    for args in (["--all-animations", "-o", folder / "all.npz"], ["-a", "bend", "-o", folder / "bend.npz"],
                 ["-a", "wave", "-o", folder / "wave.npz"]):
        assert cli("bake", ARM_GLB, *args, "-q").returncode == 0
    return folder


def test_a_chooses_the_clip_of_an_npz_of_several(arm_npzs, tmp_path):
    """-a wave of the NPZ of both clips draws what the NPZ of wave alone draws (by name or by index),
    and the default, the first clip (bend), says which it drew."""
    r = cli("preview", arm_npzs / "wave.npz", "-o", tmp_path / "wave.png", "--size", "256x192")
    assert r.returncode == 0, r.stderr
    for a in ("wave", "1"):
        r = cli("preview", arm_npzs / "all.npz", "-o", tmp_path / f"all-{a}.png", "--size", "256x192", "-a", a)
        assert r.returncode == 0 and "clip 'wave'" in r.stderr, r.stderr
        np.testing.assert_array_equal(pixels(tmp_path / f"all-{a}.png"), pixels(tmp_path / "wave.png"))
    cli("preview", arm_npzs / "bend.npz", "-o", tmp_path / "bend.png", "--size", "256x192")
    r = cli("preview", arm_npzs / "all.npz", "-o", tmp_path / "all.png", "--size", "256x192")
    assert r.returncode == 0 and "clip 'bend'" in r.stderr, r.stderr
    np.testing.assert_array_equal(pixels(tmp_path / "all.png"), pixels(tmp_path / "bend.png"))
    assert not np.array_equal(pixels(tmp_path / "bend.png"), pixels(tmp_path / "wave.png"))


def test_a_clip_an_npz_does_not_hold_is_a_usage_error_listing_its_clips(arm_npzs, tmp_path):
    from shared import one_line

    for npz, a, clips in (("all.npz", "Bogus", "0 ('bend'), 1 ('wave')"), ("all.npz", "2", "0 ('bend'), 1 ('wave')"),
                          ("wave.npz", "bend", "1 ('wave')")):
        r = cli("preview", arm_npzs / npz, "-o", tmp_path / "a.png", "-a", a)
        assert r.returncode == 2
        what = f"animation {a} does not exist" if a.isdigit() else f"no animation named {a!r}"  # (bake's words)
        assert one_line(r) == f"error: {arm_npzs / npz}: {what}; available: {clips}"
    assert os.listdir(tmp_path) == []
    assert cli("preview", arm_npzs / "wave.npz", "-o", tmp_path / "a.png", "-a", "wave").returncode == 0


@pytest.mark.parametrize("option", [["--fps", "10"], ["--times", "0,0.1"], ["--start", "0.5"], ["--end", "1"],
                                    ["--space", "local"], ["--skinning", "dqs"], ["--scene", "3"],
                                    ["--space", "world"]])
def test_an_option_that_would_bake_an_npz_again_is_refused(arm_npzs, tmp_path, option):
    from shared import one_line

    r = cli("preview", arm_npzs / "wave.npz", "-o", tmp_path / "a.png", *option)
    assert r.returncode == 2
    assert one_line(r) == f"error: {option[0]} does nothing for an NPZ input (it is for glTF/GLB inputs: an NPZ is baked already)"
    assert os.listdir(tmp_path) == []


def test_frames_chooses_the_frames_of_a_gif(arm_npzs, tmp_path):
    """--frames 5 of wave's 61 frames: a GIF of 5 frames (Pillow's count), evenly spaced, each lasting
    its step to the next (0, 0.5, 1, 1.5, 2 s: 50 cs each); without it, every frame; a glTF INPUT alike."""
    from PIL import Image

    def frames_of(path):
        with Image.open(path) as im:
            ms = []
            for i in range(im.n_frames):
                im.seek(i)
                ms.append(im.info["duration"])
        return ms

    r = cli("preview", arm_npzs / "wave.npz", "-o", tmp_path / "five.gif", "--frames", 5, "--size", "64x48")
    assert r.returncode == 0 and "5 frame(s)" in r.stderr, r.stderr
    assert frames_of(tmp_path / "five.gif") == [500] * 5
    assert cli("preview", arm_npzs / "wave.npz", "-o", tmp_path / "all.gif", "--size", "64x48").returncode == 0
    assert len(frames_of(tmp_path / "all.gif")) == 61
    r = cli("preview", ARM_GLB, "-a", "wave", "-o", tmp_path / "glb.gif", "--frames", 5, "--size", "64x48")
    assert r.returncode == 0 and frames_of(tmp_path / "glb.gif") == [500] * 5
    np.testing.assert_array_equal(pixels(tmp_path / "glb.gif"), pixels(tmp_path / "five.gif"))


def test_an_npz_clip_is_chosen_by_its_source_name_too(tmp_path):
    """A clip named 'a/b' in the glTF is labelled a_b in the NPZ: -a takes either (it took only
    the label, though bake -a takes the source's name); a name like '..' is only a name."""
    import json

    doc = json.loads(open(ARM, encoding="utf-8").read())
    doc["animations"][0]["name"], doc["animations"][1]["name"] = "..", "a/b"
    (tmp_path / "evil.gltf").write_text(json.dumps(doc))
    assert cli("bake", tmp_path / "evil.gltf", "-o", tmp_path / "e.npz", "--all-animations", "--end", "0.2").returncode == 0
    for a, other in (("a/b", "a_b"), ("..", "0")):
        for name in (a, other):
            assert cli("preview", tmp_path / "e.npz", "-o", tmp_path / f"p{name.replace('/', '')}.png", "-a", name,
                       "--frames", 2).returncode == 0
        assert pixels(tmp_path / f"p{a.replace('/', '')}.png").tolist() == pixels(tmp_path / f"p{other}.png").tolist()
    assert sorted(os.listdir(tmp_path)) == ["e.npz", "evil.gltf", "p...png", "p0.png", "pa_b.png", "pab.png"]
