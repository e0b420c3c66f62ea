"""The blocked-GEMM skinning kernel against the naive per-joint loop, and its determinism."""
import numpy as np
import pytest

import gltfbake
from gltfbake.bench import naive_skin
from gltfbake.samples import scalable_rig


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    path = tmp_path_factory.mktemp("rig") / "rig.glb"
    scalable_rig(vertices=12_000, joints=24, influences=6, duration=2.0, keys=9).save(path)
    return gltfbake.load(path)


def _naive(asset, times):
    from gltfbake.skin import skinning
    from gltfbake.skin.skinning import skin_inputs

    geom = asset.geometry(0, 0)
    inst = asset.instances()[0]
    jn, ibm, jidx, w = skin_inputs(asset.doc, asset.accessors, 0, geom, inst.node, "")
    clip = asset.clip(0)
    world = asset.hierarchy.world_matrices(asset.hierarchy.local_matrices(times, clip))
    return naive_skin(geom.positions, geom.normals, jidx, w, skinning.joint_matrices(world, jn, ibm), len(times))


def test_kernel_matches_the_naive_loop_with_two_influence_sets(rig):
    t = np.linspace(0, 2, 9)
    (res,) = gltfbake.bake(rig, times=t).result().primitives.values()
    pos, nrm = _naive(rig, t)
    assert res.info.influences == 6
    np.testing.assert_allclose(res.positions, pos, atol=2e-6)
    np.testing.assert_allclose(res.normals, nrm, atol=2e-6)


def test_threads_and_precision_do_not_change_the_result(rig):
    t = np.linspace(0, 2, 140)  # more than one block of frames and of vertices
    one = gltfbake.bake(rig, times=t, threads=1).result()
    two = gltfbake.bake(rig, times=t, threads=2).result()
    for k in one.primitives:
        assert one[k].positions.tobytes() == two[k].positions.tobytes()
        assert one[k].normals.tobytes() == two[k].normals.tobytes()
    dbl = gltfbake.bake(rig, times=t, precision="double").result()
    for k in one.primitives:
        np.testing.assert_allclose(one[k].positions, dbl[k].positions, atol=1e-6)


def _ulps_of_the_largest(a, b) -> float:
    """max |a - b| in float32 steps of the largest |coordinate| (a sum's rounding scale)."""
    return float(np.abs(a.astype(np.float64) - b).max() / np.spacing(np.abs(a).max().astype(np.float32)))


def test_block_size_changes_at_most_the_rounding(rig):
    """A wider block adds joints with weight 0 (exact zero terms), but it changes the BLAS
    product's inner size, which on some CPUs (AMD Zen) moves where each term is summed: the
    output may differ in its last bits, never more.  So a bake's cut is fixed by its frames per
    product (kernel.block_for), the same for every writer."""
    from gltfbake.skin import kernel
    from gltfbake.skin.skinning import skin_inputs
    from gltfbake.evaluate.transforms import normal_matrices

    geom = rig.geometry(0, 0)
    _, _, jidx, w = skin_inputs(rig.doc, rig.accessors, 0, geom, rig.instances()[0].node, "")
    mats = np.random.default_rng(5).normal(size=(20, 24, 4, 4))
    mats[:, :, 3] = [0, 0, 0, 1]
    outs = []
    for block in (1024, 8192, 333, 1024):
        plan = kernel.SkinPlan(jidx, w, geom.positions, geom.normals, block=block)
        pos, nrm = np.empty((20, geom.vertex_count, 3), np.float32), np.empty((20, geom.vertex_count, 3), np.float32)
        kernel.skin_frames(plan, mats, normal_matrices(mats), None, pos, nrm)
        outs.append((pos, nrm))
    assert outs[0][0].tobytes() == outs[3][0].tobytes() and outs[0][1].tobytes() == outs[3][1].tobytes()
    for pos, nrm in outs[1:3]:  # (normals are normalised after: a short blend's rounding grows)
        assert _ulps_of_the_largest(outs[0][0], pos) <= 8 and _ulps_of_the_largest(outs[0][1], nrm) <= 32
    assert kernel.block_for(128) == 1024 and kernel.block_for(28) == 4096 and kernel.block_for(1) == 8192


def test_single_precision_keeps_its_digits_far_from_the_origin(tmp_path):
    """An arm 1000 units from the origin: float32 products (around a per-frame centre) stay within
    one float32 step of the float64 result, i.e. at the precision the float32 output holds."""
    from gltfbake.samples import arm2d

    b = arm2d()
    b.gltf["nodes"][0]["translation"] = [1000.0, 0.0, 0.0]
    b.save(tmp_path / "far.glb")
    asset = gltfbake.load(tmp_path / "far.glb")
    t = np.linspace(0, 1, 11)
    single = gltfbake.bake(asset, times=t).result()["node3_mesh0_prim0"].positions
    double = gltfbake.bake(asset, times=t, precision="double").result()["node3_mesh0_prim0"].positions
    assert np.abs(single.astype(np.float64) - double).max() <= np.spacing(np.float32(1000.0))


def test_normal_matrices_are_the_inverse_transpose_and_zero_when_singular():
    from gltfbake.evaluate.transforms import normal_matrices

    rng = np.random.default_rng(3)
    m = np.tile(np.eye(4), (5, 7, 1, 1))
    m[..., :3, :3] = rng.normal(size=(5, 7, 3, 3)) + 3 * np.eye(3)  # well conditioned
    m[0, 1, :3, :3] = np.diag([-1.0, 2.0, 0.5])  # mirrored, non-uniform scale
    m[2, 3, :3, :3] = np.diag([1.0, 0.0, 1.0])  # collapsed axis: no inverse
    invertible = m[..., :3, :3].copy()
    invertible[2, 3] = np.eye(3)
    want = np.swapaxes(np.linalg.inv(invertible), -1, -2)  # LAPACK, as an independent reference
    want[2, 3] = 0.0
    got = normal_matrices(m)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(got[0, 1], np.diag([-1.0, 0.5, 2.0]))


def test_a_zero_normal_stays_zero_instead_of_nan():
    from gltfbake.skin import kernel

    pts = np.zeros((4, 3))
    nrm = np.array([[0, 0, 1], [0, 0, 0], [1, 0, 0], [0, 0, 0]], float)
    joints = np.zeros((4, 1), int)
    plan = kernel.SkinPlan(joints, np.ones((4, 1)), pts, nrm)
    mats = np.tile(np.eye(4), (2, 1, 1, 1))
    mats[1, 0, :3, :3] *= 3.0  # scaled: the others must come out unit length again
    pos, out = np.empty((2, 4, 3), np.float32), np.empty((2, 4, 3), np.float32)
    kernel.skin_frames(plan, mats, np.tile(np.eye(3), (2, 1, 1, 1)) / [[[[1.0]]], [[[3.0]]]], None, pos, out)
    np.testing.assert_array_equal(out[:, [1, 3]], 0.0)
    np.testing.assert_allclose(out[:, [0, 2]], np.broadcast_to(nrm[[0, 2]], (2, 2, 3)), rtol=1e-7)


def test_the_finite_check_flags_nan_and_huge_but_finite_output_still_bakes(tmp_path):
    from gltfbake.skin import kernel
    from gltfbake.samples import arm2d

    pts = np.random.default_rng(0).random((50, 3))
    plan = kernel.SkinPlan(np.zeros((50, 1), int), np.ones((50, 1)), pts)
    mats = np.tile(np.eye(4), (3, 1, 1, 1))
    out = np.empty((3, 50, 3), np.float32)
    assert kernel.skin_frames(plan, mats, None, None, out, None)
    mats[1, 0, 0, 3] = np.nan
    assert not kernel.skin_frames(plan, mats, None, None, out, None)
    # 1e20 squared overflows the kernel's cheap test: a false alarm the exact check must clear
    b = arm2d()
    b.gltf["nodes"][0]["translation"] = [1e20, 0.0, 0.0]
    b.save(tmp_path / "far.glb")
    (res,) = gltfbake.bake(gltfbake.load(tmp_path / "far.glb"), times=[0.0, 0.5]).result().primitives.values()
    assert np.all(np.isfinite(res.positions)) and np.allclose(res.positions[..., 0], 1e20, rtol=1e-6)


def _skin_both_ways(monkeypatch, plan, mats, coef, group=16):
    """(C epilogue, numpy epilogue) outputs of one kernel call."""
    from gltfbake.skin import kernel
    from gltfbake.evaluate.transforms import normal_matrices

    outs = []
    for mode in ("native", "numpy"):
        monkeypatch.setenv("GLTFBAKE_KERNEL", mode)
        shape = (len(mats), plan.vertex_count, 3)
        pos, nrm = np.empty(shape, np.float32), np.empty(shape, np.float32)
        kernel.skin_frames(plan, mats, normal_matrices(mats), coef, pos, nrm, group=group)
        outs.append((pos, nrm))
    return outs


def test_the_c_epilogue_writes_the_bytes_numpy_writes(monkeypatch):
    """The optional C epilogue (interleave, normalise) against the numpy path it replaces: same
    bytes, with morph targets, far from the origin (recentred products), zero normals, and
    fewer frames per product (wider blocks)."""
    from gltfbake.skin import kernel

    if kernel.NATIVE is None:  # not GLTFBAKE_KERNEL: the test sets it both ways itself
        pytest.skip("the optional C epilogue (gltfbake/skin/_interleave.c) is not built here")
    rng = np.random.default_rng(11)
    v, j, k, f = 5000, 9, 2, 40
    joints = rng.integers(0, j, (v, 4))
    w = rng.random((v, 4))
    w /= w.sum(1, keepdims=True)
    pts, nrm = rng.normal(size=(v, 3)), rng.normal(size=(v, 3))
    nrm[::97] = 0.0
    dp, dn = rng.normal(size=(k, v, 3)) * 0.1, rng.normal(size=(k, v, 3)) * 0.1
    dn[:, ::97] = 0.0  # these normals stay zero under every morph
    plan = kernel.SkinPlan(joints, w, pts, nrm, dp, dn)
    mats = np.tile(np.eye(4), (f, j, 1, 1))
    mats[..., :3, :3] += rng.normal(size=(f, j, 3, 3)) * 0.3
    mats[..., :3, 3] = 1000.0 + rng.normal(size=(f, j, 3))
    coef = rng.random((f, k))
    for group in (16, 5):
        (p1, n1), (p2, n2) = _skin_both_ways(monkeypatch, plan, mats, coef, group)
        assert p1.tobytes() == p2.tobytes() and n1.tobytes() == n2.tobytes()
        assert np.all(n1[:, ::97] == 0.0) and np.allclose(np.linalg.norm(n1[:, 1::97], axis=-1), 1, atol=1e-6)


@pytest.mark.parametrize("start,n,v", [(0, 16, 16), (3, 13, 37), (1, 2, 5), (5, 1021, 1031)])
def test_the_c_epilogue_at_every_alignment(start, n, v):
    """Rows of an [F, V, 3] array start at every 4-byte offset mod 16 (odd V, odd starts): the
    streaming-store body, its scalar head and tail must all land where numpy puts them."""
    from gltfbake.skin import kernel

    if kernel.NATIVE is None:
        pytest.skip("the optional C epilogue is not built here")
    rng = np.random.default_rng(start + n + v)
    src = rng.normal(size=(3, 7, n)).astype(np.float32)
    src[:, 2, 0] = 0.0
    out, want = np.full((7, v, 3), -1.0, np.float32), np.full((7, v, 3), -1.0, np.float32)
    assert kernel.NATIVE.put(src, out[:, start:start + n])
    want[:, start:start + n] = src.transpose(1, 2, 0)
    assert out.tobytes() == want.tobytes()
    tiny = np.finfo(np.float32).tiny
    assert kernel.NATIVE.put_unit(src, out[:, start:start + n], tiny)
    length = src[0] * src[0]
    length += src[1] * src[1]
    length += src[2] * src[2]
    want[:, start:start + n] = (src / np.sqrt(np.maximum(length, tiny))).transpose(1, 2, 0)
    assert out.tobytes() == want.tobytes()


def test_the_c_epilogue_refuses_arrays_it_was_not_made_for():
    from gltfbake.skin import kernel

    if kernel.NATIVE is None:
        pytest.skip("the optional C epilogue is not built here")
    with pytest.raises(ValueError):
        kernel.NATIVE.put(np.zeros((3, 2, 4), np.float64), np.zeros((2, 4, 3), np.float32))
    with pytest.raises(ValueError):
        kernel.NATIVE.put(np.zeros((3, 2, 4), np.float32), np.zeros((2, 5, 3), np.float32))
    with pytest.raises((ValueError, BufferError, TypeError)):
        kernel.NATIVE.put(np.zeros((3, 2, 4), np.float32), np.zeros((2, 4, 3), np.float32)[:, :, ::-1].copy().T)


def test_the_c_epilogue_refuses_overlapping_or_misaligned_buffers():
    from gltfbake.skin import kernel

    if kernel.NATIVE is None:
        pytest.skip("the optional C epilogue (gltfbake/skin/_interleave.c) is not built here")
    src = np.zeros((3, 2, 4), np.float32)
    shared = np.zeros(64, np.float32)
    with pytest.raises(ValueError, match="do not overlap"):
        kernel.NATIVE.put(shared[:24].reshape(3, 2, 4), shared[10:34].reshape(2, 4, 3))
    raw = np.zeros(200, np.uint8)
    with pytest.raises(ValueError, match="aligned"):
        kernel.NATIVE.put(src, raw[1:97].view(np.float32).reshape(2, 4, 3))
    assert kernel.NATIVE.put(src, np.zeros((2, 4, 3), np.float32))


def _dqs_groups_args(rows, pos=None):
    """Arguments of the C epilogue's dqs_groups for one 4-vertex group of 2 joints over 2 frames."""
    table = np.zeros((8, 2, 2), np.float32)
    table[3] = 1.0  # identity rotations
    idx = np.arange(4, dtype=np.intp)
    rest = np.ones((3, 4), np.float32)
    out = np.zeros((2, 4, 3), np.float32) if pos is None else pos
    return table, np.asarray(rows, np.int64), np.full(8, 0.5, np.float32), idx, rest, None, out, None


def test_the_dqs_epilogue_refuses_groups_past_its_arrays_without_overflowing():
    """Rows whose sums wrap int64 (2**62 + 2**62) must be refused, not read past the arrays
    (a segmentation fault before), and so must rows that alias the output they steer."""
    from gltfbake.skin import kernel

    if kernel.NATIVE is None:
        pytest.skip("the optional C epilogue is not built here")
    assert kernel.NATIVE.dqs_groups(*_dqs_groups_args([[0, 2, 0, 4, 0]]))
    for row in ([0, 4, 2**62, 2**62, 0], [2**62, 2**62, 0, 2, 0], [0, 2, 0, 4, 2**62], [0, 2**62, 0, 4, 0],
                [0, 2, 0, 5, 0], [1, 2, 0, 4, 0], [-1, 2, 0, 4, 0]):
        with pytest.raises(ValueError, match="dqs_groups"):
            kernel.NATIVE.dqs_groups(*_dqs_groups_args([row]))
    shared = np.zeros(64, np.int64)
    shared[:5] = [0, 2, 0, 4, 0]
    args = list(_dqs_groups_args(shared[:5].reshape(1, 5), pos=shared[:12].view(np.float32).reshape(2, 4, 3)))
    with pytest.raises(ValueError, match="dqs_groups"):
        kernel.NATIVE.dqs_groups(*args)


@pytest.mark.parametrize("kernel_path", ["C", "numpy"])
def test_dqs_of_a_plan_without_normals_leaves_the_normals_buffer_alone(monkeypatch, kernel_path):
    """As linear blend skinning does: a caller's normals buffer for a primitive that has none is
    not written (the C path rotated what it held), and its contents do not count as output."""
    from gltfbake.skin import dqs, kernel

    if kernel_path == "C" and kernel.NATIVE is None:
        pytest.skip("the optional C epilogue is not built here")
    if kernel_path == "numpy":
        monkeypatch.setattr(kernel, "NATIVE", None)
    x = np.linspace(0, 2, 9)
    points = np.stack([x, np.zeros_like(x), np.zeros_like(x)], 1)
    joints = np.tile([0, 1, 0, 0], (9, 1))
    weights = np.stack([1 - x / 2, x / 2, 0 * x, 0 * x], 1)
    plan = kernel.SkinPlan(joints, weights, points, None)
    mats = np.tile(np.eye(4), (3, 2, 1, 1))
    mats[:, 1, :3, 3] = [0.0, 1.0, 0.0]
    pos = np.zeros((3, 9, 3), np.float32)
    nrm = np.full((3, 9, 3), np.nan, np.float32)
    finite, fallback = dqs.skin_frames(plan, mats, None, pos, nrm)
    assert finite and fallback == 0
    assert np.isnan(nrm).all()
    np.testing.assert_allclose(pos[..., 1], np.broadcast_to(x / 2, (3, 9)), atol=1e-6)  # translated by the weight


@pytest.mark.parametrize("skinning", ["lbs", "dqs"])
def test_a_reordered_bake_gives_every_vertex_the_bytes_it_had(rig, skinning):
    """Bake.reordered (compact replays bake in their regions' order): vertex i of the new bake
    is the file's vertex order[i], to the rounding (its blocks hold other vertices, so other
    joints: see test_block_size_changes_at_most_the_rounding)."""
    from gltfbake import Bake

    bake = Bake(rig, times=np.linspace(0, 2, 40), skinning=skinning)
    (key,) = [pr.key for pr in bake.prims]
    order = np.random.default_rng(1).permutation(rig.geometry(0, 0).vertex_count)
    want = bake.frames()[key]
    got = bake.reordered({key: order}).frames()[key]
    assert _ulps_of_the_largest(want[0][:, order], got[0]) <= 8
    assert _ulps_of_the_largest(want[1][:, order], got[1]) <= 32
    assert bake.reordered({key: np.arange(len(order))}).frames()[key][0].tobytes() == want[0].tobytes()
    assert bake.frames()[key][0].tobytes() == want[0].tobytes()  # the original is untouched


@pytest.mark.parametrize("skinning", ["lbs", "dqs"])
def test_how_a_writer_walks_the_bake_does_not_change_the_bytes(rig, skinning):
    """BLAS rounds a product's rows by the product's shape (on AMD's Zen, by a row's place in it
    too), so the kernel's products are the bake's own groups of frames, whatever chunks a writer
    asks for: the in-memory bake and chunks of any multiple of group_frames agree bit for bit."""
    from gltfbake import Bake

    bake = Bake(rig, times=np.linspace(0, 2, 77), skinning=skinning)
    (key,) = [pr.key for pr in bake.prims]
    want = bake.result()[key]
    g = bake.group_frames
    assert g == 24  # (this rig's chunks hold the kernel's default)
    for n in (g, 3 * g, bake.chunk_frames(), bake.chunk_frames(at_most=20)):
        assert n % g == 0
        got = [(f[key][0][:e - s].copy(), f[key][1][:e - s].copy()) for s, e, f in bake.chunks(n)]
        assert np.concatenate([p for p, _ in got]).tobytes() == want.positions.tobytes()
        assert np.concatenate([q for _, q in got]).tobytes() == want.normals.tobytes()
    mid = bake.frames(2 * g, 3 * g)[key]  # one group, called alone
    assert mid[0].tobytes() == want.positions[2 * g:3 * g].tobytes()



@pytest.mark.parametrize("skinning", ["lbs", "dqs"])
def test_positions_only_frames_are_the_bytes_of_frames_with_normals(rig, skinning):
    """frames(normals=False) (the second walk of a png16 VAT) and chunks(normals=False): the
    positions of the bake with normals, bit for bit, and no normals; the same of a BakeResult."""
    from gltfbake import Bake

    bake = Bake(rig, times=np.linspace(0, 2, 53), skinning=skinning)
    (key,) = [pr.key for pr in bake.prims]
    want = bake.result()[key]
    pos, nrm = bake.frames(0, 53, normals=False)[key]
    assert nrm is None and pos.tobytes() == want.positions.tobytes()
    g = bake.group_frames
    got = [(f[key][0][:e - s].copy(), f[key][1]) for s, e, f in bake.chunks(g, normals=False)]
    assert np.concatenate([p for p, _ in got]).tobytes() == want.positions.tobytes()
    assert all(n is None for _, n in got)
    result = bake.result()
    pos, nrm = result.frames(5, 9, normals=False)[key]
    assert nrm is None and pos.tobytes() == want.positions[5:9].tobytes()
    assert result.frames(5, 9)[key][1].tobytes() == want.normals[5:9].tobytes()

def _flat_morph_grid(b, n=6):
    """An n x n grid without NORMAL whose one morph target lifts vertex (i, j) by i * j,
    animated 0 -> 1; vertex 7 is far out at (1e15, 0, 0) and a STEP node scale of 1e30 at t = 1
    overflows float32 there only."""
    from gltfbake.gltf.builder import ARRAY_BUFFER

    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    pos = np.stack([i, j, 0 * i], -1).reshape(-1, 3).astype(float)
    pos[7] = [1e15, 0, 0]
    lift = np.zeros_like(pos)
    lift[:, 2] = (i * j).reshape(-1)
    tri = np.array([[a * n + c, (a + 1) * n + c, a * n + c + 1] for a in range(n - 1) for c in range(n - 1)])
    attrs = {"POSITION": b.accessor(pos, target=ARRAY_BUFFER)}
    m = b.add("meshes", {"primitives": [{"attributes": attrs, "indices": b.accessor(tri.reshape(-1).astype(np.uint16)),
                                         "targets": [{"POSITION": b.accessor(lift, target=ARRAY_BUFFER)}]}]})
    node = b.node(root=True, mesh=m, weights=[0.0])
    b.clip("lift", [(node, "weights", [0, 1], [0.0, 1.0], "LINEAR"),
                    (node, "scale", [0, 1], [[1, 1, 1], [1e30, 1e30, 1e30]], "STEP")])


def test_a_reordered_flat_morphed_bake_keeps_its_faces_and_names_the_files_vertex(build):
    from gltfbake import Bake
    from gltfbake.gltf.builder import GltfBuilder
    from gltfbake.errors import GltfError

    b = GltfBuilder()
    _flat_morph_grid(b)
    asset = build(b)
    bake = Bake(asset, times=[0.0, 0.25, 0.5, 1.0])
    (key,) = [pr.key for pr in bake.prims]
    order = np.random.default_rng(2).permutation(36)
    moved = bake.reordered({key: order})
    want, got = bake.frames(0, 3)[key], moved.frames(0, 3)[key]
    np.testing.assert_allclose(want[0][2, 5 * 6 + 5], [5, 5, 0.5 * 25], rtol=1e-6)  # weight 0.5 at t = 0.5
    assert got[0].tobytes() == want[0][:, order].tobytes()
    assert got[1].tobytes() == want[1].tobytes()  # face normals: the faces keep their order
    assert np.flatnonzero(order == 7)[0] != 7
    for b_ in (bake, moved):
        with pytest.raises(GltfError, match=r"positions are not finite at t = 1 s, vertex 7 "):
            b_.frames(3, 4)


def test_a_signal_while_the_pool_starts_does_not_hang_the_exit():
    """SIGTERM arriving while the kept pool starts its first worker (the signal is sent from
    inside Thread.start, once the thread runs: the timing is exact, not raced).  Raised there, the interrupt leaves
    that worker unknown to concurrent.futures' exit hook, and the interpreter would wait for it
    forever; the kernel shuts the interrupted pool down, which wakes every worker, and the
    process exits.  A real
    child process: the point is its exit."""
    import subprocess
    import sys

    script = """
import os, signal, sys, threading
from gltfbake.skin import kernel

def interrupt(signum, frame):
    raise KeyboardInterrupt

signal.signal(signal.SIGTERM, interrupt)
start = threading.Thread.start

def start_then_signal(self):
    start(self)
    os.kill(os.getpid(), signal.SIGTERM)

threading.Thread.start = start_then_signal
try:
    kernel.map_tasks(abs, [-1, -2, -3, -4], threads=2)
except KeyboardInterrupt:
    print("interrupted", flush=True)
threading.Thread.start = start
sys.exit(143)
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert (r.returncode, r.stdout) == (143, "interrupted\n"), r.stderr


def test_calls_on_two_threads_with_different_thread_counts_both_finish():
    """Library use: one thread's calls ask for 2 workers, another's for 3, so the kept pool is
    retired again and again while the other thread may be submitting to it; every call still
    gets its results (a retired pool is shut down only when no call uses it)."""
    import threading

    from gltfbake.skin import kernel

    errors, done = [], []

    def calls(threads):
        try:
            for _ in range(150):
                assert kernel.map_tasks(lambda x: x * x, list(range(8)), threads=threads) == [x * x for x in range(8)]
            done.append(threads)
        except Exception as exc:  # (reported below, in the test's thread)
            errors.append(repr(exc))

    workers = [threading.Thread(target=calls, args=(n,)) for n in (2, 3)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(120)
    assert errors == [] and sorted(done) == [2, 3]


def _native_or_skip(name):
    from gltfbake.skin import kernel

    fn = getattr(kernel.NATIVE, name, None)
    if fn is None:
        pytest.skip("the optional C module (gltfbake/skin/_interleave.c) is not built here")
    return fn


def _rows_with_edges(rng, f, v):
    """[f, v, 3] float32 rows of every magnitude, with rows and vertices equal to row 0 (still),
    and a -0.0, a NaN and an infinity in some rows."""
    pos = (rng.standard_normal((f, v, 3)) * rng.choice([1e-30, 1.0, 1e30], (f, 1, 1))).astype(np.float32)
    pos[1] = pos[0]
    pos[2, : v // 2] = pos[0, : v // 2]
    pos[3, 0, 1] = -0.0
    pos[4, v - 1, 2] = np.nan
    pos[5, v // 2, 0] = np.inf
    return pos


@pytest.mark.parametrize("v", [1, 3, 4, 5, 7, 650, 1031])
def test_delta_stats_are_what_numpy_reduces(v):
    """kernel.delta_stats (the C module's one pass of the glTF replay and the USD extents):
    ``src - base`` written into a slice of a larger array (rows 2 * V * 12 bytes apart, every
    alignment mod 16), the moving vertices (a component != 0, NaN moving, -0.0 not), the -0.0
    and NaN flags, and where neither flag is set exactly numpy's min and max."""
    delta_stats = _native_or_skip("delta_stats")
    rng = np.random.default_rng(v)
    f = 8
    pos = _rows_with_edges(rng, f, v)
    base = pos[0].copy()
    for b in (base, None):
        for start in (0, 1, 2, 3):
            big = np.full((f, 2, v + 4, 3), 7.0, np.float32)
            out = big[:, 0, start:start + v]
            out = out if out.strides[-2:] == (12, 4) else None
            counts, lo, hi = np.empty(f, np.int64), np.empty((f, 3), np.float32), np.empty((f, 3), np.float32)
            flags = np.empty(f, np.uint8)
            delta_stats(pos, b, out, counts, lo, hi, flags)
            with np.errstate(invalid="ignore"):
                want = pos - b if b is not None else pos
            if out is not None:
                assert out.tobytes() == np.ascontiguousarray(want).tobytes()
                assert np.all(big[:, 1] == 7.0) and np.all(big[:, 0, :start] == 7.0)
            assert counts.tolist() == (want != 0).any(axis=2).sum(axis=1).tolist()
            bits = want.reshape(f, -1).view(np.int32)
            assert ((flags & 1) != 0).tolist() == (bits == np.int32(-2**31)).any(axis=1).tolist()
            assert ((flags & 2) != 0).tolist() == np.isnan(want).reshape(f, -1).any(axis=1).tolist()
            ok = flags == 0
            assert lo[ok].tobytes() == want.min(axis=1)[ok].tobytes()
            assert hi[ok].tobytes() == want.max(axis=1)[ok].tobytes()


def test_delta_stats_refuses_arrays_it_was_not_made_for():
    delta_stats = _native_or_skip("delta_stats")
    src = np.zeros((2, 4, 3), np.float32)
    outs = np.empty(2, np.int64), np.empty((2, 3), np.float32), np.empty((2, 3), np.float32), np.empty(2, np.uint8)
    with pytest.raises(ValueError):
        delta_stats(src.astype(np.float64), None, None, *outs)
    with pytest.raises(ValueError):  # rows not packed
        delta_stats(np.zeros((2, 4, 6), np.float32)[:, :, ::2], None, None, *outs)
    with pytest.raises(ValueError, match="overlap"):
        delta_stats(src, None, src, *outs)
    with pytest.raises(ValueError, match="wrong size"):
        delta_stats(src, np.zeros((3, 3), np.float32), None, *outs)
    with pytest.raises(ValueError, match="wrong size"):
        delta_stats(src, None, None, np.empty(3, np.int64), *outs[1:])
    # an output over the base, or a result inside what is read: refused, not rows computed from
    # cells already overwritten
    shared = np.zeros((3, 4, 3), np.float32)
    with pytest.raises(ValueError, match="overlap"):
        delta_stats(src, shared[0], shared[0:2], *outs)
    with pytest.raises(ValueError, match="overlap"):
        delta_stats(shared[:2], None, None, outs[0], shared[1].reshape(-1)[:6].reshape(2, 3), *outs[2:])
    raw = np.zeros(40, np.uint8)  # counts misaligned, or not 8-byte integers
    with pytest.raises(ValueError, match="wrong size or type"):
        delta_stats(src, None, None, raw[1:17], *outs[1:])
    with pytest.raises(ValueError, match="wrong size or type"):
        delta_stats(src, None, None, outs[0], np.zeros(24, np.uint8), *outs[2:])


def test_bounds_json_is_pythons_float_repr():
    """The C module's bounds_json (Ryu's shortest digits, written as Python writes a float)
    against ``"%r"`` of the same float32 values as doubles: random bit patterns over every
    exponent, subnormals, powers of two and their neighbours (where the shortest interval is
    lopsided), integers, and the switches to exponent notation (1e-05, 1e+16)."""
    bounds_json = _native_or_skip("bounds_json")
    rng = np.random.default_rng(5)
    v = rng.integers(0, 2**32, 200_000, dtype=np.uint64).astype(np.uint32).view(np.float32)
    two = np.float32(2.0) ** np.arange(-149, 128).astype(np.float32)
    edges = np.concatenate([two, np.nextafter(two, np.float32(np.inf)), np.nextafter(two, np.float32(0)),
                            np.arange(-2000, 2000, dtype=np.float32), np.float32(0.001) * np.arange(1, 5000),
                            np.array([0.0, -0.0, 1e16, 9.999e15, 1.2345678e16, 1e-5, 1e-4, 9.99e-5, 3.4028235e38,
                                      1.4e-45, 0.1, 0.3, 1.0 / 3.0], np.float32)]).astype(np.float32)
    v = np.concatenate([v[np.isfinite(v)], edges, -edges])
    v = v[: len(v) // 6 * 6].reshape(-1, 2, 3)
    lo, hi = np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1])
    got = bounds_json(lo, hi, 7, "{", ":", "/", "}")
    want = ["{%d:[%r,%r,%r]/[%r,%r,%r]}" % (7 + k, *top, *bottom)
            for k, (bottom, top) in enumerate(zip(lo.tolist(), hi.tolist()))]
    assert got == want
    with pytest.raises(ValueError, match="finite"):
        bounds_json(np.array([[np.inf]], np.float32), np.zeros((1, 1), np.float32), 0, "", "", "", "")
    import sys

    z = np.zeros((2, 1), np.float32)
    with pytest.raises(ValueError, match="out of range"):  # the second number would wrap to negative
        bounds_json(z, z, sys.maxsize, "", "", "", "")
    assert bounds_json(np.zeros((0, 1 << 60), np.float32)[:, :0].reshape(0, 0), np.zeros((0, 0), np.float32), 0,
                       "", "", "", "") == []


def test_touch_faults_in_a_buffer_and_leaves_a_read_only_one_alone():
    touch = _native_or_skip("touch")
    a = np.empty(3 * 4096 + 5, np.uint8)
    touch(a)
    assert a[0] == 0
    with pytest.raises((BufferError, TypeError, ValueError)):
        touch(b"read only")


@pytest.mark.parametrize("suffix", [".glb", ".gltf", ".usda", ".usdc"])
def test_the_c_passes_of_the_replay_and_usd_write_the_bytes_numpy_writes(tmp_path, monkeypatch, suffix):
    """A many-primitive bake (several chunks, so the next chunk's arrays are made on their own
    thread) written with the C module's delta_stats, bounds_json and touch, and with
    GLTFBAKE_KERNEL=numpy (none of them): the same files."""
    _native_or_skip("delta_stats")
    if suffix.startswith(".usd"):
        pytest.importorskip("pxr")
    from gltfbake.engine import frames
    from gltfbake.samples import many_primitives

    src = tmp_path / "many.glb"
    many_primitives(primitives=6, joints=8, vertices=(20, 300), duration=4.0).save(src)
    monkeypatch.setattr(frames, "CHUNK_BYTES", 200_000)  # a few frames a chunk
    out = []
    for env in ("", "numpy"):
        monkeypatch.setenv("GLTFBAKE_KERNEL", env)
        (tmp_path / (env or "c")).mkdir()
        path = tmp_path / (env or "c") / f"out{suffix}"  # (a .gltf names its .bin)
        gltfbake.write(gltfbake.bake(gltfbake.load(src), fps=30), path)
        out.append(path.read_bytes() + (path.with_suffix(".bin").read_bytes() if suffix == ".gltf" else b""))
    assert out[0] == out[1]
