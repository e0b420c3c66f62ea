"""``gltfbake batch --scheduler`` on real Dask clusters on 127.0.0.1: a local cluster
started by gltfbake, and a scheduler with two worker processes started here (the ``dask`` CLI),
one of which is killed while it bakes."""
import os
import signal
import subprocess
import sys
import time

import pytest

from shared import ARM_GLB, TWIST, invoke, run

pytest.importorskip("distributed", reason='Dask is not installed (pip install "gltfbake[dask]")')

from gltfbake.samples import scalable_rig  # noqa: E402


def inputs(folder, bad=False):
    os.makedirs(folder, exist_ok=True)
    out = []
    for k, src in enumerate([ARM_GLB, TWIST, ARM_GLB]):
        dst = os.path.join(folder, f"asset{k}.glb")
        with open(src, "rb") as f, open(dst, "wb") as g:
            g.write(f.read())
        out.append(dst)
    if bad:
        dst = os.path.join(folder, "broken.glb")
        with open(dst, "wb") as g:
            g.write(b"glTF not really")
        out.insert(1, dst)
    return out


def outputs(folder):
    return {n: open(os.path.join(folder, n), "rb").read() for n in sorted(os.listdir(folder))}


def test_local_cluster_writes_the_same_bytes_as_jobs_1(tmp_path):
    files = inputs(tmp_path / "in")
    a = run("batch", *files, "-o", str(tmp_path / "a" / "{stem}.npz"), "--fps", 12)
    b = run("batch", *files, "-o", str(tmp_path / "b" / "{stem}.npz"), "--fps", 12, "--scheduler", "local:2")
    assert a.returncode == 0 and b.returncode == 0, b.stderr
    assert outputs(tmp_path / "a") == outputs(tmp_path / "b")
    assert "[3/3] wrote" in b.stderr and "3 of 3 baked" in b.stderr and "ran on: tcp://127.0.0.1:" in b.stderr
    assert b.stdout == ""


def test_a_bad_file_among_good_ones_is_reported_and_the_rest_are_baked(tmp_path):
    files = inputs(tmp_path / "in", bad=True)
    r = run("batch", *files, "-o", str(tmp_path / "out" / "{stem}.glb"), "--fps", 6, "--scheduler", "local:2")
    assert r.returncode == 1
    errors = [line for line in r.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "broken.glb" in errors[0], r.stderr
    assert "3 of 4 baked, 1 failed" in r.stderr
    assert sorted(os.listdir(tmp_path / "out")) == ["asset0.glb", "asset1.glb", "asset2.glb"]


SHORT = {"GLTFBAKE_SCHEDULER_TIMEOUT": "1"}  # seconds a peer has to accept and speak Dask


def test_unreachable_scheduler_and_missing_jobs_combination_are_usage_errors(tmp_path):
    """In this process (invoke): only exit statuses and messages are judged.  The Dask settings a
    batch makes are put back after it."""
    import dask

    before = dask.config.get("distributed.comm.timeouts.connect")
    r = invoke("batch", ARM_GLB, "-o", tmp_path / "{stem}.npz", "--scheduler", "tcp://127.0.0.1:9", env=SHORT)
    assert r.returncode == 2 and "cannot reach the Dask scheduler" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert dask.config.get("distributed.comm.timeouts.connect") == before
    r = invoke("batch", ARM_GLB, "-o", tmp_path / "{stem}.npz", "--scheduler", "local:2", "--jobs", 2)
    assert r.returncode == 2
    r = invoke("batch", ARM_GLB, "-o", tmp_path / "{stem}.npz", "--scheduler", "local:x")
    assert r.returncode == 2 and "local:N" in r.stderr
    for bad in ("", "nan", "inf", "tcp://[::1", "a/b", "local:0", "local:-1", "local:99999", "local:\u00b2",
                "ucx://127.0.0.1:8786", "tls://127.0.0.1:8786", "inproc://x"):
        r = invoke("batch", ARM_GLB, "-o", tmp_path / "{stem}.npz", "--scheduler", bad, env=SHORT)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, (bad, r.stderr)
    r = invoke("batch", ARM_GLB, "-o", tmp_path / "{stem}.npz", "--jobs", 99999)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert os.listdir(tmp_path) == []


def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask(*args, log):
    exe = os.path.join(os.path.dirname(sys.executable), "dask")
    return subprocess.Popen([exe, *args], stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def _wait_for_port(port, proc, seconds=60):
    """Until something accepts connections on 127.0.0.1:``port`` (``proc`` still running)."""
    import socket

    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and proc.poll() is None:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise AssertionError(f"nothing listens on port {port} after {seconds} s")


def test_killing_a_worker_midway_loses_nothing(tmp_path):
    """Six bakes of a rig that takes about a second each on two workers; one worker is killed
    (SIGKILL) once it has started a job.  Every job must still be baked, to the bytes --jobs 1
    writes, and no temporary may remain."""
    rig = tmp_path / "in" / "rig.glb"
    os.makedirs(rig.parent)
    scalable_rig(30_000, 16, 4, 4.0).save(rig)
    files = []
    for k in range(6):
        dst = tmp_path / "in" / f"rig{k}.glb"
        dst.write_bytes(rig.read_bytes())
        files.append(str(dst))
    port = _free_port()
    log = open(tmp_path / "dask.log", "w")
    procs = [_dask("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard", log=log)]
    _wait_for_port(port, procs[0])
    address = f"tcp://127.0.0.1:{port}"
    for _ in range(2):
        procs.append(_dask("worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
                           "--host", "127.0.0.1", log=log))
    try:
        out = tmp_path / "out"
        batch = subprocess.Popen([sys.executable, "-m", "gltfbake", "batch", *files, "-o", str(out / "{stem}.npz"),
                                  "--fps", "30", "--scheduler", address], stderr=subprocess.PIPE, text=True)
        # kill a worker while it bakes: as soon as a temporary output carries the pid of a
        # process in one worker's process group (the nanny's child that runs the job)
        victim, deadline = None, time.time() + 120
        while victim is None and time.time() < deadline:
            for n in os.listdir(out) if out.exists() else []:
                pid = n.split("-")[2] if n.startswith(".gltfbake-") and n.count("-") >= 3 else ""
                try:
                    group = os.getpgid(int(pid)) if pid.isdigit() else None
                except ProcessLookupError:
                    continue
                victim = next((p for p in procs[1:] if p.pid == group), None)
                if victim is not None:
                    break
            time.sleep(0.02)
        assert victim is not None, "no worker was seen baking"
        os.killpg(victim.pid, signal.SIGKILL)
        _, err = batch.communicate(timeout=300)
        assert batch.returncode == 0, err
        assert "6 of 6 baked" in err
        assert err.count(" on tcp://") == 6  # all six reported, by the worker that finished each
        names = sorted(os.listdir(out))
        assert names == [f"rig{k}.npz" for k in range(6)], names  # no temporaries, nothing missing
        ref = run("batch", *files, "-o", str(tmp_path / "ref" / "{stem}.npz"), "--fps", 30)
        assert ref.returncode == 0, ref.stderr
        assert outputs(out) == outputs(tmp_path / "ref")
    finally:
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait()
        log.close()


def test_sigterm_stops_a_local_cluster_batch_and_leaves_nothing(tmp_path):
    """SIGTERM while two local workers bake: exit 143 with one line, no output and no temporary,
    and no worker writes one after the command has gone."""
    rig = tmp_path / "in" / "r0.glb"
    os.makedirs(rig.parent)
    scalable_rig(60_000, 16, 4, 20.0).save(rig)
    (tmp_path / "in" / "r1.glb").write_bytes(rig.read_bytes())
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "gltfbake", "batch", str(rig), str(tmp_path / "in" / "r1.glb"),
                          "-o", str(out / "{stem}.npz"), "--scheduler", "local:2"], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (out.exists() and any(n.startswith(".gltfbake-") for n in os.listdir(out))):
        time.sleep(0.02)
    family = descendants(p.pid)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 143, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: interrupted"), err
    assert all_gone(family)  # no worker is left that could still commit an output
    assert not out.exists() or os.listdir(out) == [], os.listdir(out)


def descendants(pid) -> set:
    """The pids of ``pid``'s children, their children and so on (from /proc)."""
    parents = {}
    for name in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{name}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        parents.setdefault(int(fields[1]), []).append(int(name))
    found, todo = set(), [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def all_gone(pids, seconds=60) -> bool:
    """Whether every process of ``pids`` has ended (zombies count as ended) within ``seconds``."""
    def running(pid):
        try:
            with open(f"/proc/{pid}/stat") as fh:
                return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
        except OSError:
            return False

    deadline = time.monotonic() + seconds
    while any(running(p) for p in pids):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def test_sigterm_while_a_local_cluster_starts_is_one_line(tmp_path):
    """SIGTERM as soon as the local cluster's first process exists (the cluster is starting):
    exit 143, the one interrupted line (no Dask traceback from its exit hook), and every
    process it started ends."""
    p = subprocess.Popen([sys.executable, "-m", "gltfbake", "batch", ARM_GLB, "-o", str(tmp_path / "{stem}.npz"),
                          "--scheduler", "local:2"], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not descendants(p.pid) and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    family = descendants(p.pid)
    assert family, "the batch started no cluster process"
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 143 and err.splitlines() == ["error: interrupted (SIGTERM); unfinished outputs were removed"], err
    assert all_gone(family)
    assert os.listdir(tmp_path) == []


class Peer:
    """A TCP server on 127.0.0.1 that is no Dask scheduler: it accepts, then says ``first`` (or
    nothing) and keeps the connection open; stopped by the test."""

    def __init__(self, first: bytes = b""):
        import socket
        import threading

        self.sock = socket.create_server(("127.0.0.1", 0))
        self.sock.settimeout(0.05)  # a closed socket does not wake a blocked accept(): poll a flag instead
        self.port, self.first, self.conns = self.sock.getsockname()[1], first, []
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self.serve, daemon=True)
        self.thread.start()

    def serve(self):
        import socket

        while not self.stopped.is_set():
            try:
                conn, _ = self.sock.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            self.conns.append(conn)
            if self.first:
                conn.sendall(self.first)

    def stop(self):
        self.stopped.set()
        self.thread.join(timeout=10)
        self.sock.close()
        for c in self.conns:
            c.close()


@pytest.mark.parametrize("first, words", [
    (b"", ["did not speak Dask within 1 s"]),  # a silent socket (an HTTP server waits for a request too)
    (b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n", ["not a Dask handshake"]),
    ((6 << 30).to_bytes(8, "little"), ["6442450944 bytes", "not a Dask handshake"]),  # a 6 GiB frame
    ((3).to_bytes(8, "little") + b"abc", ["not a Dask handshake"]),
])
def test_a_peer_that_does_not_speak_dask_is_refused_in_time_and_memory(tmp_path, first, words):
    """Within the scheduler timeout (1 s here) and a 1 GB address space: exit 2, one line."""
    from shared import run_capped

    peer = Peer(first)
    try:
        start = time.monotonic()
        r = run_capped(["batch", ARM_GLB, "-o", tmp_path / "{stem}.npz", "--scheduler", f"tcp://127.0.0.1:{peer.port}"],
                       1024, timeout=90, env=SHORT)
        took = time.monotonic() - start
    finally:
        peer.stop()
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert all(w in lines[0] for w in words), lines[0]
    assert took < 60 and os.listdir(tmp_path) == []


def test_a_cluster_batch_names_paths_as_given(tmp_path):
    """The jobs get absolute paths (a worker runs elsewhere); the lines named them so
    ('error: /abs/in/broken.glb: ...', 'wrote /abs/out/asset0.npz'), where --jobs names them as given."""
    inputs(tmp_path / "in", bad=True)
    names = ["in/asset0.glb", "in/broken.glb"]
    r = run("batch", *names, "-o", "out/{stem}.npz", "--fps", 6, "--scheduler", "local:1", cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    assert "error: in/broken.glb: " in r.stderr and "] wrote out/asset0.npz: " in r.stderr, r.stderr
    assert str(tmp_path) not in r.stderr.replace("ran on:", ""), r.stderr
