"""Hostile input and misuse, one class of attack at a time: every case is built here,
run through the real command (in this process, or in a child where memory, a hang or a signal is
what is judged), and judged by what a pipeline would see: the exit status, one line on stderr,
what is left on disk, the child's peak memory and that it ends."""
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zipfile

import numpy as np
import pytest

import gltfbake
from gltfbake.samples import arm2d
from shared import ARM, REPO, outputs
from shared import run_capped as capped_run
from shared import invoke as cli
PNG = (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x01\x00\x00\x00\x01\x08\x02\x00\x00\x00\x90wS\xde\x00"
       b"\x00\x00\x0cIDATx\x9cc\xf8\xcf\xc0\x00\x00\x03\x01\x01\x00\xc9\xfe\x92\xef\x00\x00\x00\x00IEND\xaeB`\x82")


PEAK = ("import sys\nfrom gltfbake.bench import peak_rss_kb\nfrom gltfbake.cli import main\ntry:\n"
        "    main(sys.argv[2:], prog_name='gltfbake')\nfinally:\n    open(sys.argv[1], 'w').write(str(peak_rss_kb()))\n")


def run(*args, cwd=None, timeout=120):
    """The command in a child; returns (CompletedProcess, the child's own peak RSS in MB).  The
    child reports /proc's VmHWM, which starts again at exec: RUSAGE_CHILDREN's ru_maxrss carries
    this (pytest) process's pages over the fork, and keeps the largest of all earlier children."""
    fd, rss = tempfile.mkstemp(prefix="peak-")
    os.close(fd)
    try:
        r = subprocess.run([sys.executable, "-c", PEAK, rss, *map(str, args)], capture_output=True, text=True,
                           cwd=cwd, timeout=timeout, env={**os.environ, "PYTHONWARNINGS": ""})
        with open(rss) as fh:
            kb = fh.read()
    finally:
        os.unlink(rss)
    return r, int(kb) / 1024 if kb else float("inf")  # no report: the child died before its end


def one_error_line(r, code, *words):
    assert r.returncode == code, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert "Traceback" not in r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def textured_arm(folder, image_uri="skin.png", name="arm.gltf"):
    """The arm sample as .gltf + .bin + a PNG beside it, with a textured material."""
    b = arm2d()
    b.gltf["images"] = [{"uri": image_uri}]
    b.gltf["textures"] = [{"source": 0}]
    b.gltf["materials"] = [{"name": "skin", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    b.gltf["meshes"][0]["primitives"][0]["material"] = 0
    path = os.path.join(folder, name)
    b.save(path)
    if image_uri == "skin.png":
        with open(os.path.join(folder, "skin.png"), "wb") as f:
            f.write(PNG)
    return path


def snapshot(folder) -> dict:
    out = {}
    for root, _, files in os.walk(folder):
        for f in files:
            p = os.path.join(root, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, folder)] = fh.read()
    return out


# -- never overwrite what the bake reads ---------------------------------------------------

def test_outputs_that_are_inputs_are_refused_before_anything_is_written(tmp_path):
    src = textured_arm(tmp_path)
    glb = tmp_path / "arm.glb"
    gltfbake.load(src)  # sanity: the asset is fine
    assert cli("bake", src, "-o", glb).returncode == 0
    assert cli("bake", src, "-o", tmp_path / "a.npz").returncode == 0
    os.link(glb, tmp_path / "hard.glb")
    os.symlink(glb, tmp_path / "soft.glb")
    os.symlink(glb, tmp_path / "soft.png")  # pictures' names (any other is refused before this check)
    os.symlink(tmp_path / "a.npz", tmp_path / "npz.gif")
    os.symlink(tmp_path / "a.npz", tmp_path / "npz.png")  # (compare --plot's pictures are .png)
    before = snapshot(tmp_path)
    cases = [
        ("bake", glb, "-o", glb),                               # the input itself
        ("bake", glb, "-o", tmp_path / "hard.glb"),             # a hard link to it
        ("bake", glb, "-o", tmp_path / "soft.glb"),             # a symlink to it
        ("bake", "arm.glb", "-o", "./arm.glb"),                 # ./x versus x
        ("bake", src, "-o", tmp_path / "arm.gltf"),             # .gltf over its own JSON
        ("bake", src, "-o", tmp_path / "other" / ".." / "arm.npz", "--depfile", src),   # depfile = input
        ("bake", src, "-o", tmp_path / "skin.png", "--format", "glb"),                  # over its image
        ("bake", src, "-o", tmp_path, "--format", "obj"),       # a folder output holding the input
        ("bake", src, "-o", tmp_path, "--format", "vat"),       # the same, textures
        ("preview", glb, "-o", tmp_path / "soft.png"),          # a picture over (a link to) the input
        ("preview", src, "-o", tmp_path / "skin.png"),          # a picture over the input's image
        ("preview", tmp_path / "a.npz", "-o", tmp_path / "npz.gif"),                    # over its NPZ
        ("compare", tmp_path / "a.npz", src, "--plot", tmp_path / "npz.png"),           # a plot over (a link to) A
        ("compare", tmp_path / "a.npz", src, "--plot", tmp_path / "skin.png"),          # over B's image
    ]
    (tmp_path / "other").mkdir()
    for args in cases:
        r = cli(*args, cwd=tmp_path)
        one_error_line(r, 2, "refusing to write")
    # the .gltf output whose companion .bin is the input's buffer
    arm2d().save(tmp_path / "y.gltf")
    os.rename(tmp_path / "y.bin", tmp_path / "shared.bin")
    doc = json.loads((tmp_path / "y.gltf").read_text())
    doc["buffers"][0]["uri"] = "shared.bin"
    (tmp_path / "y.gltf").write_text(json.dumps(doc))
    before_x = (tmp_path / "shared.bin").read_bytes()
    r = cli("bake", tmp_path / "y.gltf", "-o", tmp_path / "shared.gltf")
    one_error_line(r, 2, "shared.bin")
    assert (tmp_path / "shared.bin").read_bytes() == before_x and not (tmp_path / "shared.gltf").exists()
    after = snapshot(tmp_path)
    for k, v in before.items():
        assert after[k] == v, k


def test_batch_refuses_jobs_that_overwrite_inputs_or_each_other(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    shutil.copy(os.path.join(REPO, "samples", "arm2d.glb"), a / "arm.glb")
    shutil.copy(os.path.join(REPO, "samples", "arm2d.glb"), b / "arm.glb")
    os.symlink(a, tmp_path / "alias")
    r = cli("batch", a / "arm.glb", "-o", "{dir}/{name}")
    one_error_line(r, 2, "overwrite the input")
    # two jobs, one real output file (the folder reached through a symlink): caught by real path
    r = cli("batch", a / "arm.glb", b / "arm.glb", "-o", str(tmp_path / "out" / "{stem}.npz"))
    one_error_line(r, 2, "would both write")
    (tmp_path / "o1").mkdir()
    os.symlink(tmp_path / "o1", tmp_path / "o2")
    r = cli("batch", a / "arm.glb", tmp_path / "alias" / "arm.glb", "-o", "{dir}/../o1/x.npz")
    one_error_line(r, 2, "would both write")
    assert os.listdir(tmp_path / "o1") == []


# -- memory bounded before it is spent -----------------------------------------------------

def _tiny_doc(**extra):
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    import base64

    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
           "bufferViews": [{"buffer": 0, "byteLength": 36}],
           "buffers": [{"byteLength": 36, "uri": "data:application/octet-stream;base64," + base64.b64encode(pos).decode()}]}
    doc.update(extra)
    return doc


def test_absurd_declared_sizes_are_refused_before_allocating(tmp_path):
    # in a child process: its peak RSS is what is judged
    doc = _tiny_doc()
    doc["accessors"].append({"componentType": 5125, "count": 510_000_000, "type": "SCALAR"})  # no data: zeros
    doc["meshes"][0]["primitives"][0]["indices"] = 1
    (tmp_path / "idx.gltf").write_text(json.dumps(doc))
    assert os.path.getsize(tmp_path / "idx.gltf") < 3000
    r, peak = run("bake", tmp_path / "idx.gltf", "-o", tmp_path / "o.npz", "--max-output-gb", 1)
    one_error_line(r, 1, "GiB")
    assert peak < 300, peak
    doc = _tiny_doc()
    doc["accessors"][0] = {"componentType": 5126, "count": 179_000_000, "type": "VEC3"}
    (tmp_path / "pos.gltf").write_text(json.dumps(doc))
    r, peak = run("bake", tmp_path / "pos.gltf", "-o", tmp_path / "o.npz", "--max-output-gb", 1)
    one_error_line(r, 1, "GiB")
    assert peak < 300, peak
    r, peak = run("bake", ARM, "-o", tmp_path / "o.npz", "--frames", 1_000_000_000)
    assert r.returncode == 2 and peak < 300
    with pytest.raises(gltfbake.GltfbakeError):
        gltfbake.bake(gltfbake.load(ARM), times=np.zeros(10_000_001)).result()
    assert os.listdir(tmp_path) == ["idx.gltf", "pos.gltf"]


def test_long_clip_on_many_nodes_streams_in_bounded_memory(tmp_path):
    """A 1-hour clip at 30 fps on a 101-node rig holding a 3-vertex mesh: 1.3 MB of PC2."""
    # in a child process: its peak RSS is what is judged
    from gltfbake.gltf.builder import GltfBuilder

    b = GltfBuilder()
    pos = b.accessor(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32))
    mesh = b.add("meshes", {"primitives": [{"attributes": {"POSITION": pos}}]})
    nodes = [b.node(root=True)] + [b.node() for _ in range(99)]
    for parent, child in zip(nodes, nodes[1:]):
        b.gltf["nodes"][parent]["children"] = [child]
    b.gltf["nodes"][nodes[-1]]["children"] = [b.node(mesh=mesh)]
    b.clip("long", [(nodes[0], "translation", np.array([0.0, 3600.0]), np.array([[0, 0, 0], [1, 0, 0]]), "LINEAR")])
    b.save(tmp_path / "long.glb")
    r, peak = run("bake", tmp_path / "long.glb", "-o", tmp_path / "pc", "--format", "pc2", "-q", timeout=300)
    assert r.returncode == 0, r.stderr
    (name,) = [n for n in outputs(tmp_path / "pc") if n.endswith(".pc2")]
    assert os.path.getsize(tmp_path / "pc" / name) == 32 + 108_001 * 36
    assert peak < 300, peak


def test_compare_refuses_npz_members_that_claim_more_than_they_hold(tmp_path):
    good = tmp_path / "g.npz"
    assert cli("bake", ARM, "-o", good, "--frames", 3).returncode == 0
    bad = tmp_path / "b.npz"
    import io

    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename.endswith("positions.npy"):
                f = io.BytesIO(data)
                np.lib.format.read_magic(f)
                np.lib.format.read_array_header_1_0(f)
                head = io.BytesIO()
                np.lib.format.write_array_header_1_0(head, {"descr": "<f4", "fortran_order": False,
                                                            "shape": (3, 300_000_000, 3)})
                data = head.getvalue() + data[f.tell():]
            dst.writestr(info, data)
    r, peak = run("compare", bad, good)  # in a child process: its peak RSS is what is judged
    one_error_line(r, 1, "declares shape")
    assert peak < 300, peak


def test_only_regular_files_are_read_and_nothing_hangs(tmp_path):
    # in a child process: a read that blocks on a FIFO must end at the timeout, not hang the suite
    fifo = tmp_path / "in.glb"
    os.mkfifo(fifo)
    r, _ = run("bake", fifo, "-o", tmp_path / "o.npz", timeout=30)
    one_error_line(r, 1, "FIFO")
    r, _ = run("bake", "/dev/zero", "-o", tmp_path / "o.npz", timeout=30)
    one_error_line(r, 1, "not a regular file")
    d = tmp_path / "uri"
    d.mkdir()
    os.mkfifo(d / "buf.bin")
    doc = _tiny_doc()
    doc["buffers"][0]["uri"] = "buf.bin"
    (d / "a.gltf").write_text(json.dumps(doc))
    r, _ = run("bake", d / "a.gltf", "-o", tmp_path / "o.npz", timeout=30)
    one_error_line(r, 1, "/buffers/0/uri", "FIFO")
    src = textured_arm(d, image_uri="img.png")
    os.mkfifo(d / "img.png")
    r, _ = run("bake", src, "-o", tmp_path / "o.glb", timeout=30)
    assert r.returncode == 0 and "/images/0/uri" in r.stderr and "FIFO" in r.stderr  # warned, texture dropped


def test_a_million_node_chain_is_linear(tmp_path):
    """Depth levels in linear time and the world matrices of a deep chain by contraction."""
    # in a child process: the timeout ends a quadratic regression instead of stalling the suite
    n = 200_000
    doc = _tiny_doc()
    doc["nodes"] = [{"children": [i + 1], "translation": [0.001, 0, 0]} for i in range(n - 1)] + [{"mesh": 0}]
    (tmp_path / "chain.gltf").write_text(json.dumps(doc))
    r, _ = run("bake", tmp_path / "chain.gltf", "-o", tmp_path / "c.npz", timeout=240)
    assert r.returncode == 0, r.stderr
    with np.load(tmp_path / "c.npz") as z:
        p = z[f"node{n - 1}_mesh0_prim0/positions"][0]
    np.testing.assert_allclose(p[0], [0.001 * (n - 1), 0, 0], rtol=1e-6)


def test_deep_world_matrices_equal_level_by_level(monkeypatch):
    """The contracted, pointer-jumping evaluation is the same maths as the level loop."""
    from gltfbake.evaluate import scene

    asset = gltfbake.load(os.path.join(REPO, "samples", "arm2d.glb"))
    hier = asset.hierarchy
    clip = asset.clip(0)
    t = np.linspace(0, 1, 7)
    ref = hier.world_matrices(hier.local_matrices(t, clip))
    monkeypatch.setattr(scene, "DEEP", 0)
    deep = hier.world(t, clip, needed=range(len(hier.parents)))
    np.testing.assert_allclose(deep, ref, rtol=0, atol=1e-12)
    only = hier.world(t, None, needed=[3])
    np.testing.assert_allclose(only[:, 3], hier.world_matrices(hier.local_matrices(t, None))[:, 3], atol=1e-12)


# -- signals ------------------------------------------------------------------------------------

def _big_rig(tmp_path):
    from gltfbake.samples import scalable_rig

    path = tmp_path / "rig.glb"
    scalable_rig(vertices=60_000, joints=16, duration=20.0).save(path)
    return path


def _temps(folder):
    return [n for n in os.listdir(folder) if n.startswith(".gltfbake-")]


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGHUP, 129), (signal.SIGINT, 130)])
def test_termination_signals_clean_up_like_ctrl_c(tmp_path, sig, code):
    # a real process: the signal is delivered to it, and its handlers are what is judged
    rig = _big_rig(tmp_path)
    out = tmp_path / "frames"
    old = tmp_path / "old.npz"
    old.write_bytes(b"keep me")
    for fmt, target in (("obj", out), ("npz", old)):
        for _attempt in range(3):  # on a loaded machine a bake can finish before the signal lands: try again
            p = subprocess.Popen([sys.executable, "-m", "gltfbake", "bake", rig, "-o", target, "--format", fmt,
                                  "--fps", "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            deadline = time.monotonic() + 60
            while not _temps(tmp_path) and time.monotonic() < deadline and p.poll() is None:
                time.sleep(0.02)
            p.send_signal(sig)
            _, err = p.communicate(timeout=60)
            committed = out.exists() if fmt == "obj" else old.read_bytes() != b"keep me"
            if p.returncode != 0 and not committed:
                break
            # it finished (or had committed its whole output) before the signal landed
            if fmt == "obj":
                shutil.rmtree(out, ignore_errors=True)
            else:
                old.write_bytes(b"keep me")
        assert p.returncode == code, err
        assert "Traceback" not in err and err.strip().startswith(f"error: interrupted ({signal.Signals(sig).name}); ")
        assert _temps(tmp_path) == []
    assert not out.exists()
    assert old.read_bytes() == b"keep me"


def test_a_hangup_ignored_as_nohup_ignores_it_does_not_end_the_bake(tmp_path):
    # a real process, started as nohup starts it (SIGHUP ignored), then sent SIGHUP mid-bake
    rig = _big_rig(tmp_path)
    out = tmp_path / "out.npz"
    p = subprocess.Popen(["sh", "-c", 'trap "" HUP; exec "$@"', "sh", sys.executable, "-m", "gltfbake", "bake", rig,
                          "-o", out, "--fps", "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not _temps(tmp_path) and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.02)
    landed = p.poll() is None
    p.send_signal(signal.SIGHUP)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 0 and "interrupted" not in err, err
    assert out.exists() and _temps(tmp_path) == []
    if not landed:
        pytest.skip("the bake ended before the hangup could be sent")


def test_batch_workers_stop_with_their_parent(tmp_path):
    rig = _big_rig(tmp_path)
    ins = []
    for i in range(4):
        shutil.copy(rig, tmp_path / f"r{i}.glb")
        ins.append(tmp_path / f"r{i}.glb")
    (tmp_path / "out").mkdir()
    # a real process: its worker processes and SIGTERM are what is judged
    p = subprocess.Popen([sys.executable, "-m", "gltfbake", "batch", *ins, "-o", str(tmp_path / "out" / "{stem}"),
                          "--format", "obj", "--fps", "60", "-j", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    children = []
    deadline = time.monotonic() + 60
    while p.poll() is None and not (children and _temps(tmp_path / "out")) and time.monotonic() < deadline:
        time.sleep(0.02)  # until the workers are registered as children and one is writing
        children = _children(p.pid) if p.poll() is None else []
    if p.poll() is not None:
        p.communicate()
        pytest.skip("the batch ended before its workers could be seen writing")
    assert children and _temps(tmp_path / "out"), "no workers were writing within 60 s"
    p.send_signal(signal.SIGTERM)
    p.communicate(timeout=60)
    assert p.returncode == 143
    deadline = time.monotonic() + 30  # the workers end on their parent-death signal: wait for that, bounded
    while any(_running(c) for c in children) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not any(_running(c) for c in children)
    assert _temps(tmp_path / "out") == [] and os.listdir(tmp_path / "out") == []


def _running(pid) -> bool:
    return os.path.exists(f"/proc/{pid}") and _state(pid) not in ("Z", "gone")


def _children(pid):
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(x) for x in f.read().split()]
    except OSError:
        pytest.skip("/proc children not available")


def _state(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "gone"


def test_a_killed_run_leaves_only_a_hidden_temp_that_the_next_run_removes(tmp_path):
    rig = _big_rig(tmp_path)
    out = tmp_path / "o.npz"
    # a real process: SIGKILL ends it with no chance to clean up
    p = subprocess.Popen([sys.executable, "-m", "gltfbake", "bake", rig, "-o", out, "--fps", "60"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not _temps(tmp_path) and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.02)
    if p.poll() is not None:
        pytest.skip("the bake ended before its temporary output could be seen")
    p.kill()
    p.wait()
    left = _temps(tmp_path)
    assert left and not out.exists()
    r = cli("bake", ARM, "-o", out, "-q")
    assert r.returncode == 0 and _temps(tmp_path) == []


# -- names from the file never escape -o -----------------------------------------------------

def test_clip_names_from_the_file_cannot_escape_the_output(tmp_path):
    b = arm2d()
    b.gltf["animations"][0]["name"] = ".."
    b.gltf["animations"][1]["name"] = "../../evil\n/CON"
    inner = tmp_path / "in"
    inner.mkdir()
    b.save(inner / "arm.glb")
    for fmt in ("obj", "pc2", "mdd", "vat"):
        r = cli("bake", inner / "arm.glb", "-o", inner / fmt, "--format", fmt, "--all-animations", "--fps", 5)
        assert r.returncode == 0, r.stderr
        subs = sorted(outputs(inner / fmt))
        assert all(os.sep not in s and s not in (".", "..") and not s.startswith(".") for s in subs), subs
    r = cli("bake", inner / "arm.glb", "-o", inner / "all.npz", "--all-animations", "--fps", 5)
    assert r.returncode == 0
    with zipfile.ZipFile(inner / "all.npz") as z:
        assert all(".." not in n.split("/") and "\n" not in n for n in z.namelist())
    assert sorted(os.listdir(tmp_path)) == ["in"]


def test_safe_name_replaces_dots_slashes_reserved_and_control_names():
    from gltfbake.io.names import safe_name, unique_names

    assert safe_name("..", "x") == "x" and safe_name("a/b", "x") == "a_b" and safe_name("CON", "x") == "_CON"
    assert safe_name("\x00\x1f", "x") == "x" and len(safe_name("a" * 500, "x")) == 64
    assert unique_names(["Walk", "walk", "a/b", "a_b"], ["0", "1", "2", "3"]) == ["Walk", "walk_2", "a_b", "a_b_2"]


# -- a failed bake leaves nothing new; re-bakes replace ----------------------------------------

def test_failed_bakes_leave_nothing_and_rebakes_replace(tmp_path):
    for fmt in ("obj", "pc2", "mdd"):  # refused after the folder would have been made
        r = cli("bake", ARM, "-o", tmp_path / fmt, "--format", fmt, "-a", "nosuch")
        assert r.returncode == 2 and not (tmp_path / fmt).exists(), (fmt, r.stderr)  # a clip the asset lacks
    r = cli("bake", ARM, "-o", tmp_path / "new" / "pc", "--format", "pc2", "--times", "0,0.1,0.5")
    assert r.returncode == 2 and not (tmp_path / "new").exists()  # uneven: refused, the parent made for it gone
    r = cli("bake", ARM, "-o", tmp_path / "x.gltf", "--times", "0,1e39")
    assert r.returncode == 2 and os.listdir(tmp_path) == []
    r = cli("bake", ARM, "-o", tmp_path / "x.npz", "--depfile", tmp_path / "no" / "such" / "x.d")
    assert r.returncode == 3 and os.listdir(tmp_path) == []
    frames = tmp_path / "frames"
    assert cli("bake", ARM, "-o", frames, "--format", "obj").returncode == 0
    assert len(outputs(frames)) == 31
    assert cli("bake", ARM, "-o", frames, "--format", "obj", "--frames", 5).returncode == 0
    assert sorted(outputs(frames)) == [f"arm2d_{k:04d}.obj" for k in range(5)]
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("precious")
    r = cli("bake", ARM, "-o", mine, "--format", "obj")
    one_error_line(r, 3, "not a gltfbake output")
    assert os.listdir(mine) == ["notes.txt"]
    long = tmp_path / ("n" * 246 + ".npz")
    r = cli("bake", ARM, "-o", long, "-q")
    assert r.returncode == 0 and long.exists(), r.stderr


# -- every value written is valid for its format -------------------------------------------

def test_values_a_format_cannot_hold_are_usage_errors(tmp_path):
    for args in (("-o", tmp_path / "a.glb", "--times", "0,1e39"), ("-o", tmp_path / "m", "--format", "mdd",
                 "--times", "0,1e300"), ("-o", tmp_path / "p", "--format", "pc2", "--fps", "1e-300"),
                 ("-o", tmp_path / "p", "--format", "pc2", "--frame-start", "1e40"),
                 ("-o", tmp_path / "p", "--format", "pc2", "--frame-start", str(2**40))):
        r = cli("bake", ARM, *args)
        one_error_line(r, 2)
    assert os.listdir(tmp_path) == []


def test_what_writers_copy_is_validated(tmp_path):
    src = textured_arm(tmp_path)
    doc = json.loads(open(src).read())
    doc["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["index"] = -1
    doc["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"] = ["red", 1, 1]
    doc["textures"].append({"source": 5, "sampler": 9})
    doc["materials"].append({"normalTexture": {"index": 1}, "occlusionTexture": {"index": "x"}})
    doc["meshes"][0]["primitives"].append(dict(doc["meshes"][0]["primitives"][0], material=1))
    (tmp_path / "bad.gltf").write_text(json.dumps(doc))
    for out, fmt in ((tmp_path / "o.glb", "glb"), (tmp_path / "objs", "obj")):
        r = cli("bake", tmp_path / "bad.gltf", "-o", out, "--format", fmt)
        assert r.returncode == 0, r.stderr
        assert "warning:" in r.stderr and "texture -1 does not exist" in r.stderr
    from tools import validate

    (report,) = validate(tmp_path / "o.glb")
    assert [i for i in report["issues"]["messages"] if i["severity"] <= 1] == []
    r = cli("bake", tmp_path / "bad.gltf", "-o", tmp_path / "s.glb", "--strict")
    one_error_line(r, 1, "/materials/0")
    # a missing image file: the geometry is still baked, an error only with --strict
    os.unlink(tmp_path / "skin.png")
    for out, fmt in ((tmp_path / "m.glb", "glb"), (tmp_path / "mobj", "obj")):
        r = cli("bake", src, "-o", out, "--format", fmt)
        assert r.returncode == 0 and "skin.png" in r.stderr and "the output cannot carry this texture" in r.stderr
    assert "map_Kd" not in (tmp_path / "mobj" / "arm.mtl").read_text()
    r = cli("bake", src, "-o", tmp_path / "strict.glb", "--strict")
    one_error_line(r, 1, "skin.png")
    assert "written" not in r.stderr and not (tmp_path / "strict.glb").exists()  # (it was "written without ...")


# -- usage errors are exit 2, input errors never exit 70 -------------------------------------

@pytest.mark.parametrize("args", [("--fps", "inf"), ("--fps", "nan"), ("--start", "nan"), ("--end", "inf"),
                                  ("--max-output-gb", "inf"), ("--max-output-gb", "nan")])
def test_non_finite_option_values_are_usage_errors(tmp_path, args):
    r = cli("bake", ARM, "-o", tmp_path / "o.npz", *args)
    assert r.returncode == 2 and "Traceback" not in r.stderr and not os.listdir(tmp_path)


@pytest.mark.parametrize("args", [
    ("bake", "--format", "vat", "--vat-width", v) for v in ("0", "-1", "nan", "inf", "1e30", "99999")] + [
    ("bake", "--scene", v) for v in ("-1", "nan", "inf", "1e30")] + [
    ("bake", "--format", "glb", "--tolerance", v) for v in ("0", "-1", "nan", "inf", "1e400")] + [
    ("bake", "--format", "glb", "--tolerance", "1e-3", "--basis", v)
    for v in ("0", "-1", "nan", "inf", "1e30", "", "global2")] + [
    ("preview", "--frames", v) for v in ("0", "-1", "nan", "1e9")] + [
    ("preview", "--size", v) for v in ("nanxnan", "infx10", "0x0", "-5x5", "99999x99999", "x")] + [
    ("preview", "--fps", v) for v in ("nan", "inf", "0", "-1")] + [
    ("batch", "--jobs", v) for v in ("0", "-1", "nan", "99999")] + [
    ("batch", "--scheduler", v) for v in ("", "nan", "local:0", "local:-1", "local:99999", "tcp://[::1")],
    ids=lambda a: " ".join(a))
def test_option_values_of_the_new_verbs_and_formats_are_one_line_usage_errors(tmp_path, args):
    verb, *opts = args
    out = ["-o", str(tmp_path / ("{stem}.npz" if verb == "batch" else "o.png" if verb == "preview" else "o"))]
    r = cli(verb, ARM, *out, *opts)
    one_error_line(r, 2, "")
    assert not os.listdir(tmp_path)


def test_bad_uris_and_stdout_output(tmp_path):
    for uri in ("a%00.bin", "\ud800.bin", "%ff%fe.bin"):
        doc = _tiny_doc()
        doc["buffers"][0]["uri"] = uri
        (tmp_path / "u.gltf").write_text(json.dumps(doc))
        r = cli("bake", tmp_path / "u.gltf", "-o", tmp_path / "o.npz")
        one_error_line(r, 1, "/buffers/0/uri")
    r = cli("bake", ARM, "-o", "-")
    assert r.returncode == 2 and r.stdout == "" and not os.path.exists("-")


def test_compare_refuses_bad_tolerance_truncated_and_foreign_npz(tmp_path):
    good = tmp_path / "g.npz"
    assert cli("bake", ARM, "-o", good, "--frames", 3).returncode == 0
    r = cli("compare", good, good, "--tolerance", "nan")
    assert r.returncode == 2
    (tmp_path / "t.npz").write_bytes(good.read_bytes()[:500])
    one_error_line(cli("compare", tmp_path / "t.npz", good), 1, "t.npz")
    np.savez(tmp_path / "flat.npz", times=np.zeros(3), **{"k/positions": np.zeros(9, np.float32)})
    one_error_line(cli("compare", tmp_path / "flat.npz", good), 1, "k/positions")
    np.savez(tmp_path / "str.npz", times=np.array(["a", "b", "c"]))
    one_error_line(cli("compare", tmp_path / "str.npz", good), 1, "times")
    r = cli("compare", good, ARM, "-a", "default")  # a clip named "default" is asked for by name
    one_error_line(r, 2, "no animation named 'default'")  # a clip that is not there: usage
    assert cli("compare", good, ARM).returncode == 0


def test_a_truncated_golden_file_fails_clearly(tmp_path):
    from gltfbake.testing import GoldenMismatch, assert_bake_matches

    golden = tmp_path / "g.npz"
    golden.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(GoldenMismatch, match="cannot be read"):
        assert_bake_matches(ARM, golden)


def test_depfile_paths_with_colons_work_in_make(tmp_path):
    if not shutil.which("make"):
        pytest.skip("make is not installed")
    d = tmp_path / "a:b c"
    d.mkdir()
    shutil.copy(ARM, d / "arm.gltf")
    assert cli("bake", "a:b c/arm.gltf", "-o", "out.npz", "--depfile", "out.d", "-q", cwd=tmp_path).returncode == 0
    (tmp_path / "Makefile").write_text("out.npz:\n\t@echo rebake\n-include out.d\n")
    r = subprocess.run(["make", "-q", "out.npz"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, (r.stdout, r.stderr, (tmp_path / "out.d").read_text())
    os.utime(d / "arm.gltf", (time.time() + 10, time.time() + 10))
    r = subprocess.run(["make", "-q", "out.npz"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 1, (r.stdout, r.stderr)


@pytest.mark.parametrize("extra", [[], ["--format", "obj"], ["--tolerance", "1e-3"], ["--skinning", "dqs"]])
def test_positions_that_overflow_float32_are_one_line_and_exit_1(tmp_path, extra):
    """A node scale of 1e30 on a vertex at 1e15 overflows float32: the bake's finite check
    names the primitive, time and vertex in one line; numpy's overflow warnings from the face
    normals of the overflowed triangles must not reach stderr."""
    from test_kernel import _flat_morph_grid

    from gltfbake.gltf.builder import GltfBuilder

    b = GltfBuilder()
    _flat_morph_grid(b)
    b.save(tmp_path / "far.glb")
    out = tmp_path / ("frames" if "obj" in extra else "out.glb")
    r = cli("bake", tmp_path / "far.glb", "-o", out, *extra)
    assert r.returncode == 1 and r.stdout == ""
    assert r.stderr.splitlines() == [f"error: {tmp_path / 'far.glb'}: node0_mesh0_prim0: positions are not finite at t = 1 s, vertex 7 "
                                     "(transforms or morph weights overflow float32)"], r.stderr
    assert not out.exists()


def _stepping_node(path, x0: float, x1: float):
    """A 3-vertex triangle on a node whose translation steps from (x0, 0, 0) to (x1, 0, 0)."""
    import base64

    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    times = np.array([0, 1], np.float32)
    moves = np.array([[x0, 0, 0], [x1, 0, 0]], np.float32)
    data = verts.tobytes() + times.tobytes() + moves.tobytes()
    views = [{"buffer": 0, "byteOffset": 0, "byteLength": 36}, {"buffer": 0, "byteOffset": 36, "byteLength": 8},
             {"buffer": 0, "byteOffset": 44, "byteLength": 24}]
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}], "bufferViews": views,
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0],
                          "max": [1, 1, 0]},
                         {"bufferView": 1, "componentType": 5126, "count": 2, "type": "SCALAR", "min": [0], "max": [1]},
                         {"bufferView": 2, "componentType": 5126, "count": 2, "type": "VEC3"}],
           "animations": [{"channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}],
                           "samplers": [{"input": 1, "output": 2, "interpolation": "STEP"}]}],
           "buffers": [{"byteLength": len(data),
                        "uri": "data:application/octet-stream;base64," + base64.b64encode(data).decode()}]}
    path.write_text(json.dumps(doc))


@pytest.mark.parametrize("out, extra", [("r.glb", []), ("r.gltf", []), ("c.glb", ["--tolerance", "1e-3"])])
def test_offsets_past_float32_from_finite_frames_are_one_line_exit_1(tmp_path, out, extra):
    """A vertex at -3e38 then +3e38: both frames finite, their offset past float32. A morph
    replay (exact or compact) cannot store it: one line naming the primitive, exit 1, nothing
    written (the exact replay was exit 70 on JSON's infinite bound, the compact one on LAPACK)."""
    _stepping_node(tmp_path / "far.gltf", -3e38, 3e38)
    r = cli("bake", tmp_path / "far.gltf", "-o", tmp_path / out, "--fps", "1", *extra)
    assert r.returncode == 1 and r.stdout == "", r.stderr
    assert len(r.stderr.splitlines()) == 1 and "node0_mesh0_prim0" in r.stderr and "float32" in r.stderr, r.stderr
    assert not (tmp_path / out).exists() and not list(tmp_path.glob("*.bin"))
    # an offset of 2e38 fits: the exact replay stores it (pygltflib reads it back); the compact
    # replay's float32 sums would not hold it (it was exit 70): refused in one line, exit 1
    _stepping_node(tmp_path / "near.gltf", -1e38, 1e38)
    r = cli("bake", tmp_path / "near.gltf", "-o", tmp_path / out, "--fps", "1", "-q", *extra)
    if extra:
        assert r.returncode == 1 and len(r.stderr.splitlines()) == 1 and "compact replay" in r.stderr, r.stderr
        assert not (tmp_path / out).exists()
    else:
        from pygltflib import GLTF2

        assert r.returncode == 0, r.stderr
        doc = GLTF2.load(str(tmp_path / out))
        assert max(doc.accessors[t["POSITION"]].max[0] for t in doc.meshes[0].primitives[0].targets) == float(np.float32(2e38))


def _scaled_twice(used: bool):
    """The arm with scales of 1e200 on two nested nodes (their product overflows float64 to inf,
    then NaN): the skin's first two joints if ``used``, else an extra joint no vertex follows."""
    b = arm2d()
    if used:
        for j in b.gltf["skins"][0]["joints"][:2]:
            b.gltf["nodes"][j]["scale"] = [1e200] * 3
        return b
    child = b.node(name="huge", scale=[1e200] * 3)
    b.gltf["nodes"][0].setdefault("children", []).append(b.node(name="big", scale=[1e200] * 3, children=[child]))
    skin = b.gltf["skins"][0]
    skin["joints"].append(child)
    ibm = np.tile(np.eye(4), (4, 1, 1))
    ibm[:3, 0, 3] = [0.0, -1.0, -2.0]  # arm2d's joints, 1 unit apart along +x; then the extra one's
    skin["inverseBindMatrices"] = b.accessor(ibm, type="MAT4")
    return b


@pytest.mark.parametrize("skinning", ["lbs", "dqs"])
def test_transforms_past_float64_are_one_line_or_harmless_without_numpy_warnings(tmp_path, skinning):
    """In a real process (where numpy's warnings reach stderr as a user sees them): a joint
    whose matrix overflows to inf and NaN is one error line and exit 1 where vertices follow it
    (dual quaternions: not an SVD failure, exit 70), and nothing at all where none does."""
    _scaled_twice(True).save(tmp_path / "used.glb")
    _scaled_twice(False).save(tmp_path / "unused.glb")
    r, _ = run("bake", tmp_path / "used.glb", "-o", tmp_path / "used.npz", "--skinning", skinning)
    assert r.returncode == 1 and not (tmp_path / "used.npz").exists()
    assert r.stderr.splitlines() == [f"error: {tmp_path / 'used.glb'}: node3_mesh0_prim0: positions are not finite at "
                                     "t = 0 s, vertex 0 (transforms or morph weights overflow float32)"], r.stderr
    r, _ = run("bake", tmp_path / "unused.glb", "-o", tmp_path / "unused.npz", "--skinning", skinning, "-q")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    arm2d().save(tmp_path / "arm.glb")  # the same arm without the extra nodes
    plain = gltfbake.bake(gltfbake.load(tmp_path / "arm.glb"), skinning=skinning).result()["node3_mesh0_prim0"]
    with np.load(tmp_path / "unused.npz") as got:
        np.testing.assert_array_equal(got["node3_mesh0_prim0/positions"], plain.positions)


@pytest.mark.parametrize("pattern, words", [
    ("o/{stem:>999999999}.npz", ["format spec", "9999"]),  # a 1 GB name, were it formatted
    ("o/{stem:>{name}}.npz", ["format spec"]),  # a width taken from a file's name
    ("o/{stem:>300}.npz", ["a file of 304 bytes", "255"]),
    ("/".join(["o"] + ["{stem}"] * 1200) + ".npz", ["a path of", "4096"]),
    ("o/{stem.upper.x}.npz", ["{stem}"]),
])
def test_batch_patterns_that_make_no_file_name_are_usage_errors(tmp_path, pattern, words):
    r = capped_run(["batch", ARM, "-o", tmp_path / pattern], 600)
    one_error_line(r, 2, "bad pattern", *words)
# -- what a writer copies from the input stays valid glTF ------------------------------------

def _triangle_with_sets(sets: dict, scale=None):
    """A moving triangle whose primitive has the vertex sets ``sets`` ({semantic: array})."""
    from gltfbake.gltf.builder import GltfBuilder

    b = GltfBuilder()
    attrs = {"POSITION": b.accessor(np.array([[-1, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32), target=34962)}
    attrs.update({sem: b.accessor(np.asarray(a, np.float32), target=34962) for sem, a in sets.items()})
    mesh = b.add("meshes", {"primitives": [{"attributes": attrs}]})
    node = b.node(root=True, mesh=mesh, **({"scale": scale} if scale else {}))
    b.clip("move", [(node, "translation", np.array([0.0, 1.0]), np.array([[0, 0, 0], [0, 1, 0]]), "LINEAR")])
    return b


def _uv_accessors(path) -> dict:
    """{semantic: values} of the TEXCOORD_n of the first mesh of a written .glb (pygltflib)."""
    import pygltflib

    g = pygltflib.GLTF2().load(str(path))
    blob = g.binary_blob()
    out = {}
    for sem, acc in g.meshes[0].primitives[0].attributes.__dict__.items():
        if sem.startswith("TEXCOORD_") and acc is not None:
            a, bv = g.accessors[acc], g.bufferViews[g.accessors[acc].bufferView]
            start = bv.byteOffset + (a.byteOffset or 0)
            out[sem] = (a.type, np.frombuffer(blob[start:start + a.count * 8], np.float32).reshape(-1, 2))
    return out


def test_vertex_sets_glTF_forbids_are_left_out_and_the_rest_renumbered_from_0(tmp_path):
    from tools import validate

    from shared import invoke

    uv = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 1.0]])
    _triangle_with_sets({"TEXCOORD_0": np.zeros((3, 3)), "TEXCOORD_2": uv}).save(tmp_path / "vec3.glb")
    _triangle_with_sets({"TEXCOORD_1": uv}).save(tmp_path / "gap.glb")
    os.mkdir(tmp_path / "o")
    written = []
    for name in ("vec3", "gap"):
        for fmt, out, flags in (("glb", f"{name}.glb", []), ("compact", f"{name}-c.glb", ["--tolerance", "1e-3"]),
                                ("vat", f"{name}-vat", ["--format", "vat", "--vat-encoding", "png16"])):
            r = invoke("bake", tmp_path / f"{name}.glb", "-o", tmp_path / "o" / out, *flags)
            assert r.exit_code == 0, r.output
            warned = [ln for ln in r.stderr.splitlines() if ln.startswith("warning:")]
            if name == "vec3":
                assert len(warned) == 1 and "/meshes/0/primitives/0/attributes/TEXCOORD_0" in warned[0], r.stderr
                assert "VEC3" in warned[0] and "not copied" in warned[0]
            else:
                assert warned == [], r.stderr
            glb = tmp_path / "o" / out / "mesh.glb" if fmt == "vat" else tmp_path / "o" / out
            sets = _uv_accessors(glb)
            # the source's only valid set becomes TEXCOORD_0 (VAT's texel coordinates go in TEXCOORD_1)
            assert sorted(sets) == (["TEXCOORD_0", "TEXCOORD_1"] if fmt == "vat" else ["TEXCOORD_0"]), sets
            assert sets["TEXCOORD_0"][0] == "VEC2" and np.array_equal(sets["TEXCOORD_0"][1], uv)
            if fmt == "vat":
                assert json.loads((glb.parent / "vat.json").read_text())["primitives"][0]["texcoord"] == "TEXCOORD_1"
            written.append(glb)
    for report in validate(*written):
        bad = [m for m in report["issues"]["messages"] if m["severity"] <= 1]
        assert bad == [], (report["file"], bad)
    r = invoke("bake", tmp_path / "vec3.glb", "-o", tmp_path / "strict.glb", "--strict")
    assert r.exit_code == 1 and r.stderr.count("\n") == 1, r.stderr
    assert "/meshes/0/primitives/0/attributes/TEXCOORD_0" in r.stderr and not (tmp_path / "strict.glb").exists()
    _triangle_with_sets({"TEXCOORD_0": np.zeros((4, 2))}).save(tmp_path / "count.glb")
    r = invoke("bake", tmp_path / "count.glb", "-o", tmp_path / "count-out.glb")
    assert r.exit_code == 1 and r.stderr.count("\n") == 1 and "TEXCOORD_0 has 4 elements, POSITION has 3" in r.stderr
    assert not (tmp_path / "count-out.glb").exists()


def test_a_bounding_box_float32_cannot_hold_is_refused_by_vat(tmp_path):
    """Positions of +-3e38 are finite in float32, the box's width (6e38) is not: vat.json would
    hold Infinity (not JSON) and shaders would decode NaN."""
    from shared import invoke

    _triangle_with_sets({}, scale=[3e38, 1, 1]).save(tmp_path / "wide.glb")
    for enc in ("png16", "float32"):
        r = invoke("bake", tmp_path / "wide.glb", "-o", tmp_path / enc, "--format", "vat", "--vat-encoding", enc,
                   "--no-normals")
        assert r.exit_code == 1, r.output
        assert r.stderr.splitlines() == [f"error: {tmp_path / 'wide.glb'}: node0_mesh0_prim0: its bounding box (-3e+38..3e+38, "
                                         "0..2, 0..0) is wider than float32 holds; vat.json's bounds.size cannot "
                                         "be written"], r.stderr
        assert not (tmp_path / enc).exists()


def test_a_compressed_view_is_counted_before_it_is_decoded(tmp_path):
    """A 256 MiB meshopt ATTRIBUTES view of zeros (a 4 MiB stream: version-0 blocks of zeros
    are their group headers, 1/64 of the data, then a 32-byte tail) read by a 3-vertex accessor:
    refused by --max-output-gb 0.25 before decoding, where it was decoded (twice over) and baked."""
    pytest.importorskip("meshoptimizer", reason='meshoptimizer is not installed (pip install "gltfbake[meshopt]")')
    stride, count = 16, 16 << 20
    stream = b"\xa0" + bytes(count * stride // 64 + 32)
    (tmp_path / "zeros.bin").write_bytes(stream)
    doc = _tiny_doc()
    doc["buffers"].append({"byteLength": len(stream), "uri": "zeros.bin"})
    doc["buffers"].append({"byteLength": count * stride, "extensions": {"EXT_meshopt_compression": {"fallback": True}}})
    doc["bufferViews"].append({"buffer": 2, "byteLength": count * stride, "byteStride": stride, "extensions": {
        "EXT_meshopt_compression": {"buffer": 1, "byteLength": len(stream), "count": count, "byteStride": stride,
                                    "mode": "ATTRIBUTES"}}})
    doc["accessors"][0]["bufferView"] = 1
    doc["extensionsUsed"] = doc["extensionsRequired"] = ["EXT_meshopt_compression"]
    (tmp_path / "view.gltf").write_text(json.dumps(doc))
    r, peak = run("bake", tmp_path / "view.gltf", "-o", tmp_path / "o.npz", "--max-output-gb", 0.25)
    one_error_line(r, 1, "GiB", "--max-output-gb")
    assert peak < 200, peak
    r, peak = run("bake", tmp_path / "view.gltf", "-o", tmp_path / "o.npz", "--max-output-gb", 0.5)
    assert r.returncode == 0, r.stderr  # the view decodes (zeros), once: no copy of it
    assert peak < 256 + 200, peak


def test_channels_of_nodes_a_bake_does_not_read_are_not_sampled(tmp_path, monkeypatch):
    """20,000 root nodes, each turned by its own sampler, one of them holding the mesh: the
    bake evaluates that node's channel once (it evaluated all 20,000, per chunk of frames
    where their samples passed 64 MB: 10^5 channels took 117 s)."""
    from gltfbake.evaluate import animation
    from gltfbake.gltf.builder import GltfBuilder

    n = 20_000
    b = GltfBuilder()
    pos = b.accessor(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32), target=34962)
    b.add("meshes", {"primitives": [{"attributes": {"POSITION": pos}}]})
    t = b.accessor(np.array([0.0, 1.0], np.float32), minmax=True)
    q = b.accessor(np.array([[0, 0, 0, 1], [0, 0, np.sqrt(0.5), np.sqrt(0.5)]], np.float32))
    for i in range(n):
        b.node(root=True, **({"mesh": 0} if i == n // 2 else {}))
    b.gltf["animations"] = [{"samplers": [{"input": t, "output": q}] * n,
                             "channels": [{"sampler": i, "target": {"node": i, "path": "rotation"}} for i in range(n)]}]
    b.save(tmp_path / "roots.glb")
    calls = []
    real = animation.Sampler.evaluate
    monkeypatch.setattr(animation.Sampler, "evaluate", lambda self, *a, **k: calls.append(1) or real(self, *a, **k))
    baked = gltfbake.bake(gltfbake.load(tmp_path / "roots.glb"), fps=30).result()
    assert len(calls) == 1, len(calls)
    p = baked.primitives[f"node{n // 2}_mesh0_prim0"].positions
    np.testing.assert_allclose(p[-1], [[0, 0, 0], [0, 1, 0], [-1, 0, 0]], atol=1e-6)  # a quarter turn about z


@pytest.mark.parametrize("args, code", [(("--tolerance", "1e-3", "--basis", "\u00b2"), 2),
                                        (("--tolerance", "1e-3", "--basis", "9" * 5000), 2),
                                        (("-a", "\u00b2"), 2), (("-a", "9" * 5000), 2)])
def test_numbers_that_only_str_isdigit_takes_are_one_line(tmp_path, args, code):
    """"²".isdigit() is True and int() refuses it (as it does 5000 digits): exit 70 before."""
    from shared import invoke

    r = invoke("bake", ARM, "-o", tmp_path / "o.glb", *args)
    assert r.exit_code == code, r.output
    (line,) = r.stderr.splitlines()
    assert line.startswith("error: ") and ("--basis" in line if "--basis" in args else "no animation named" in line), line
    assert os.listdir(tmp_path) == []
