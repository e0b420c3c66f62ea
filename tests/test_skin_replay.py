"""Skinned replays (``--replay skin``): a 4-influence skin on the source's joints whose playback,
evaluated here by an independent implementation of glTF's skinning (the spec's equations in
numpy on the file as read here, not through gltfbake) and by three.js, reproduces the NPZ bake
within the error the file reports; clean for the Khronos glTF-Validator."""
import itertools

import numpy as np
import pytest

from shared import ARM, asset_file, diag, read_gltf, shared_dir, write_gltf
from shared import invoke as cli
from shared import run
from tools import three_bake, validate

COMPONENTS = {5121: np.uint8, 5123: np.uint16, 5125: np.uint32, 5126: np.float32, 5120: np.int8, 5122: np.int16}
WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def accessor(doc, binary, index) -> np.ndarray:
    """An accessor's elements [count, width] as the spec lays them out (byteStride, normalized)."""
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = np.dtype(COMPONENTS[acc["componentType"]]).newbyteorder("<")
    width = WIDTHS[acc["type"]]
    stride = view.get("byteStride", dtype.itemsize * width)
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    raw = np.frombuffer(binary, np.uint8, count=stride * (acc["count"] - 1) + dtype.itemsize * width, offset=start)
    rows = np.lib.stride_tricks.as_strided(raw, (acc["count"], dtype.itemsize * width), (stride, 1))
    out = np.ascontiguousarray(rows).view(dtype).reshape(acc["count"], width)
    if acc.get("normalized"):
        return out.astype(np.float64) / np.iinfo(dtype).max
    return out


def trs_matrix(t, r, s) -> np.ndarray:
    """T * R * S of the glTF spec, for arrays [..., 3], [..., 4] (x, y, z, w), [..., 3]."""
    x, y, z, w = np.moveaxis(np.asarray(r, np.float64), -1, 0)
    rot = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                    2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                    2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)
    m = np.zeros(np.shape(t)[:-1] + (4, 4))
    m[..., :3, :3] = rot.reshape(np.shape(t)[:-1] + (3, 3)) * np.asarray(s, np.float64)[..., None, :]
    m[..., :3, 3] = t
    m[..., 3, 3] = 1
    return m


def play(path, animation: int = 0) -> tuple[np.ndarray, dict]:
    """(times, {source key: positions [F, V, 3]}) of a skinned replay at each of its animation's
    key times (every sampler of a replay's clip has the same input; a file without animations:
    its one pose, at no time): node TRS from the keys, world matrices down the hierarchy, joint
    matrix = world(joint) @ inverse bind, and ``sum_i w_i joint_i @ position`` per vertex."""
    doc, binary = read_gltf(path)
    anim = doc["animations"][animation] if "animations" in doc else {"samplers": [], "channels": []}
    times = accessor(doc, binary, anim["samplers"][0]["input"])[:, 0] if anim["samplers"] else np.zeros(0)
    f, nodes = max(1, len(times)), doc["nodes"]
    trs = [[np.tile(np.asarray(n.get(k, d), np.float64), (f, 1)) for k, d in
            (("translation", [0, 0, 0]), ("rotation", [0, 0, 0, 1]), ("scale", [1, 1, 1]))] for n in nodes]
    for ch in anim["channels"]:
        sampler = anim["samplers"][ch["sampler"]]
        assert np.array_equal(accessor(doc, binary, sampler["input"])[:, 0], times)
        path_index = ("translation", "rotation", "scale").index(ch["target"]["path"])
        trs[ch["target"]["node"]][path_index] = accessor(doc, binary, sampler["output"]).astype(np.float64)
    local = [trs_matrix(*t) for t in trs]
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    world: dict = {}

    def world_of(i):
        if i not in world:
            world[i] = local[i] if i not in parent else world_of(parent[i]) @ local[i]
        return world[i]

    out = {}
    for n in nodes:
        if "mesh" not in n:
            continue
        skin = doc["skins"][n["skin"]]
        ibm = accessor(doc, binary, skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
        joints = np.stack([world_of(j) for j in skin["joints"]], 1) @ ibm  # [F, J, 4, 4]
        mesh = doc["meshes"][n["mesh"]]
        attrs = mesh["primitives"][0]["attributes"]
        p = accessor(doc, binary, attrs["POSITION"]).astype(np.float64)
        j = accessor(doc, binary, attrs["JOINTS_0"]).astype(np.intp)
        w = accessor(doc, binary, attrs["WEIGHTS_0"]).astype(np.float64)
        ph = np.c_[p, np.ones(len(p))]
        got = np.zeros((f, len(p), 3))
        for k in range(4):
            got += w[None, :, k, None] * np.einsum("fvij,vj->fvi", joints[:, j[:, k], :3, :], ph)
        out[mesh["extras"]["gltfbake"]["source"]] = got
    return times, out


def skin_weights(path) -> dict:
    """{source key: [{joint name: weight}] per vertex} of a skinned file (every JOINTS_n set)."""
    doc, binary = read_gltf(path)
    out = {}
    for n in doc["nodes"]:
        if "mesh" not in n or "skin" not in n:
            continue
        names = [doc["nodes"][j].get("name") for j in doc["skins"][n["skin"]]["joints"]]
        mesh = doc["meshes"][n["mesh"]]
        attrs = mesh["primitives"][0]["attributes"]
        sets = sorted(int(k.split("_")[1]) for k in attrs if k.startswith("JOINTS_"))
        j = np.concatenate([accessor(doc, binary, attrs[f"JOINTS_{s}"]) for s in sets], 1)
        w = np.concatenate([accessor(doc, binary, attrs[f"WEIGHTS_{s}"]) for s in sets], 1).astype(np.float64)
        per = []
        for jr, wr in zip(j, w):  # (the test's own reading: a few thousand vertices)
            d: dict = {}
            for a, b in zip(jr, wr):
                if b > 0:
                    d[names[int(a)]] = d.get(names[int(a)], 0.0) + b
            per.append(d)
        key = mesh.get("extras", {}).get("gltfbake", {}).get("source") or f"node{doc['nodes'].index(n)}"
        out[key] = per
    return out


def clean(path) -> None:
    (report,) = validate(path)
    issues = report["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"][:5]


def error(played: np.ndarray, want: np.ndarray) -> float:
    return float(np.linalg.norm(played - want, axis=-1).max()) / diag(want)


def replay_extras(path) -> dict:
    return read_gltf(path)[0]["asset"]["extras"]["gltfbake"]


@pytest.fixture(scope="module")
def rig4(tmp_path_factory):
    """A built 4-influence rig, its NPZ bake and its skinned replay."""
    from gltfbake.samples import scalable_rig

    folder = tmp_path_factory.mktemp("rig4")
    src = folder / "rig4.glb"
    scalable_rig(1600, 12, 4, 2.0, keys=12).save(src)
    assert cli("bake", src, "-o", folder / "ref.npz", "-q").returncode == 0
    r = cli("bake", src, "-o", folder / "skin.glb", "--replay", "skin")
    assert r.returncode == 0, r.stderr
    return src, folder / "ref.npz", folder / "skin.glb", r.stderr


def test_a_4_influence_rig_is_replayed_exactly_with_its_own_weights(rig4):
    src, ref, out, stderr = rig4
    times, played = play(out)
    with np.load(ref) as d:
        np.testing.assert_array_equal(times, d["times"].astype(np.float32))
        (key,) = played
        err = error(played[key], d[f"{key}/positions"])
    assert err < 1e-6, err
    extras = replay_extras(out)["skin"]
    assert extras["fit"] == "refit" and extras["max_position_error"] < 1e-6 and err <= extras["max_position_error"] * 1.5
    assert "skinned replay: 1 skin(s), 12 joint(s)" in stderr and "largest error" in stderr
    # the source's weights, within float rounding, on the same joints (by name)
    got, want = skin_weights(out)[key], next(iter(skin_weights(src).values()))
    worst = max(abs(g.get(n, 0.0) - w.get(n, 0.0)) for g, w in zip(got, want) for n in set(g) | set(w))
    assert worst < 1e-5, worst
    clean(out)


def test_a_second_run_and_other_thread_counts_write_the_same_bytes(rig4, tmp_path):
    src, _, out, _ = rig4
    for threads in ("1", "2"):
        again = tmp_path / f"again{threads}.glb"
        r = cli("bake", src, "-o", again, "--replay", "skin", "-q", env={"GLTFBAKE_THREADS": threads})
        assert r.returncode == 0, r.stderr
        assert again.read_bytes() == out.read_bytes(), threads


def test_three_js_plays_the_skinned_replay_as_the_bake(rig4, tmp_path):
    _, ref, out, _ = rig4
    doc = read_gltf(out)[0]
    with np.load(ref) as d:
        played = three_bake(out, tmp_path / "three", d["times"])
        for i, node in enumerate(doc["nodes"]):
            if "mesh" in node:
                key = doc["meshes"][node["mesh"]]["extras"]["gltfbake"]["source"]
                assert error(played[f"node{i}_mesh{node['mesh']}_prim0"], d[f"{key}/positions"]) < 1e-5


def _truncated(src, dst) -> None:
    """``src`` with each vertex's four largest weights kept and renormalised (what gltfpack and
    most engines do with more than four), as JOINTS_0/WEIGHTS_0 only."""
    doc, binary = read_gltf(src)
    attrs = doc["meshes"][0]["primitives"][0]["attributes"]
    j = np.concatenate([accessor(doc, binary, attrs[f"JOINTS_{s}"]) for s in (0, 1)], 1)
    w = np.concatenate([accessor(doc, binary, attrs[f"WEIGHTS_{s}"]) for s in (0, 1)], 1).astype(np.float64)
    top = np.argsort(-w, axis=1)[:, :4]
    w4 = np.take_along_axis(w, top, 1)
    w4 /= w4.sum(1, keepdims=True)
    blobs = [np.take_along_axis(j, top, 1).astype(np.uint16), w4.astype(np.float32)]
    for name, blob in zip(("JOINTS_0", "WEIGHTS_0"), blobs):
        offset = len(binary) + (-len(binary) % 4)
        binary = binary + b"\0" * (-len(binary) % 4) + blob.tobytes()
        doc["bufferViews"].append({"buffer": 0, "byteOffset": offset, "byteLength": blob.nbytes, "target": 34962})
        doc["accessors"].append({"bufferView": len(doc["bufferViews"]) - 1, "count": len(blob), "type": "VEC4",
                                 "componentType": 5123 if blob.dtype == np.uint16 else 5126})
        attrs[name] = len(doc["accessors"]) - 1
    for name in ("JOINTS_1", "WEIGHTS_1"):
        del attrs[name]
    doc["buffers"][0]["byteLength"] = len(binary)
    write_gltf(dst, doc, binary)


def test_eight_influences_refit_is_well_within_the_four_largest_weights(tmp_path):
    """The refit's largest error against that of keeping the four largest weights, both
    measured against the NPZ bake of the 8-influence source on the same frames."""
    from gltfbake.samples import scalable_rig

    src, trunc = tmp_path / "rig8.glb", tmp_path / "rig8_top4.glb"
    scalable_rig(2500, 16, 8, 2.0, keys=12).save(src)
    _truncated(src, trunc)
    for path, out in ((src, "ref.npz"), (trunc, "top4.npz")):
        assert cli("bake", path, "-o", tmp_path / out, "-q").returncode == 0
    assert cli("bake", src, "-o", tmp_path / "skin.glb", "--replay", "skin", "-q").returncode == 0
    _, played = play(tmp_path / "skin.glb")
    (key,) = played
    with np.load(tmp_path / "ref.npz") as d, np.load(tmp_path / "top4.npz") as t:
        want = d[f"{key}/positions"]
        refit, top4 = error(played[key], want), error(t[f"{key}/positions"], want)
    reported = replay_extras(tmp_path / "skin.glb")["skin"]["max_position_error"]
    assert abs(refit - reported) <= 1e-6 + 1e-3 * reported, (refit, reported)
    assert refit <= 0.6 * top4, (refit, top4)
    clean(tmp_path / "skin.glb")


def test_the_weight_solve_is_the_constrained_optimum(tmp_path):
    """Against scipy: for each vertex, every support of four of its eight candidates solved by
    NNLS with sum-to-one as a heavily weighted row, the best kept; the solver's objective is no
    worse, its weights non-negative and summing to one."""
    from scipy.optimize import nnls

    from gltfbake.compact import skinfit

    rng = np.random.default_rng(3)
    v, c, f = 40, 8, 6
    a = rng.normal(size=(v, c, 3 * f))
    truth = rng.dirichlet(np.ones(c), size=v)  # eight influences: no four reproduce it
    p = np.einsum("vc,vci->vi", truth, a) + 0.01 * rng.normal(size=(v, 3 * f))
    gram = a @ a.transpose(0, 2, 1)
    rhs = np.einsum("vci,vi->vc", a, p)
    sq = np.einsum("vi,vi->v", p, p)
    cand = np.tile(np.arange(c), (v, 1))
    joints, weights = skinfit.solve_weights(gram, rhs, sq, cand, np.ones((v, c), bool))
    assert np.all(weights >= 0) and np.allclose(weights.sum(1), 1, atol=1e-12)
    for i in range(v):
        ours = np.sum((np.einsum("k,ki->i", weights[i], a[i, joints[i]]) - p[i]) ** 2)
        best = np.inf
        for sup in itertools.combinations(range(c), 4):
            m = np.vstack([a[i, list(sup)].T, 1e4 * np.ones((1, 4))])
            w, _ = nnls(m, np.r_[p[i], 1e4])
            best = min(best, np.sum((w @ a[i, list(sup)] - p[i]) ** 2))
        assert ours <= best * (1 + 1e-6) + 1e-12, (i, ours, best)


def test_fox_every_clip_replays_within_float_rounding(tmp_path):
    if not shared_dir():
        pytest.skip("../shared (the third-party assets) is not beside this clone")
    fox = asset_file("Fox")
    assert cli("bake", fox, "-o", tmp_path / "ref.npz", "--all-animations", "-q").returncode == 0
    r = cli("bake", fox, "-o", tmp_path / "fox.gltf", "--all-animations", "--replay", "skin")
    assert r.returncode == 0, r.stderr
    doc = read_gltf(tmp_path / "fox.gltf")[0]
    assert [a["name"] for a in doc["animations"]] == ["Survey", "Walk", "Run"]
    assert len(doc["skins"]) == 1 and all(set(p["attributes"]) == {"POSITION", "TEXCOORD_0", "JOINTS_0", "WEIGHTS_0"}
                                          for m in doc["meshes"] for p in m["primitives"])
    # (a .gltf: the independent reader takes the .bin beside it)
    glb = tmp_path / "fox.glb"
    assert cli("bake", fox, "-o", glb, "--all-animations", "--replay", "skin", "-q").returncode == 0
    with np.load(tmp_path / "ref.npz") as d:
        for ci, clip in enumerate(["Survey", "Walk", "Run"]):
            times, played = play(glb, ci)
            np.testing.assert_array_equal(times, d[f"{clip}/times"].astype(np.float32))
            for key, pos in played.items():
                assert error(pos, d[f"{clip}/{key}/positions"]) < 1e-6, clip
    clean(glb)
    clean(tmp_path / "fox.gltf")


def test_rigid_parts_are_one_joint_each(tmp_path):
    """A node-animated asset: each part moves with its node, a skin of one joint, exactly."""
    if not shared_dir():
        pytest.skip("../shared (the third-party assets) is not beside this clone")
    src = asset_file("character")
    assert cli("bake", src, "-o", tmp_path / "ref.npz", "-a", "1", "-q").returncode == 0
    r = cli("bake", src, "-o", tmp_path / "c.glb", "-a", "1", "--replay", "skin", "--tolerance", "1e-6")
    assert r.returncode == 0, r.stderr
    _, played = play(tmp_path / "c.glb")
    with np.load(tmp_path / "ref.npz") as d:
        assert sorted(played) == sorted(k[:-len("/positions")] for k in d.files if k.endswith("/positions"))
        for key, pos in played.items():
            assert error(pos, d[f"{key}/positions"]) < 1e-6, key
    clean(tmp_path / "c.glb")


def test_a_bound_the_refit_cannot_meet_is_refused_and_without_one_the_error_is_reported(tmp_path):
    """Morph targets alone cannot be replayed by the one joint of an unskinned primitive: with
    --tolerance the bake is refused (exit 2, nothing written, the error reached named); without
    it the best fit is written and its error reported, as measured."""
    if not shared_dir():
        pytest.skip("../shared (the third-party assets) is not beside this clone")
    cube = asset_file("AnimatedMorphCube")
    out = tmp_path / "cube.glb"
    r = cli("bake", cube, "-o", out, "--replay", "skin", "--tolerance", "1e-3")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "--tolerance" in r.stderr and "reaches" in r.stderr and not out.exists()
    assert "or give --bones N (new bones for what the joints cannot carry, such as morph targets)" in r.stderr
    r = cli("bake", cube, "-o", out, "--replay", "skin")
    assert r.returncode == 0, r.stderr
    reported = replay_extras(out)["skin"]["max_position_error"]
    assert f"largest error {reported:.3g}" in r.stderr and reported > 1e-3
    assert cli("bake", cube, "-o", tmp_path / "ref.npz", "-q").returncode == 0
    _, played = play(out)
    with np.load(tmp_path / "ref.npz") as d:
        measured = max(error(pos, d[f"{key}/positions"]) for key, pos in played.items())
    assert abs(measured - reported) <= 1e-6 * max(1.0, reported), (measured, reported)
    clean(out)


@pytest.mark.parametrize("args,named", [
    (["-o", "{tmp}/a.npz", "--replay", "skin"], "--replay"),
    (["-o", "{tmp}/a.glb", "--replay", "skin", "--tolerance", "1e-3", "--basis", "global"], "--basis"),
    (["-o", "{tmp}/a.glb", "--replay", "bones"], "--replay"),
    (["-o", "{tmp}/a.glb", "--replay", "skin", "--tolerance", "nan"], "--tolerance"),
    (["-o", "{tmp}/a.glb", "--replay", "skin", "--tolerance", "-1"], "--tolerance"),
])
def test_skin_replay_misuse_is_one_line_and_exit_2(tmp_path, args, named):
    r = cli("bake", ARM, *[a.format(tmp=tmp_path) for a in args])
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], r.stderr
    assert not any(tmp_path.iterdir())


def test_the_api_takes_the_replay_and_refuses_what_is_not_one(tmp_path):
    import gltfbake
    from gltfbake.engine.options import WriteOptions
    from gltfbake.errors import ParameterError, UsageError

    job = gltfbake.bake(gltfbake.load(ARM))
    report = gltfbake.write(job.result(), tmp_path / "arm.glb", replay="skin", interpolation="step")
    assert report.skin is not None and report.skin.max_position_error < 1e-6 and report.compact is None
    doc = read_gltf(tmp_path / "arm.glb")[0]
    assert {s["interpolation"] for a in doc["animations"] for s in a["samplers"]} == {"STEP"}
    assert report.skin.max_normal_error_degrees is not None and report.skin.max_normal_error_degrees < 0.01
    with pytest.raises(UsageError):
        WriteOptions(replay="bones")
    with pytest.raises(ParameterError):
        gltfbake.write(job, tmp_path / "x.glb", replay="skin", tolerance=float("inf"))
    assert not (tmp_path / "x.glb").exists()
    clean(tmp_path / "arm.glb")


def test_a_decomposition_replays_morph_targets_with_new_bones(tmp_path):
    """AnimatedMorphCube (morph targets only: its 24 vertices are 8 corners of 3) on 8 bones:
    exact, as the independent player plays it, and clean for the validator."""
    if not shared_dir():
        pytest.skip("../shared (the third-party assets) is not beside this clone")
    cube = asset_file("AnimatedMorphCube")
    out = tmp_path / "cube.glb"
    r = cli("bake", cube, "-o", out, "--replay", "skin", "--bones", "8", "--tolerance", "1e-5")
    assert r.returncode == 0, r.stderr
    skin = replay_extras(out)["skin"]
    assert skin["fit"] == "decomposition" and skin["bones"] == 8 and skin["joints"] == {"node0_mesh0_prim0": 8}
    assert cli("bake", cube, "-o", tmp_path / "ref.npz", "-q").returncode == 0
    _, played = play(out)
    with np.load(tmp_path / "ref.npz") as d:
        assert error(played["node0_mesh0_prim0"], d["node0_mesh0_prim0/positions"]) < 1e-6
    clean(out)


def test_more_bones_fit_a_dqs_bake_better_than_its_own_joints(tmp_path):
    """twist_bar's DQS bake: the refit on its two joints cannot leave the chord (0.07 of the
    diagonal); 4 and 16 new bones do better and better, each as measured by the player here."""
    from shared import TWIST

    assert cli("bake", TWIST, "-o", tmp_path / "ref.npz", "--skinning", "dqs", "-q").returncode == 0
    errors = {}
    for bones in (None, 4, 16):
        out = tmp_path / f"b{bones}.glb"
        extra = [] if bones is None else ["--bones", str(bones)]
        assert cli("bake", TWIST, "-o", out, "--skinning", "dqs", "--replay", "skin", "-q", *extra).returncode == 0
        _, played = play(out)
        with np.load(tmp_path / "ref.npz") as d:
            errors[bones] = max(error(p, d[f"{k}/positions"]) for k, p in played.items())
        reported = replay_extras(out)["skin"]["max_position_error"]
        assert abs(errors[bones] - reported) <= 1e-6 + 1e-3 * reported, (bones, errors[bones], reported)
        clean(out)
    assert errors[16] < errors[4] < errors[None] and errors[16] < 0.1 * errors[None], errors


@pytest.mark.parametrize("args,named", [
    (["--bones", "4"], "--bones"),
    (["--replay", "skin", "--bones", "0"], "--bones"),
    (["--replay", "skin", "--bones", "5000"], "--bones"),
    (["--replay", "skin", "--bones", "-3"], "--bones"),
])
def test_bones_misuse_is_one_line_and_exit_2(tmp_path, args, named):
    r = cli("bake", ARM, "-o", tmp_path / "a.glb", *args)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], r.stderr
    assert not any(tmp_path.iterdir())


def test_the_api_refuses_bones_that_are_not_a_count(tmp_path):
    import gltfbake
    from gltfbake.errors import ParameterError, UsageError

    job = gltfbake.bake(gltfbake.load(ARM), frames=1)  # one frame: a decomposition still fits it
    report = gltfbake.write(job, tmp_path / "one.glb", replay="skin", bones=3)
    assert report.skin is not None and report.skin.bones == 3 and report.skin.max_position_error < 1e-6
    for bad in (0, 1025, True, 2.5):
        with pytest.raises(ParameterError):
            gltfbake.write(job, tmp_path / "x.glb", replay="skin", bones=bad)
    with pytest.raises(UsageError):
        gltfbake.write(job, tmp_path / "x.glb", bones=3)
    assert not (tmp_path / "x.glb").exists()


def test_compare_takes_a_skinned_replay_as_any_gltf(rig4):
    """``gltfbake compare`` bakes the replay (a skinned glTF like any other) against the NPZ."""
    _, ref, out, _ = rig4
    r = cli("compare", ref, out, "--tolerance", "1e-6")
    assert r.returncode == 0, r.stdout + r.stderr


def test_a_joint_transform_json_cannot_hold_is_one_line_exit_1(tmp_path):
    """An unused joint 1e39 away (past float32, so Infinity in the node's JSON): refused in one
    line naming the node, not written as JSON no reader parses."""
    from gltfbake.samples import arm2d

    b = arm2d()
    far = b.node(name="far", translation=[1e39, 0.0, 0.0])
    b.gltf["nodes"][0].setdefault("children", []).append(far)
    skin = b.gltf["skins"][0]
    skin["joints"].append(far)
    skin["inverseBindMatrices"] = b.accessor(np.tile(np.eye(4), (len(skin["joints"]), 1, 1)), type="MAT4")
    b.save(tmp_path / "far.glb")
    assert cli("bake", tmp_path / "far.glb", "-o", tmp_path / "far.npz", "-q").returncode == 0  # (no vertex follows it)
    # a real process: numpy's warnings, had any been left, would reach its stderr as a user sees them
    r = run("bake", tmp_path / "far.glb", "-o", tmp_path / "far_skin.glb", "--replay", "skin")
    assert r.returncode == 1 and not (tmp_path / "far_skin.glb").exists()
    assert r.stderr.splitlines() == [f"error: {tmp_path / 'far.glb'}: /nodes/{far}: joint 'far' has a transform at 0 s "
                                     "that is not finite or past float32's range: a skinned replay cannot store it"]
    # one whose world matrix overflows to inf and NaN (scales of 1e200 twice): no SVD failure, no warnings
    b = arm2d()
    child = b.node(name="huge", scale=[1e200] * 3)
    b.gltf["nodes"][0].setdefault("children", []).append(b.node(name="big", scale=[1e200] * 3, children=[child]))
    skin = b.gltf["skins"][0]
    skin["joints"].append(child)
    skin["inverseBindMatrices"] = b.accessor(np.tile(np.eye(4), (len(skin["joints"]), 1, 1)), type="MAT4")
    b.save(tmp_path / "huge.glb")
    r = run("bake", tmp_path / "huge.glb", "-o", tmp_path / "huge_skin.glb", "--replay", "skin")
    assert r.returncode == 1 and r.stderr.splitlines() == [
        f"error: {tmp_path / 'huge.glb'}: /nodes/{child}: joint 'huge' has a transform at 0 s that is not finite or "
        "past float32's range: a skinned replay cannot store it"], r.stderr


def test_the_rest_normals_are_written_unit_length(tmp_path):
    import gltfbake
    from gltfbake.gltf.builder import ARRAY_BUFFER
    from gltfbake.samples import arm2d

    b = arm2d()
    normals = gltfbake.load(ARM).geometry(0, 0).normals
    b.gltf["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = b.accessor(2.0 * normals, target=ARRAY_BUFFER)
    b.save(tmp_path / "long.glb")
    assert cli("bake", tmp_path / "long.glb", "-o", tmp_path / "s.glb", "--replay", "skin", "-q").returncode == 0
    doc, binary = read_gltf(tmp_path / "s.glb")
    written = accessor(doc, binary, doc["meshes"][0]["primitives"][0]["attributes"]["NORMAL"])
    np.testing.assert_allclose(np.linalg.norm(written, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(written, normals, atol=1e-6)  # the same directions
    (report,) = validate(tmp_path / "s.glb")
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:3]


def test_a_clip_in_which_nothing_moves_is_kept_by_its_name(tmp_path):
    """As the exact morph replay keeps it: a clip whose keys hold the rest pose is still an
    animation of the skinned and the compact replays, named as it, lasting as long."""
    from gltfbake.samples import arm2d, quat_axis_angle

    b = arm2d()
    b.clip("idle", [(1, "rotation", [0.0, 2.0], quat_axis_angle([0, 0, 1], [0, 0]), "LINEAR")])
    b.save(tmp_path / "idle.glb")
    for replay in ([], ["--replay", "skin"], ["--tolerance", "1e-3"]):
        out = tmp_path / f"idle{len(replay)}.glb"
        assert cli("bake", tmp_path / "idle.glb", "-a", "idle", "-o", out, "-q", *replay).returncode == 0
        doc, binary = read_gltf(out)
        (anim,) = doc["animations"]
        assert anim["name"] == "idle", replay
        keys = accessor(doc, binary, anim["samplers"][0]["input"])
        assert keys[0, 0] == 0.0 and keys[-1, 0] == pytest.approx(2.0), replay
