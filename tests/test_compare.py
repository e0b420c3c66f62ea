"""``gltfbake compare`` and the golden-file plugin: exit 0 within the tolerance and 4 past it, with a
--json report; every NPZ gltfbake writes is read, each clip is compared with the same clip of the
other side, a position that is not finite is a mismatch, vertices welded and reordered by a
compressor are paired by where they are and how they move, and the reports and pictures say what
they measured."""
import json
import os
import resource
import zipfile

import numpy as np
import pytest

from shared import ARM, ARM_GLB, diag, run
from shared import invoke as cli

KEY = "node3_mesh0_prim0"  # the arm sample's one primitive


def members(path) -> dict:
    with np.load(path) as d:
        return {k: d[k] for k in d.files}


def save(path, m: dict):
    np.savez(path, **m)
    return path


def strict_json(text: str):
    def refuse(name):
        raise AssertionError(f"{name} is not JSON")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture
def arm(tmp_path):
    """The arm's bend clip at 10 fps as NPZ."""
    path = tmp_path / "a.npz"
    assert cli("bake", ARM_GLB, "-o", path, "-a", "bend", "--fps", 10, "-q").exit_code == 0
    return path


# -- positions that are not finite ------------------------------------------------------------------

def test_a_nan_vertex_does_not_hide_a_vertex_far_off(arm, tmp_path):
    m = members(arm)
    p = m[f"{KEY}/positions"].copy()
    d = diag(p)
    p[:, 1] += [122 * d, 0, 0]  # vertex 1: 122 diagonals off at every frame
    p[4, 2] = np.nan  # vertex 2: not finite at frame 4
    bad = save(tmp_path / "bad.npz", {**m, f"{KEY}/positions": p})
    for a, b, side in ((arm, bad, "second"), (bad, arm, "first")):
        r = cli("compare", a, b)
        assert r.exit_code == 4, r.output
        line = next(ln for ln in r.stdout.splitlines() if KEY in ln)
        assert line.startswith("FAIL") and f"not finite: 1 position of the {side}" in line
        assert "frame 4 (t = 0.4 s), vertex 2" in line
        assert "NOT within" in r.stdout.splitlines()[-1]
    r = cli("compare", arm, bad, "--json")
    rep = strict_json(r.stdout)
    (prim,) = rep["primitives"]
    assert not rep["ok"] and rep["non_finite"] == 1 and prim["non_finite"] == {"first": 0, "second": 1}
    assert prim["max_rel"] == pytest.approx(122, rel=1e-4) and prim["vertex"] == 1
    assert prim["first_non_finite"]["b"] == [None, None, None]


def test_an_all_nan_bake_fails_and_its_json_is_json(arm, tmp_path):
    m = members(arm)
    nan = save(tmp_path / "nan.npz", {**m, f"{KEY}/positions": np.full_like(m[f"{KEY}/positions"], np.nan)})
    inf = save(tmp_path / "inf.npz", {**m, f"{KEY}/positions": np.full_like(m[f"{KEY}/positions"], np.inf)})
    for a, b in ((arm, nan), (nan, arm), (nan, nan), (inf, inf), (nan, ARM_GLB)):
        r = cli("compare", a, b, "-a", "bend") if str(b).endswith(".glb") else cli("compare", a, b)
        assert r.exit_code == 4, (a, b, r.output)
        rep = strict_json(cli("compare", a, b, "--json").stdout)
        assert not rep["ok"] and rep["max_rel"] is None and rep["non_finite"] > 0


def test_plot_of_a_nan_vertex_draws_it_and_exits_as_without(arm, tmp_path):
    m = members(arm)
    p = m[f"{KEY}/positions"].copy()
    p[3, 2] = np.nan
    bad = save(tmp_path / "bad.npz", {**m, f"{KEY}/positions": p})
    pytest.importorskip("PIL")
    r = run("compare", arm, bad, "--plot", tmp_path / "d.png")
    assert r.returncode == 4 and "Traceback" not in r.stderr and "not finite" in r.stdout, r.stderr
    assert (tmp_path / "d.png").stat().st_size > 1000


def test_golden_with_a_nan_vertex_and_the_rest_moved_fails(tmp_path):
    from gltfbake.testing import GoldenMismatch, assert_bake_matches

    golden = tmp_path / "g.npz"
    assert_bake_matches(ARM_GLB, golden, animation="bend", fps=10, update=True)
    m = members(golden)
    p = m[f"{KEY}/positions"].copy()
    p[:, 5:] += 10.0
    p[2, 1] = np.nan
    save(golden, {**m, f"{KEY}/positions": p})
    with pytest.raises(GoldenMismatch, match="not finite: 1 position of the first"):
        assert_bake_matches(ARM_GLB, golden, animation="bend", fps=10)


# -- every NPZ gltfbake writes, each clip against its own ---------------------------------------------

def test_all_clips_of_an_npz_against_the_source_a_replay_and_an_npz(tmp_path):
    every = tmp_path / "all.npz"
    assert cli("bake", ARM_GLB, "-o", every, "--all-animations", "-q").exit_code == 0
    assert cli("bake", ARM_GLB, "-o", tmp_path / "all.glb", "--all-animations", "-q").exit_code == 0
    for other in (ARM_GLB, tmp_path / "all.glb", every):
        r = cli("compare", every, other)
        assert r.exit_code == 0, r.output
        assert f"ok   bend/{KEY}" in r.stdout and f"ok   wave/{KEY}" in r.stdout
    # one clip moved by a known amount: that clip fails by that much, the other passes
    m = members(every)
    p = m[f"wave/{KEY}/positions"].copy()
    d = diag(p)
    p[7, 11] += [0.05 * d, 0, 0]
    moved = save(tmp_path / "moved.npz", {**m, f"wave/{KEY}/positions": p})
    r = cli("compare", moved, ARM_GLB, "--json")
    rep = strict_json(r.stdout)
    got = {q["key"]: q for q in rep["primitives"]}
    assert r.exit_code == 4 and got[f"bend/{KEY}"]["max_rel"] < 1e-6
    assert got[f"wave/{KEY}"]["max_rel"] == pytest.approx(0.05, rel=1e-4)
    assert (got[f"wave/{KEY}"]["frame"], got[f"wave/{KEY}"]["vertex"]) == (7, 11)
    # -a names the one clip to compare; a clip that is not there is a usage error
    r = cli("compare", moved, ARM_GLB, "-a", "bend")
    assert r.exit_code == 0 and "wave" not in r.stdout
    r = cli("compare", every, ARM_GLB, "-a", "walk")
    assert r.exit_code == 2 and "'walk'" in r.stderr and "'bend', 'wave'" in r.stderr


def test_the_clip_an_npz_records_is_the_one_compared(tmp_path):
    wave = tmp_path / "wave.npz"
    assert cli("bake", ARM_GLB, "-o", wave, "-a", "wave", "-q").exit_code == 0  # the second clip
    assert cli("bake", ARM_GLB, "-o", tmp_path / "all.glb", "--all-animations", "-q").exit_code == 0
    assert cli("bake", ARM_GLB, "-o", tmp_path / "all.npz", "--all-animations", "-q").exit_code == 0
    for other in (ARM_GLB, tmp_path / "all.glb", tmp_path / "all.npz"):
        r = cli("compare", wave, other)
        assert r.exit_code == 0, (other, r.output)
    assert cli("compare", wave, ARM_GLB, "-a", "bend").exit_code == 4  # -a still evaluates another clip
    r = cli("compare", wave, ARM_GLB, "-a", "nope")
    assert r.exit_code == 2 and "nope" in r.stderr
    # a replay without the recorded clip: usage error naming it
    assert cli("bake", ARM_GLB, "-o", tmp_path / "bend.glb", "-a", "bend", "-q").exit_code == 0
    r = cli("compare", wave, tmp_path / "bend.glb")
    assert r.exit_code == 2 and "'wave'" in r.stderr and "'bend'" in r.stderr
    # -a between two bakes of one clip each selects nothing: refused
    r = cli("compare", wave, wave, "-a", "wave")
    assert r.exit_code == 2 and "one clip each" in r.stderr
    # a replay of one frame has no animation: its meshes are that frame
    assert cli("bake", ARM_GLB, "-o", tmp_path / "one.glb", "-a", "wave", "--times", "0.5", "-q").exit_code == 0
    assert cli("bake", ARM_GLB, "-o", tmp_path / "one.npz", "-a", "wave", "--times", "0.5", "-q").exit_code == 0
    assert cli("compare", tmp_path / "one.npz", tmp_path / "one.glb").exit_code == 0


def test_a_glb_without_the_clip_or_any_animation_is_a_usage_error(tmp_path):
    """A VAT's mesh.glb has no animation and records no clip (its motion is in the texture); a
    replay of one frame records the clip that frame is of: against another clip, or against
    the mesh.glb, the clip is not there (exit 2, one line naming it), as against a glTF of other
    clips."""
    from shared import one_line

    bend = tmp_path / "bend.npz"
    assert cli("bake", ARM_GLB, "-o", bend, "-a", "bend", "-q").exit_code == 0
    assert cli("bake", ARM_GLB, "-o", tmp_path / "vat", "-f", "vat", "-a", "bend", "-q").exit_code == 0
    assert cli("bake", ARM_GLB, "-o", tmp_path / "one.glb", "-a", "wave", "--times", "0.5", "-q").exit_code == 0
    for other, holds in ((tmp_path / "vat" / "mesh.glb", "its clips: none"),
                         (tmp_path / "one.glb", "it holds one frame of clip 'wave'")):
        for extra in ([], ["--json"]):
            r = cli("compare", bend, other, *extra)
            assert r.exit_code == 2 and r.stdout == "", (other, r.output)
            assert one_line(r) == f"error: {other.name} has no clip named 'bend' (the clip bend.npz holds); {holds}"
    one = tmp_path / "one.npz"  # the same clip's frame still compares with it
    assert cli("bake", ARM_GLB, "-o", one, "-a", "wave", "--times", "0.5", "-q").exit_code == 0
    assert cli("compare", one, tmp_path / "one.glb").exit_code == 0


@pytest.mark.parametrize("options, line", [
    (["--plot", "d.jpg"], "error: d.jpg: name the picture .png (an error map)"),
    (["--plot", "d.gif"], "error: d.gif: name the picture .png (an error map)"),
    (["--view", "top"], "error: --view does nothing without --plot: it is the view of --plot's picture"),
    (["-q", "--json"], "error: --json does nothing with --quiet: it prints nothing, the exit status says it all"),
])
def test_compare_options_that_would_do_nothing_or_the_wrong_thing_are_refused_first(arm, tmp_path, options, line):
    """Refused before anything is read (a missing SECOND is not reached), nothing written."""
    from shared import one_line

    for second in (arm, tmp_path / "missing.npz"):
        r = cli("compare", arm, second, *options, cwd=tmp_path)
        assert r.exit_code == 2 and one_line(r) == line and r.stdout == ""
    assert os.listdir(tmp_path) == ["a.npz"]


def test_plot_named_png_in_any_case_is_a_png(arm, tmp_path):
    from PIL import Image

    moved = members(arm)
    moved[f"{KEY}/positions"] = moved[f"{KEY}/positions"] + np.float32(0.01)
    other = save(tmp_path / "b.npz", moved)
    r = cli("compare", arm, other, "--plot", tmp_path / "D.PNG", "--view", "side", "-q")
    assert r.exit_code == 4 and r.output == ""
    with Image.open(tmp_path / "D.PNG") as im:
        assert im.format == "PNG"


def test_the_walk_of_the_character_is_compared_with_its_walk(tmp_path):
    from shared import require_shared

    src = os.path.join(require_shared(), "assets", "character", "character.gltf")
    assert cli("bake", src, "-a", "walk", "-o", tmp_path / "ch.npz", "-q").exit_code == 0
    r = cli("compare", tmp_path / "ch.npz", src)
    assert r.exit_code == 0, r.output


def test_preview_draws_an_npz_of_several_clips(tmp_path):
    pytest.importorskip("PIL")
    every = tmp_path / "all.npz"
    assert cli("bake", ARM_GLB, "-o", every, "--all-animations", "-q").exit_code == 0
    r = cli("preview", every, "-o", tmp_path / "sheet.png", "--frames", 3)
    assert r.exit_code == 0, r.output
    assert (tmp_path / "sheet.png").stat().st_size > 1000


# -- reports that say what was compared ---------------------------------------------------------------

def test_a_shape_mismatch_is_reported_once(arm, tmp_path):
    m = members(arm)
    short = save(tmp_path / "short.npz", {**m, f"{KEY}/positions": m[f"{KEY}/positions"][:, :50]})
    r = cli("compare", arm, short)
    lines = r.stdout.strip().splitlines()
    assert r.exit_code == 4 and len(lines) == 2, r.stdout
    assert "shapes differ" in lines[0] and "max 0" not in r.stdout and "NOT comparable" in lines[1]


def test_plot_of_bakes_that_cannot_be_compared_reports_and_exits_4(arm, tmp_path):
    pytest.importorskip("PIL")
    assert cli("bake", ARM_GLB, "-o", tmp_path / "five.npz", "-a", "bend", "--fps", 5, "-q").exit_code == 0
    m = members(arm)
    renamed = save(tmp_path / "other.npz", {"times": m["times"], "other/positions": m[f"{KEY}/positions"],
                                            "other/indices": m[f"{KEY}/indices"]})
    for other, said in ((tmp_path / "five.npz", "times differ"), (renamed, "only in the first")):
        r = run("compare", arm, other, "--plot", tmp_path / "d.png")
        assert r.returncode == 4, r.stderr
        assert said in r.stdout and "NOT comparable" in r.stdout
        assert "no primitive in common" not in r.stderr and said in r.stderr  # the warning says why
        assert not (tmp_path / "d.png").exists()


# -- bounded work -----------------------------------------------------------------------------------

def test_an_npz_zip_bomb_is_refused_before_it_is_read(arm, tmp_path):
    bomb = tmp_path / "bomb.npz"
    frames, vertices = 10, 12_000_000  # 1.44 GB of float32 zeros, deflated (fast, level 1) to about 6 MB
    head = {"descr": "<f4", "fortran_order": False, "shape": (frames, vertices, 3)}
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        with zf.open("times.npy", "w") as f:
            np.lib.format.write_array(f, np.arange(frames, dtype=np.float64) / 10)
        with zf.open(f"{KEY}/positions.npy", "w", force_zip64=True) as f:
            np.lib.format.write_array_header_1_0(f, head)
            zero = bytes(1 << 24)
            left = frames * vertices * 12
            while left:
                f.write(zero[: min(left, len(zero))])
                left -= min(left, len(zero))
    assert bomb.stat().st_size < 8_000_000
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    r = run("compare", bomb, arm, "--max-output-gb", 1)
    peak = (resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss - before) / 1024
    assert r.returncode == 1, r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith("error: bomb.npz: ") and "--max-output-gb" in line
    assert peak < 400, peak


# -- vertices paired by position and trajectory ---------------------------------------------------------

def welded_and_reordered(arm, tmp_path, seed=3):
    """The arm's NPZ with ten vertices doubled (a seam), and a copy with its vertices shuffled:
    (doubled NPZ, shuffled NPZ, shuffled positions, perm: shuffled vertex i is vertex perm[i])."""
    m = members(arm)
    p = m[f"{KEY}/positions"]
    doubled = save(tmp_path / "doubled.npz", {**m, f"{KEY}/positions": np.concatenate([p, p[:, :10]], axis=1)})
    perm = np.random.default_rng(seed).permutation(p.shape[1])
    return doubled, m, p[:, perm], perm


def test_match_pairs_welded_and_reordered_vertices(arm, tmp_path):
    doubled, m, shuffled, perm = welded_and_reordered(arm, tmp_path)
    other = save(tmp_path / "shuffled.npz", {**m, f"{KEY}/positions": shuffled})
    r = cli("compare", doubled, other)
    assert r.exit_code == 4 and "shapes differ, (11, 103, 3) vs (11, 93, 3)" in r.stdout
    for how in ("auto", "nearest"):
        r = cli("compare", doubled, other, "--match", how)
        assert r.exit_code == 0 and "max 0," in r.stdout, r.stdout
    # one vertex of the shuffled copy moved at one frame: found, by both its indices
    moved = shuffled.copy()
    d = diag(members(arm)[f"{KEY}/positions"])
    moved[6, 40] += [0.01 * d, 0, 0]
    rep = strict_json(cli("compare", doubled, save(tmp_path / "m.npz", {**m, f"{KEY}/positions": moved}),
                          "--match", "auto", "--json").stdout)
    (prim,) = rep["primitives"]
    assert not rep["ok"] and prim["max_rel"] == pytest.approx(0.01, rel=1e-3)
    assert (prim["frame"], prim["vertex_b"]) == (6, 40) and prim["vertex"] % 93 == perm[40]


def test_match_reports_what_it_cannot_pair(arm, tmp_path):
    doubled, m, shuffled, perm = welded_and_reordered(arm, tmp_path)
    gone = np.delete(shuffled, 5, axis=1)  # a vertex the second does not have
    r = cli("compare", doubled, save(tmp_path / "gone.npz", {**m, f"{KEY}/positions": gone}), "--match", "auto")
    assert r.exit_code == 4
    assert "vertices of the first have no vertex of the second within the tolerance" in r.stdout
    assert f"vertex {perm[5]} at" in r.stdout


def test_match_vertices_agrees_with_a_kd_tree():
    from scipy.spatial import cKDTree

    from gltfbake.inspect.compare import match_vertices

    rng = np.random.default_rng(7)
    b = rng.uniform(-1, 1, (4, 5000, 3))
    a = b[:, rng.permutation(5000)[:3000]] + rng.normal(0, 1e-5, (4, 3000, 3))
    radius = 1e-3
    got = match_vertices(a, b, radius)
    dist, want = cKDTree(b[0]).query(a[0], distance_upper_bound=radius)
    want[~np.isfinite(dist)] = -1
    assert np.array_equal(got, want)  # points this sparse: the nearest at rest is the one that moves alike
    far = a.copy()
    far[0, :10] += 0.5
    assert (match_vertices(far, b, radius)[:10] == -1).all()


def test_a_draco_file_moves_like_its_source(tmp_path):
    pytest.importorskip("DracoPy")
    from tools import compressed

    src = compressed(ARM_GLB, "draco", required=False)
    if src is None:
        pytest.skip("glTF-Transform (npm) is not installed")
    assert cli("bake", ARM_GLB, "-o", tmp_path / "a.npz", "-a", "bend", "-q").exit_code == 0
    assert cli("compare", tmp_path / "a.npz", src).exit_code == 4  # Draco reorders the vertices
    r = cli("compare", tmp_path / "a.npz", src, "--match", "nearest", "--json")
    rep = strict_json(r.stdout)
    assert r.exit_code == 0 and rep["max_rel"] < 1e-4, r.stdout  # 14-bit quantised positions


# -- pictures ---------------------------------------------------------------------------------------

def box_npz(path, worst):
    """A box [-1, 1]^3 at two times; its second copy moves corner ``worst`` straight back (-z)."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float32)
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = np.array([t for a, b, c, d in faces for t in ((a, b, c), (a, c, d))], np.uint32)
    p = np.stack([corners, corners])
    save(path, {"times": np.array([0.0, 1.0]), "box/positions": p, "box/indices": tris})
    q = p.copy()
    q[1, worst] += [0, 0, -0.05]
    other = str(path).replace(".npz", "_moved.npz")
    save(other, {"times": np.array([0.0, 1.0]), "box/positions": q, "box/indices": tris})
    return other


def test_plot_shows_the_worst_vertex(tmp_path):
    pytest.importorskip("PIL")
    cv2 = pytest.importorskip("cv2")
    worst = 4  # (1, -1, -1): behind the box seen from the front, on the face the side view sees
    other = box_npz(tmp_path / "box.npz", worst)

    def yellow(view):
        out = tmp_path / f"{view}.png"
        r = cli("compare", tmp_path / "box.npz", other, "--plot", out, "--view", view)
        assert r.exit_code == 4, r.output
        img = cv2.imread(str(out), cv2.IMREAD_COLOR)[..., ::-1].astype(int)
        body = img[40:500, 10:470]  # the drawing (460 pixels square at (10, 40)), not the colour bar
        return int(((body[..., 0] > 180) & (body[..., 1] > 180) & (body[..., 2] < 120)).sum())

    assert yellow("front") == 0  # the corner is hidden there
    assert yellow("side") > 20 and yellow("auto") == yellow("side")


def test_golden_mismatch_makes_its_picture_folder_and_names_the_paths(tmp_path, monkeypatch):
    pytest.importorskip("PIL")
    from gltfbake.testing import GoldenMismatch, assert_bake_matches

    monkeypatch.chdir(tmp_path)
    assert_bake_matches(ARM_GLB, "g.npz", animation="bend", fps=10, update=True)
    folder = tmp_path / "pictures" / "new"
    monkeypatch.setenv("GLTFBAKE_DIFF_DIR", str(folder))
    with pytest.raises(GoldenMismatch) as info:
        assert_bake_matches(ARM_GLB, "g.npz", animation="bend", fps=10, skinning="dqs")
    msg = str(info.value)
    assert f"g.npz (resolved to {tmp_path / 'g.npz'} from the working folder {tmp_path})" in msg
    assert f"picture of the difference: {folder / 'gltfbake-diff-g.png'}" in msg
    assert (folder / "gltfbake-diff-g.png").is_file()
    with pytest.raises(GoldenMismatch) as info:
        assert_bake_matches(ARM_GLB, "nope/g.npz", animation="bend", fps=10)
    assert str(tmp_path / "nope" / "g.npz") in str(info.value) and ARM_GLB in str(info.value)


def test_match_pairs_a_primitive_a_rewriter_renumbered(arm, tmp_path):
    m = members(arm)
    renamed = save(tmp_path / "renamed.npz", {"times": m["times"], "node0_mesh0_prim0/positions": m[f"{KEY}/positions"],
                                              "node0_mesh0_prim0/indices": m[f"{KEY}/indices"]})
    assert cli("compare", arm, renamed).exit_code == 4  # by key: nothing in common
    r = cli("compare", arm, renamed, "--match", "auto")
    assert r.exit_code == 0, r.stdout
    assert f"note {KEY}: paired with node0_mesh0_prim0 of the second" in r.stdout


def test_a_gltfpack_file_moves_like_its_source_within_its_quantisation(tmp_path):
    from tools import compressed

    src = compressed(ARM_GLB, "gltfpack-c", required=False)
    if src is None:
        pytest.skip("gltfpack (npm) is not installed")
    assert cli("bake", ARM_GLB, "-o", tmp_path / "a.npz", "-a", "bend", "-q").exit_code == 0
    assert cli("compare", tmp_path / "a.npz", src).exit_code == 4  # renumbered nodes, reordered vertices
    rep = strict_json(cli("compare", tmp_path / "a.npz", src, "--match", "nearest", "--json").stdout)
    # gltfpack's 14-bit positions: half a step of the 3-unit extent is 9e-5 units, 2.3e-5 of the diagonal,
    # the skinned result a few steps at most
    assert rep["problems"] == [] and 1e-6 < rep["max_rel"] < 5e-4, rep


def test_plot_of_fox_shows_its_worst_vertex(tmp_path):
    pytest.importorskip("PIL")
    cv2 = pytest.importorskip("cv2")
    from shared import asset_file

    fox = asset_file("Fox")
    assert cli("bake", fox, "-o", tmp_path / "lbs.npz", "-a", "Run", "-q").exit_code == 0
    assert cli("bake", fox, "-o", tmp_path / "dqs.npz", "-a", "Run", "--skinning", "dqs", "-q").exit_code == 0
    counts = {}
    for view in ("front", "auto"):
        out = tmp_path / f"{view}.png"
        assert cli("compare", tmp_path / "lbs.npz", tmp_path / "dqs.npz", "--plot", out, "--view", view).exit_code == 4
        body = cv2.imread(str(out), cv2.IMREAD_COLOR)[40:500, 10:470, ::-1].astype(int)
        counts[view] = int(((body[..., 0] > 180) & (body[..., 1] > 180) & (body[..., 2] < 120)).sum())
    assert counts["front"] == 0 and counts["auto"] > 0, counts  # hidden behind the body from the front


def test_compare_plot_reads_the_source_once(tmp_path, monkeypatch):
    """The picture's guard (never over a file the source reads) and the comparison share one load."""
    pytest.importorskip("PIL")
    from gltfbake import api
    from gltfbake.gltf import document

    cli("bake", ARM_GLB, "-o", tmp_path / "a.npz", "--fps", 5)
    calls = []
    real = document.load_document

    def counted(*a, **k):
        calls.append(a)
        return real(*a, **k)

    monkeypatch.setattr(api, "load_document", counted)  # (gltfbake.load's own name for it)
    monkeypatch.setattr(document, "load_document", counted)
    r = cli("compare", tmp_path / "a.npz", ARM_GLB, "--plot", tmp_path / "d.png")
    assert r.exit_code == 0, r.stderr
    assert len(calls) == 1 and (tmp_path / "d.png").is_file()


def test_compare_exit_codes_and_json(tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    cli("bake", ARM, "-o", a, "--fps", 10)
    cli("bake", ARM, "-o", tmp_path / "a.glb", "--fps", 10)
    r = cli("compare", a, tmp_path / "a.glb", "--json")
    rep = json.loads(r.stdout)
    assert r.exit_code == 0 and rep["ok"] and rep["max_rel"] < 1e-6
    with np.load(a) as d:
        m = {k: d[k] for k in d.files}
    m["node3_mesh0_prim0/positions"][4, 7] += [0.04, 0.0, 0.0]
    np.savez(b, **m)
    r = cli("compare", a, b)
    assert r.exit_code == 4
    assert "FAIL node3_mesh0_prim0: max 0.01" in r.stdout and "worst at frame 4 (t = 0.4 s), vertex 7" in r.stdout
    assert cli("compare", a, b, "--tolerance", "0.02").exit_code == 0


def test_as_many_samples_at_other_times_say_where_they_part(tmp_path):
    """Two 5-frame bakes of different clips said 'times differ: 5 vs 5 samples'."""
    for clip in ("bend", "wave"):
        assert cli("bake", ARM, "-o", tmp_path / f"{clip}.npz", "-a", clip, "--frames", "5").returncode == 0
    r = cli("compare", tmp_path / "bend.npz", tmp_path / "wave.npz")
    assert r.returncode == 4 and "times differ from sample 1 on (4 of 5): 0.25 s vs 0.5 s" in r.stdout, r.stdout
