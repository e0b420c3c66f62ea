"""Compact morph-target replays: smaller files that three.js plays back within the
asked tolerance of the full bake at every baked time, clean for the Khronos glTF-Validator; a fixed
--basis that misses the tolerance warns with the error three.js plays."""
import dataclasses
import os

import numpy as np
import pytest

from shared import ARM_GLB, TWIST, asset_file, diag, full_disk, invoke, read_gltf, shared_dir
from shared import invoke as cli
from tools import three_bake, validate


def glb_json(path) -> dict:
    return read_gltf(path)[0]


def check_playback(tmp_path, glb, ref_npz, tolerance, clips):
    """three.js plays every clip of ``glb`` at the NPZ's times: within ``tolerance`` of the
    diagonal for every primitive, frame and vertex."""
    doc = glb_json(glb)
    worst = 0.0
    with np.load(ref_npz) as d:
        for ci, clip in enumerate(clips):
            prefix = f"{clip}/" if clip else ""
            times = d[prefix + "times"]
            played = three_bake(glb, tmp_path / f"three{ci}", times, animation=ci)
            for node_index, node in enumerate(doc["nodes"]):
                key = doc["meshes"][node["mesh"]]["extras"]["gltfbake"]["source"]
                want = d[f"{prefix}{key}/positions"]
                got = played[f"node{node_index}_mesh{node['mesh']}_prim0"]
                err = float(np.abs(got - want).max()) / diag(want)
                worst = max(worst, err)
                assert err <= tolerance, (clip, key, err)
    return worst


def test_fox_all_clips_at_1e_4_is_a_quarter_of_the_exact_replay(tmp_path):
    if not shared_dir():
        pytest.skip("../shared (the third-party assets) is not beside this clone")
    fox = asset_file("Fox")
    exact, small = tmp_path / "exact.glb", tmp_path / "small.glb"
    assert cli("bake", fox, "-o", exact, "--all-animations", "-q").returncode == 0
    r = cli("bake", fox, "-o", small, "--all-animations", "--tolerance", "1e-4")
    assert r.returncode == 0, r.stderr
    assert "compact replay: kept" in r.stderr and "of the exact replay" in r.stderr
    assert os.path.getsize(small) <= 0.25 * os.path.getsize(exact), (os.path.getsize(small), os.path.getsize(exact))
    (report,) = validate(small)
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, report["issues"]["messages"][:5]
    doc = glb_json(small)
    extras = doc["asset"]["extras"]["gltfbake"]["compact"]
    assert extras["max_position_error"] <= 1e-4
    if extras["quantised"]:
        assert doc["extensionsRequired"] == ["KHR_mesh_quantization"] and "KHR_mesh_quantization" in doc["extensionsUsed"]
    assert cli("bake", fox, "-o", tmp_path / "ref.npz", "--all-animations", "-q").returncode == 0
    worst = check_playback(tmp_path, small, tmp_path / "ref.npz", 1e-4, ["Survey", "Walk", "Run"])
    assert worst > 0  # a compact replay is not the exact one: the comparison measured something


@pytest.mark.parametrize("basis", ["frames", "3", "auto"])
def test_basis_modes_play_back_within_the_tolerance(tmp_path, basis):
    out = tmp_path / "a.glb"
    r = cli("bake", ARM_GLB, "-o", out, "-a", "bend", "--tolerance", "1e-2", "--basis", basis)
    assert r.returncode == 0, r.stderr
    (report,) = validate(out)
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, report["issues"]["messages"][:5]
    doc = glb_json(out)
    targets = len(doc["meshes"][0]["primitives"][0]["targets"])
    compact = doc["asset"]["extras"]["gltfbake"]["compact"]
    if basis == "3":
        assert targets == 3  # a fixed K is kept even where it misses the tolerance: it is then reported
    else:
        assert compact["max_position_error"] <= 1e-2
        assert cli("bake", ARM_GLB, "-o", tmp_path / "ref.npz", "-a", "bend", "-q").returncode == 0
        check_playback(tmp_path, out, tmp_path / "ref.npz", 1e-2, [None])
    if basis == "frames":
        assert targets == compact["frames_kept"] < compact["frames_baked"]  # the smooth bend needs few frames


def test_normals_are_fitted_and_their_error_reported(tmp_path):
    """Normal targets share the positions' weights: one target per kept frame reproduces the
    normals at the keys, a small shared basis (fitted by least squares) only approximately; the
    report says how far, measured against three.js's playback of the file."""
    import gltfbake

    ref = gltfbake.bake(gltfbake.load(TWIST), fps=30).result()
    (key,) = ref.primitives
    for basis in ("frames", "auto"):
        out = tmp_path / f"{basis}.glb"
        r = cli("bake", TWIST, "-o", out, "--tolerance", "1e-2", "--basis", basis)
        assert r.returncode == 0, r.stderr
        doc = glb_json(out)
        compact = doc["asset"]["extras"]["gltfbake"]["compact"]
        assert "NORMAL" in doc["meshes"][0]["primitives"][0]["targets"][0]
        from tools import three_bake_normals

        played = three_bake_normals(out, tmp_path / f"three-{basis}", ref.times)
        n = played["node0_mesh0_prim0"]
        want = ref[key].normals
        cos = np.clip(np.sum(n * want, -1) / np.linalg.norm(n, axis=-1) / np.linalg.norm(want, axis=-1), -1, 1)
        measured = float(np.degrees(np.arccos(cos)).max())
        assert measured <= compact["max_normal_error_degrees"] + 0.1, (basis, measured, compact)


def test_without_tolerance_the_replay_is_the_exact_one(tmp_path):
    a, b = tmp_path / "a.glb", tmp_path / "b.glb"
    assert cli("bake", ARM_GLB, "-o", a, "-q").returncode == 0
    assert "compact" not in glb_json(a)["asset"]["extras"]["gltfbake"]
    r = cli("bake", ARM_GLB, "-o", b, "-q", "--basis", "auto")  # a basis shapes compact replays only
    assert r.returncode == 2 and r.stderr.startswith("error: --basis does nothing without --tolerance")
    assert not b.exists()
    r = cli("bake", ARM_GLB, "-o", tmp_path / "c.glb", "--tolerance", "1e-3", "--interpolation", "step")
    assert r.returncode == 2 and "linearly" in r.stderr
    assert cli("bake", ARM_GLB, "-o", tmp_path / "d.glb", "--tolerance", "0").returncode == 2
    assert cli("bake", ARM_GLB, "-o", tmp_path / "d.glb", "--tolerance", "1e-3", "--basis", "x").returncode == 2


def test_a_tolerance_that_allows_everything_keeps_the_first_frame(tmp_path):
    out = tmp_path / "c.glb"
    r = cli("bake", ARM_GLB, "-o", out, "--tolerance", "1e300")
    assert r.returncode == 0, r.stderr
    compact = glb_json(out)["asset"]["extras"]["gltfbake"]["compact"]
    assert compact["frames_kept"] == 2 and max(compact["targets"].values()) == 0
    (report,) = validate(out)
    assert report["issues"]["numErrors"] == 0
    r = cli("bake", ARM_GLB, "-o", tmp_path / "d.glb", "--tolerance", "1e-300")
    assert r.returncode == 2 and r.stderr.startswith("error: no compact replay") and not (tmp_path / "d.glb").exists()


def test_mixed_8_and_16_bit_targets_validate_and_play_back(tmp_path):
    """A generated rig whose compact replay mixes 8- and 16-bit position targets and 8-bit,
    16-bit and float normal targets: clean for the validator, within D in three.js, and its
    normals as three.js plays them within the reported error."""
    from gltfbake.samples import scalable_rig
    from tools import three_bake_normals

    rig = tmp_path / "rig.glb"
    scalable_rig(3000, 8, 4, 2.0).save(rig)
    out = tmp_path / "c.glb"
    r = cli("bake", rig, "-o", out, "--tolerance", "1e-3")
    assert r.returncode == 0, r.stderr
    compact = glb_json(out)["asset"]["extras"]["gltfbake"]["compact"]
    assert compact["position_targets"].get("int8") and compact["position_targets"].get("int16"), compact
    assert set(compact["normal_targets"]) & {"int8", "int16"}, compact
    (report,) = validate(out)
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, report["issues"]["messages"][:5]
    assert cli("bake", rig, "-o", tmp_path / "ref.npz", "-q").returncode == 0
    check_playback(tmp_path, out, tmp_path / "ref.npz", 1e-3, [None])
    with np.load(tmp_path / "ref.npz") as d:
        times, (key,) = d["times"], [k[:-len("/normals")] for k in d.files if k.endswith("/normals")]
        want = d[f"{key}/normals"]
    n = three_bake_normals(out, tmp_path / "three-n", times)["node0_mesh0_prim0"]
    cos = np.clip(np.sum(n * want, -1) / np.linalg.norm(n, axis=-1) / np.linalg.norm(want, axis=-1), -1, 1)
    assert float(np.degrees(np.arccos(cos)).max()) <= compact["max_normal_error_degrees"] + 0.1


def test_regions_are_sparse_targets_smaller_than_one_basis_and_play_back(tmp_path):
    """``auto`` gives each region of a skinned grid its own basis, stored as sparse targets (one
    increasing index list per region, shared by its targets); ``global`` one dense basis.  Both
    play back in three.js within D; the regional file is the smaller; every vertex belongs to
    exactly one region."""
    from gltfbake.samples import scalable_rig

    rig = tmp_path / "rig.glb"
    scalable_rig(4000, 16, 4, 2.0).save(rig)
    assert cli("bake", rig, "-o", tmp_path / "ref.npz", "-q").returncode == 0
    sizes = {}
    for basis in ("auto", "global"):
        out = tmp_path / f"{basis}.glb"
        r = cli("bake", rig, "-o", out, "--tolerance", "1e-3", "--basis", basis)
        assert r.returncode == 0, r.stderr
        sizes[basis] = os.path.getsize(out)
        (report,) = validate(out)
        assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, \
            report["issues"]["messages"][:5]
        check_playback(tmp_path, out, tmp_path / "ref.npz", 1e-3, [None])
        doc, blob = read_gltf(out)
        (regions,) = doc["asset"]["extras"]["gltfbake"]["compact"]["regions"].values()
        targets = doc["meshes"][0]["primitives"][0]["targets"]
        accessors = [doc["accessors"][t["POSITION"]] for t in targets]
        if basis == "global":
            assert regions == 1 and not any("sparse" in a for a in accessors)
            continue
        assert regions > 1 and all("sparse" in a and "bufferView" not in a for a in accessors)
        views = doc["bufferViews"]
        owner = np.zeros(accessors[0]["count"], int)
        for view in sorted({a["sparse"]["indices"]["bufferView"] for a in accessors}):
            users = [a for a in accessors if a["sparse"]["indices"]["bufferView"] == view]
            (comp,) = {a["sparse"]["indices"]["componentType"] for a in users}
            idx = np.frombuffer(blob, {5123: "<u2", 5125: "<u4"}[comp], users[0]["sparse"]["count"],
                                views[view].get("byteOffset", 0))
            assert np.all(np.diff(idx.astype(np.int64)) > 0)  # the spec: strictly increasing
            owner[idx] += 1
        assert np.all(owner == 1)  # the regions cover the mesh once
    assert sizes["auto"] < sizes["global"], sizes


def test_compact_bytes_do_not_depend_on_the_thread_count(tmp_path):
    """The plan's tasks run on the kernel's pool with BLAS at one thread, so one or two
    threads write the same file."""
    from gltfbake.samples import scalable_rig

    rig = tmp_path / "rig.glb"
    scalable_rig(4000, 16, 4, 2.0).save(rig)
    out = {}
    for threads in ("1", "2"):
        out[threads] = tmp_path / f"t{threads}.glb"
        r = cli("bake", rig, "-o", out[threads], "--tolerance", "1e-3", env={"GLTFBAKE_THREADS": threads})
        assert r.returncode == 0, r.stderr
    assert out["1"].read_bytes() == out["2"].read_bytes()


def _low_rank_motion(rng, frames=40, vertices=300, rank=12):
    """Positions [F, V, 3] and unit normals moving in ``rank`` ways, plus a little noise."""
    modes = rng.normal(size=(rank, vertices * 3)) * np.geomspace(1, 1e-3, rank)[:, None]
    coef = rng.normal(size=(frames, rank))
    pos = (coef @ modes + 1e-5 * rng.normal(size=(frames, vertices * 3))).reshape(frames, vertices, 3)
    nrm = rng.normal(size=(frames, vertices, 3))
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    return pos.astype(np.float32), nrm.astype(np.float32)


def test_deltas_tiles_are_the_deltas_numpy_computes():
    """The passes read the deltas tile by tile from the bake, never stored whole: every tile,
    point lookup and the Gram matrix against the deltas built in one numpy expression, at kept
    frames that are not a contiguous run."""
    from gltfbake.compact.svd import Deltas

    pos, nrm = _low_rank_motion(np.random.default_rng(3))
    kept, a, b, scale = [0, 3, 4, 9, 17, 39], 20, 270, 7.5
    want = np.concatenate([(pos[kept, a:b] - pos[kept[0], a:b]).reshape(len(kept), -1),
                           ((nrm[kept, a:b] - nrm[kept[0], a:b]) * np.float32(scale)).reshape(len(kept), -1)], 1)
    x = Deltas(pos, nrm, kept, a, b, scale)
    assert x.shape == want.shape
    spans = x.spans(96)
    assert spans[0][0] == 0 and spans[-1][1] == want.shape[1] and all(s[1] == t[0] for s, t in zip(spans, spans[1:]))
    assert all(c1 <= 3 * (b - a) or c0 >= 3 * (b - a) for c0, c1 in spans)  # none across the positions' end
    got = np.concatenate([np.concatenate([x.tile(f0, f0 + 4, c0, c1) for f0 in range(0, len(kept), 4)])
                          for c0, c1 in spans], 1)
    assert got.tobytes() == want.astype(np.float32).tobytes()
    f, c = np.array([[0], [5], [2]]), np.array([[1, 2, 749, 750, 1499]])
    np.testing.assert_array_equal(x.at(f, c), want[f, c])
    # the Gram: the positions' products summed in float64 (a float32 sum is off by ~1e-7), the
    # scaled normals' in float32 (see Deltas.gram)
    half, w64 = 3 * (b - a), want.astype(np.float64)
    g_pos, g_nrm = w64[:, :half] @ w64[:, :half].T, w64[:, half:] @ w64[:, half:].T
    np.testing.assert_allclose(Deltas(pos, None, kept, a, b, scale).gram(), g_pos, rtol=1e-12)
    np.testing.assert_allclose(x.gram() - g_pos, g_nrm, rtol=0, atol=1e-6 * np.abs(g_nrm).max())
    contiguous = Deltas(pos, nrm, list(range(5, 30)), a, b, scale)
    assert isinstance(contiguous.rows, slice)
    np.testing.assert_array_equal(contiguous.tile(2, 9, 0, 30), (pos[7:14, a:a + 10] - pos[5, a:a + 10]).reshape(7, 30))
    np.testing.assert_array_equal(contiguous.at(np.array([[0], [24]]), np.array([[0, 5]])),
                                  (pos[[[5], [29]], a + np.array([[0, 1]]), [[0, 2]]] - pos[5, a + np.array([0, 1]), [0, 2]]))


@pytest.mark.parametrize("tiles", ["all frames", "blocks of frames"])
@pytest.mark.parametrize("hint", [None, 1, 6, 11, 30])
def test_the_k_search_finds_the_k_a_brute_force_finds(hint, tiles, monkeypatch):
    """The watch-list search against every K tried with numpy's own SVD (float64): the
    smallest K whose residual is within the budget at every vertex of every frame, whatever
    the hint (too low, right, too high, none), with tiles of every frame (the singular vectors
    made inside the passes) or of 16 frames (made before each pass)."""
    from gltfbake.compact import svd
    from gltfbake.compact.svd import Deltas, Residuals

    if tiles == "blocks of frames":
        monkeypatch.setattr(svd, "FUSED_FRAMES", 0)
        monkeypatch.setattr(svd, "TILE", (16, 96))

    pos, _ = _low_rank_motion(np.random.default_rng(4))
    kept = list(range(len(pos)))
    x = (pos - pos[0]).reshape(len(pos), -1).astype(np.float64)
    u, sv, vt = np.linalg.svd(x, full_matrices=False)
    errs = [float(np.linalg.norm((x - (u[:, :k] * sv[:k]) @ vt[:k]).reshape(len(x), -1, 3), axis=-1).max())
            for k in range(len(sv) + 1)]
    for k_true in (3, 7, 10):  # a budget half-way between K - 1 and K: rounding cannot move the answer
        assert errs[k_true] < 0.7 * errs[k_true - 1]
        budget = 0.5 * (errs[k_true] + errs[k_true - 1])
        want = min(k for k, e in enumerate(errs) if e <= budget)
        res = Residuals(Deltas(pos, None, kept, 0, pos.shape[1], 1.0))
        assert res.smallest_k(budget, hint) == want == k_true


def test_the_leading_eigenpairs_are_scipys_and_the_same_every_time(monkeypatch):
    """svd.leading against scipy's eigh of the subset wanted, on a Gram matrix of a decaying
    spectrum (as a region's is): the same leading eigenvalues, vectors spanning the same
    subspace, orthonormal; the same bytes on a second call (a seeded start); all of them when
    that many are wanted (numpy's whole eigh)."""
    from scipy.linalg import eigh

    from gltfbake.compact import svd
    from gltfbake.compact.svd import leading

    monkeypatch.setattr(svd, "WHOLE", (0.4, 0))  # (300 frames: else all of them, as cheap)
    rng = np.random.default_rng(7)
    q = np.linalg.qr(rng.standard_normal((300, 300)))[0]
    gram = (q * (10.0 ** -np.linspace(0, 12, 300))) @ q.T
    evals, vecs, whole = leading(gram, 20)
    want_vals, want_vecs = eigh(gram, subset_by_index=(280, 299))
    want_vals, want_vecs = want_vals[::-1], want_vecs[:, ::-1]
    assert not whole and vecs.shape == (300, 20)
    # Ritz values: none above its eigenvalue; the first ones exact, the last few close
    assert np.all(evals <= want_vals * (1 + 1e-12))
    np.testing.assert_allclose(evals[:5], want_vals[:5], rtol=1e-8)
    np.testing.assert_allclose(evals, want_vals, rtol=1e-3)
    np.testing.assert_allclose(vecs.T @ vecs, np.eye(20), atol=1e-12)
    np.testing.assert_allclose(np.abs(vecs[:, :5].T @ want_vecs[:, :5]), np.eye(5), atol=1e-6)
    again = leading(gram, 20)
    assert again[0].tobytes() == evals.tobytes() and again[1].tobytes() == vecs.tobytes()
    evals, vecs, whole = leading(gram, 200)
    assert whole and len(evals) == 300
    np.testing.assert_allclose(evals[:20], want_vals, rtol=1e-9)


def test_a_search_short_of_vectors_finds_more_and_the_same_targets(tmp_path, monkeypatch):
    """A region's search starts with its estimated K's worth of leading vectors (and some);
    made to start with one, it finds twice as many until its K is within them, and the plan
    has the targets of the normal search."""
    from gltfbake import Bake
    from gltfbake.compact import plan as compact
    from gltfbake.compact import svd

    asset, want = _small_rig_and_its_plan(tmp_path)
    counts = []
    real_init = compact.Residuals.__init__

    def init(self, *args, count=None, **kw):
        counts.append(count)
        real_init(self, *args, count=count, **kw)

    monkeypatch.setattr(compact, "LEADING", (1, 0.0))
    monkeypatch.setattr(svd, "OVERSAMPLE", 2)  # (the rig's 31 frames: else all of them at once)
    monkeypatch.setattr(svd, "WHOLE", (0.4, 0))
    monkeypatch.setattr(compact.Residuals, "__init__", init)
    got = compact.plan([(None, Bake(asset))], 1e-3)
    (key,) = want.prims
    regions_ = len(got.prims[key].regions)
    assert counts.count(1) == regions_ and {2, 4, 8} <= set(counts) and got.max_error <= 1e-3
    assert got.prims[key].targets == want.prims[key].targets


def _small_rig_and_its_plan(tmp_path):
    """(a 3,000-vertex rig with normals, its compact plan at 1e-3 as the search makes it)."""
    import gltfbake
    from gltfbake import Bake
    from gltfbake.samples import scalable_rig
    from gltfbake.compact import plan as compact

    scalable_rig(3000, 16, 4, 1.0).save(tmp_path / "rig.glb")
    asset = gltfbake.load(tmp_path / "rig.glb")
    return asset, compact.plan([(None, Bake(asset))], 1e-3)


def test_one_candidate_is_built_as_it_is_searched_and_writes_what_kept_vectors_would(tmp_path, monkeypatch):
    """One kept-frame set (nothing to estimate between): each region is built as soon as its
    basis is found, so the vectors of all regions are never in memory at once, and _build
    (which takes them all) is not called.  Made to miss once, the general path builds the
    same file from kept vectors: the same targets, encodings and weights, byte for byte."""
    from gltfbake import Bake
    from gltfbake.compact import plan as compact

    general = []
    real_build, real_assemble = compact._build, compact._assemble
    monkeypatch.setattr(compact, "_build", lambda *a, **k: general.append(1) or real_build(*a, **k))
    asset, want = _small_rig_and_its_plan(tmp_path)
    assert not general and want.max_error <= 1e-3
    assembled = []

    def assemble(*args, **kw):
        result = real_assemble(*args, **kw)
        assembled.append(1)
        return dataclasses.replace(result, max_error=np.inf) if len(assembled) == 1 else result

    monkeypatch.setattr(compact, "_assemble", assemble)
    got = compact.plan([(None, Bake(asset))], 1e-3)
    assert general and got.max_error == want.max_error
    (key,) = want.prims
    w, g = want.prims[key], got.prims[key]
    assert w.weights.tobytes() == g.weights.tobytes() and len(w.regions) == len(g.regions) > 1
    for a, b in zip(w.regions, g.regions):
        assert a.encodings == b.encodings and a.normal_encodings == b.normal_encodings
        assert all(x.tobytes() == y.tobytes() for x, y in zip(a.targets, b.targets))
        assert all(x.tobytes() == y.tobytes() for x, y in zip(a.normal_targets, b.normal_targets) if x is not None)


def _region_builds(monkeypatch, compact, change=None) -> list:
    """Every region build of the streamed path, as (its error, its normal error), appended as
    they are made; ``change(built, i)`` may replace the i-th build's result."""
    builds: list = []
    real_builder = compact._builder

    def builder(*args, **kw):
        region = real_builder(*args, **kw)

        def made(*a, **k):
            built = region(*a, **k)
            built = built if change is None else change(built, len(builds))
            builds.append((built.error, built.normal_error))
            return built
        return made

    monkeypatch.setattr(compact, "_builder", builder)
    return builds


def test_an_unmeasured_k_that_misses_is_searched_again(tmp_path, monkeypatch):
    """Regions take the lower bound after a missed pass as K, unmeasured, since the build is
    measured anyway; a region whose build misses D is searched on to a measured K and built
    again (that region alone, from the search it has).  With a first pass far short of K and a
    lower bound that proves nothing (K = the miss + 1) the first build must miss, and the file
    must still be within D with the targets of the normal search."""
    from gltfbake import Bake
    from gltfbake.compact import plan as compact

    asset, want = _small_rig_and_its_plan(tmp_path)
    real_search = compact.Residuals.smallest_k
    verifies = []

    def search(self, budget, hint=None, verify=True):  # (a first pass far short of K)
        verifies.append(verify)
        return real_search(self, budget, None if hint is None else max(1, hint // 3), verify)

    monkeypatch.setattr(compact.Residuals, "smallest_k", search)
    monkeypatch.setattr(compact.Residuals, "_lower_bound", lambda self, lo, hi, budget: lo + 1)
    builds = _region_builds(monkeypatch, compact)
    got = compact.plan([(None, Bake(asset))], 1e-3)
    # (one search per region, unmeasured, and a measured one for each region that missed)
    regions_ = len(got.prims[next(iter(got.prims))].regions)
    assert builds[0][0] > 1e-3 and verifies.count(False) == regions_ and True in verifies
    assert len(builds) == regions_ + verifies.count(True) and got.max_error <= 1e-3
    (key,) = want.prims
    assert got.prims[key].targets == want.prims[key].targets


def test_an_unmeasured_k_whose_normals_miss_their_bound_is_searched_again(tmp_path, monkeypatch):
    """The build measures positions against D; the normals' bound (NORMAL_FIT plus the
    rounding, in degrees) is what only a measured search holds, so a region whose unmeasured
    build is over it is searched again too.  Here every search is taken as unmeasured and each
    region's first build is made to report normals off by 30 degrees."""
    from gltfbake import Bake
    from gltfbake.compact import plan as compact

    asset, want = _small_rig_and_its_plan(tmp_path)
    real_search = compact.Residuals.smallest_k
    verifies = []

    def search(self, budget, hint=None, verify=True):
        verifies.append(verify)
        k = real_search(self, budget, hint, verify)
        self.verified = verify  # (as if its last pass missed)
        return k

    seen: set = set()

    def change(built, i):
        region = (built.targets.vertices, None if built.targets.indices is None else int(built.targets.indices[0]))
        first = region not in seen
        seen.add(region)
        return built._replace(normal_error=30.0) if first else built

    monkeypatch.setattr(compact.Residuals, "smallest_k", search)
    builds = _region_builds(monkeypatch, compact, change)
    got = compact.plan([(None, Bake(asset))], 1e-3)
    regions_ = len(got.prims[next(iter(got.prims))].regions)
    assert regions_ > 1 and verifies.count(False) == verifies.count(True) == regions_
    assert [b[1] for b in builds].count(30.0) == regions_ and len(builds) == 2 * regions_
    assert got.max_normal_error <= compact.NORMAL_LIMIT and got.max_error <= 1e-3
    assert want.max_normal_error <= compact.NORMAL_LIMIT


def test_region_tree_cuts_at_medians_across_the_longest_side():
    from gltfbake.compact import regions

    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(0, 10, 300), rng.uniform(0, 1, 300), np.zeros(300)])
    order, root = regions.tree(pts, min_size=32, max_depth=6)
    assert sorted(order.tolist()) == list(range(300))
    left, right = root.children
    assert (left.start, left.stop, right.start, right.stop) == (0, 150, 150, 300)
    # the first cut is across x (the long side): every left vertex is left of every right one
    assert pts[order[:150], 0].max() <= pts[order[150:], 0].min()
    def leaves(node):
        return [node] if not node.children else [leaf for c in node.children for leaf in leaves(c)]

    sizes = [leaf.size for leaf in leaves(root)]
    assert sum(sizes) == 300 and min(sizes) >= 32 and max(sizes) < 64
    assert regions.pruned(root, 1).children[0].children == ()


def test_misuse_of_a_compact_replay_is_one_line_and_leaves_nothing(tmp_path):
    """Into its own input, onto a full disk: one line, the documented exit code, nothing left;
    a second run into the same output writes the same bytes."""
    src = tmp_path / "arm.glb"
    original = open(ARM_GLB, "rb").read()
    src.write_bytes(original)
    r = cli("bake", src, "-o", src, "--tolerance", "1e-3")
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1 and src.read_bytes() == original
    out = tmp_path / "c.glb"
    assert cli("bake", src, "-o", out, "--tolerance", "1e-3", "-q").returncode == 0
    first = out.read_bytes()
    assert cli("bake", src, "-o", out, "--tolerance", "1e-3", "-q").returncode == 0 and out.read_bytes() == first
    with full_disk(tmp_path / "full", "8k") as full:
        r = cli("bake", src, "-o", full / "c.glb", "--tolerance", "1e-3")
        assert r.returncode == 3 and len(r.stderr.splitlines()) == 1, r.stderr
        assert os.listdir(full) == []


def test_the_writer_reports_what_the_file_holds_and_the_error_three_js_plays(tmp_path):
    """``write`` returns a report whose compact part is the file's own extras, field for field;
    a fixed K too small for the tolerance is still written, and the error it reports, over the
    tolerance, is the one three.js's playback of the file shows (what a caller warns on)."""
    import gltfbake
    from gltfbake import Bake
    from gltfbake.formats import write

    job = Bake(gltfbake.load(ARM_GLB), animation="bend")
    out = tmp_path / "k1.glb"
    with pytest.warns(gltfbake.GltfWarning, match="a basis of 1 target replays within"):
        info = write(job, out, tolerance=1e-4, basis="1")
    doc = glb_json(out)
    assert info.compact.to_json() == doc["asset"]["extras"]["gltfbake"]["compact"]
    assert info.files == [str(out)] and info.bytes == os.path.getsize(out) and info.accessors is None
    (key,) = info.compact.targets
    assert info.compact.targets[key] == len(doc["meshes"][0]["primitives"][0]["targets"]) == 1
    assert info.compact.frames_baked == len(job.times) and info.compact.exact_bytes > info.bytes
    ref = job.result()
    played = three_bake(out, tmp_path / "three", ref.times)["node0_mesh0_prim0"]
    measured = float(np.linalg.norm(played - ref[key].positions, axis=-1).max()) / diag(ref[key].positions)
    assert info.compact.max_position_error > 1e-4
    assert measured == pytest.approx(info.compact.max_position_error, rel=1e-3)


def test_a_replay_without_normals_reports_no_normal_error(tmp_path):
    """Without normals there is no normal error to report: the report says None (the file's
    extras keep their 0) and the command line says nothing about normals."""
    import gltfbake
    from gltfbake import Bake
    from gltfbake.formats import write

    info = write(Bake(gltfbake.load(ARM_GLB), animation="bend"), tmp_path / "a.glb", tolerance=1e-3, normals=False)
    assert info.compact.max_normal_error_degrees is None
    assert glb_json(tmp_path / "a.glb")["asset"]["extras"]["gltfbake"]["compact"]["max_normal_error_degrees"] == 0
    r = cli("bake", ARM_GLB, "-o", tmp_path / "b.glb", "-a", "bend", "--tolerance", "1e-3", "--no-normals")
    assert r.returncode == 0 and "compact replay: kept" in r.stderr and "degrees" not in r.stderr, r.stderr
    r = cli("bake", ARM_GLB, "-o", tmp_path / "c.glb", "-a", "bend", "--tolerance", "1e-3")
    assert r.returncode == 0 and "normals within" in r.stderr, r.stderr


def test_report_says_no_normals_for_an_asset_without_them(tmp_path):
    from gltfbake.samples import arm2d
    from shared import invoke

    b = arm2d(segments=2)
    del b.gltf["meshes"][0]["primitives"][0]["attributes"]["NORMAL"]
    b.save(tmp_path / "flat.glb")
    for src, said in ((tmp_path / "flat.glb", "of the diagonal (tolerance 0.001), no normals; "), (ARM_GLB, "normals within ")):
        r = invoke("bake", src, "-o", tmp_path / "c.glb", "--tolerance", "1e-3")
        line = next(x for x in r.stderr.splitlines() if x.startswith("compact replay: "))
        assert said in line and ("degrees" in line) == (src == ARM_GLB), line


def test_a_fixed_basis_that_misses_the_tolerance_warns_with_the_error_three_js_plays(tmp_path):
    from tools import three_bake

    out, ref = tmp_path / "k1.glb", tmp_path / "ref.npz"
    r = invoke("bake", ARM_GLB, "-o", out, "-a", "bend", "--tolerance", "1e-4", "--basis", "1")
    assert r.exit_code == 0, r.stderr
    (warning,) = [ln for ln in r.stderr.splitlines() if ln.startswith("warning: ")]
    head = "warning: a basis of 1 target replays within "
    assert warning.startswith(head) and "more than the tolerance 0.0001" in warning, warning
    warned = float(warning[len(head):].split()[0])
    assert invoke("bake", ARM_GLB, "-o", ref, "-a", "bend", "-q").exit_code == 0
    with np.load(ref) as d:
        times, want = d["times"], d["node3_mesh0_prim0/positions"]
    doc = read_gltf(out)[0]
    (node,) = [i for i, n in enumerate(doc["nodes"]) if "mesh" in n]
    played = three_bake(out, tmp_path / "three", times)[f"node{node}_mesh{doc['nodes'][node]['mesh']}_prim0"]
    measured = float(np.linalg.norm(played - want, axis=-1).max()) / diag(want)  # the distance a vertex is off
    assert measured > 1e-4 and warned == pytest.approx(measured, rel=0.02), (warned, measured)
    r = invoke("bake", ARM_GLB, "-o", tmp_path / "auto.glb", "-a", "bend", "--tolerance", "1e-4")
    assert r.exit_code == 0 and "warning" not in r.stderr, r.stderr


def test_the_region_trees_grams_are_their_deltas_grams_and_the_sums_of_their_leaves():
    """The leaves' Grams (made into kept buffers, their products in scratch) are what
    Deltas.gram makes; every region's sample is its Gram at the estimates' frames; a chosen
    inner region's whole Gram, summed in place a band of rows at a time, is bit for bit its
    leaves' sums up the tree, and numpy's x @ x.T of its deltas (BLAS at one thread, as the
    plan runs it: the same products, the same bits)."""
    from gltfbake.compact import regions
    from gltfbake.compact.svd import Deltas, Scratch
    from gltfbake.skin.kernel import one_blas_thread

    frames = 450  # more than ESTIMATE_FRAMES: the samples are strided
    pos, nrm = _low_rank_motion(np.random.default_rng(5), frames=frames, vertices=260)
    kept = list(range(frames))
    order, tree = regions.tree(pos[0].astype(np.float64), min_size=32, max_depth=2)
    pos, nrm = pos[:, order], nrm[:, order]
    step = regions.stride(frames)
    assert step == 2
    scratch = Scratch()
    root = regions.pruned(tree, 2)
    leaves = regions.leaves(root)
    assert len(leaves) == 4 and [leaf.start for leaf in leaves] == sorted(leaf.start for leaf in leaves)
    into = {id(leaf): scratch.take(f"gram {i}", (frames, frames), np.float64) for i, leaf in enumerate(leaves)}
    with one_blas_thread():
        fresh = {id(leaf): Deltas(pos, nrm, kept, leaf.start, leaf.stop, 3.0).gram() for leaf in leaves}
        regions.grams(root, lambda n: Deltas(pos, nrm, kept, n.start, n.stop, 3.0).gram(out=into[id(n)],
                                                                                          scratch=scratch), None, step)
    for leaf in leaves:
        assert leaf.gram.tobytes() == fresh[id(leaf)].tobytes()
    a, b = root.children
    want_a = fresh[id(leaves[0])] + fresh[id(leaves[1])]
    want_root = want_a + (fresh[id(leaves[2])] + fresh[id(leaves[3])])
    assert root.sample.tobytes() == np.ascontiguousarray(want_root[::2, ::2]).tobytes()
    assert a.sample.tobytes() == np.ascontiguousarray(want_a[::2, ::2]).tobytes()
    regions.summed([root], None, step)
    assert root.gram.tobytes() == want_root.tobytes()
    x = Deltas(pos, nrm, kept, 0, 260, 3.0)
    xs = np.concatenate([x.tile(0, frames, 0, 780), x.tile(0, frames, 780, 1560)], 1).astype(np.float64)
    np.testing.assert_allclose(root.gram, xs @ xs.T, rtol=0, atol=1e-6 * np.abs(root.gram).max())  # (float32 normals)


def test_a_watch_lists_columns_are_the_deltas_there():
    """Deltas.picked (every kept frame at some columns, both halves) against the deltas built in
    one numpy expression, for kept frames that are a run and that are not."""
    from gltfbake.compact.svd import Deltas

    pos, nrm = _low_rank_motion(np.random.default_rng(6))
    a, b, scale = 20, 270, 7.5
    cols = np.array([749, 0, 1499, 5, 750, 2, 1000])
    for kept in ([0, 3, 4, 9, 17, 39], list(range(4, 30))):
        want = np.concatenate([(pos[kept, a:b] - pos[kept[0], a:b]).reshape(len(kept), -1),
                               ((nrm[kept, a:b] - nrm[kept[0], a:b]) * np.float32(scale)).reshape(len(kept), -1)], 1)
        got = Deltas(pos, nrm, kept, a, b, scale).picked(cols)
        assert got.dtype == np.float32 and got.tobytes() == np.ascontiguousarray(want[:, cols]).tobytes()
        pos_only = Deltas(pos, None, kept, a, b, scale).picked(cols[cols < 750])
        assert pos_only.tobytes() == np.ascontiguousarray(want[:, cols[cols < 750]]).tobytes()


def test_primitives_are_searched_a_primitive_per_task_unless_one_is_most_of_the_work():
    """The plan's schedule: a primitive with more than 1 / threads of the vertices left runs
    alone (its regions or tiles the pool's tasks), the rest a primitive per task, largest
    first; one thread runs them all alone, in turn."""
    from gltfbake.compact import plan as compact
    from gltfbake.compact.svd import runner

    def schedule(sizes, threads):
        data = {f"p{i}": (np.zeros((2, v, 3), np.float32), None) for i, v in enumerate(sizes)}
        return compact._Search(data, [(0, 2)], {}, np.arange(2.0), 1e-3, "auto", None, runner(threads),
                               threads).schedule()

    assert schedule([100, 5000, 300, 300], 2) == (["p1"], ["p2", "p3", "p0"])
    assert schedule([100, 400, 300, 300], 2) == ([], ["p1", "p2", "p3", "p0"])
    assert schedule([100, 400, 300], 1) == (["p1", "p2", "p0"], [])
    assert schedule([700], 2) == (["p0"], [])


def test_many_primitives_compact_bytes_do_not_depend_on_the_thread_count(tmp_path):
    """Primitives searched a task each, more frames than the estimates read (strided samples,
    inner regions' Grams summed in place): one, two and three threads write the same file,
    within the tolerance of the NPZ bake (gltfbake compare), its accessors' bounds those of the
    values stored."""
    from gltfbake.samples import many_primitives

    src = tmp_path / "many.glb"
    many_primitives(primitives=6, joints=8, vertices=(60, 500), duration=14.0, keys=8).save(src)
    out = {}
    for threads in ("1", "2", "3"):
        out[threads] = tmp_path / f"t{threads}.glb"
        r = cli("bake", src, "-o", out[threads], "--fps", "30", "--tolerance", "1e-4", "-q",
                env={"GLTFBAKE_THREADS": threads})
        assert r.returncode == 0, r.stderr
    assert out["1"].read_bytes() == out["2"].read_bytes() == out["3"].read_bytes()
    assert cli("bake", src, "-o", tmp_path / "ref.npz", "--fps", "30", "-q").returncode == 0
    r = cli("compare", tmp_path / "ref.npz", out["2"], "--tolerance", "1e-4")
    assert r.returncode == 0, r.stdout + r.stderr
    validate(out["2"])
