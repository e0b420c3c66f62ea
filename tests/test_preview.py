"""Preview pictures and error maps (issue 18), checked by content: read back with OpenCV (not the
Pillow that wrote them), the framing computed here from the documented rule (an orthographic
view of the whole bake's bounding box, 6% margin, centred)."""
import json
import os

import numpy as np
import pytest

from shared import ARM_GLB, full_disk, run
from shared import invoke as cli

pytest.importorskip("PIL", reason='Pillow is not installed (pip install "gltfbake[preview]")')
cv2 = pytest.importorskip("cv2", reason="opencv-python-headless (the independent image reader) is not installed")

from gltfbake.builder import ARRAY_BUFFER, GltfBuilder  # noqa: E402
from gltfbake.raster import rasterize  # noqa: E402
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
        r = run("preview", ARM_GLB, "-o", full / "a.gif", "--fps", 60)
        assert r.returncode == 3 and r.stderr.strip() == f"error: cannot write {full / 'a.gif'}: No space left on device"
        assert os.listdir(full) == []
    out = tmp_path / "a.gif"
    out.write_bytes(b"old")
    rig = tmp_path / "rig.glb"
    scalable_rig(vertices=30_000, joints=8, duration=10.0).save(rig)  # hundreds of frames to draw
    p = subprocess.Popen([sys.executable, "-m", "gltfbake", "preview", str(rig), "-o", str(out)],
                         stderr=subprocess.PIPE, text=True)
    time.sleep(3)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 143 and err.strip().startswith("error: interrupted"), err
    assert out.read_bytes() == b"old" and sorted(os.listdir(tmp_path)) == ["a.gif", "full", "rig.glb"]
    for size in ("120x90", "160x100"):  # a second run replaces the first
        assert run("preview", ARM_GLB, "-o", out, "--fps", 5, "--size", size).returncode == 0
    assert read(out).shape[:2] == (100, 160)
