"""The one way tests find ``../shared`` (third-party assets and three.js reference bakes).

It sits beside the repository in the workplace; a user's clone usually does not have it, and
then every test that needs it is skipped with the reason (never failed, never passed).
Set GLTFBAKE_SHARED to point elsewhere.
"""
from __future__ import annotations

import contextlib
import functools
import os
import signal
import sys

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLES = os.path.join(REPO, "samples")
ARM = os.path.join(SAMPLES, "arm2d.gltf")
ARM_GLB = os.path.join(SAMPLES, "arm2d.glb")
TWIST = os.path.join(SAMPLES, "twist_bar.glb")


def run(*args, cwd=None, timeout=300, env=None):
    """``gltfbake ARGS`` in a child process, as a pipeline runs it (CompletedProcess, text)."""
    import subprocess

    return subprocess.run([sys.executable, "-m", "gltfbake", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout, env={**os.environ, "PYTHONWARNINGS": "", **(env or {})})


def invoke(*args, env=None, cwd=None):
    """``gltfbake ARGS`` in this process (click's CliRunner), as ``run`` would see it without the
    cost of a new interpreter: exit_code (also as returncode), stdout and stderr apart.

    ``env`` is laid over os.environ and ``cwd`` is the working directory, both for this call only.
    Warnings are shown as a fresh process shows them (Python's default filters, printed on
    stderr), not caught by pytest's filters; the filters, like the signal handlers (Main), are
    restored afterwards.  An exception the command does not turn into an exit status is raised
    here: a process would have printed a traceback, never a quiet exit 1."""
    import warnings

    from click.testing import CliRunner

    from gltfbake.cli import main

    with contextlib.chdir(cwd or os.getcwd()), warnings.catch_warnings():
        _fresh_warnings()
        r = CliRunner().invoke(main, list(map(str, args)), env=env, prog_name="gltfbake")
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        raise r.exception
    r.returncode = r.exit_code
    return r


def _fresh_warnings():
    """Python's own warnings filters and output (as with PYTHONWARNINGS empty), in place of pytest's."""
    import warnings

    warnings.resetwarnings()
    for category in (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning):
        warnings.filterwarnings("ignore", category=category, append=True)
    warnings.filterwarnings("default", category=DeprecationWarning, module="__main__")

    def show(message, category, filename, lineno, file=None, line=None):
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))

    warnings.showwarning = show


def diag(p) -> float:
    """The bounding-box diagonal of positions [..., 3]: the scale errors are measured against."""
    import numpy as np

    flat = np.asarray(p).reshape(-1, 3)
    return float(np.linalg.norm(flat.max(0) - flat.min(0)))


def shared_dir() -> str | None:
    path = os.environ.get("GLTFBAKE_SHARED") or os.path.join(os.path.dirname(REPO), "shared")
    return path if os.path.isdir(os.path.join(path, "assets")) else None


def require_shared() -> str:
    path = shared_dir()
    if path is None:
        pytest.skip("../shared (third-party assets and three.js reference bakes) is not beside this "
                    "clone; set GLTFBAKE_SHARED to its path to run these tests")
    return path


@functools.cache
def reader(folder: str):
    """The ``read_ref.py`` module that ships in ``folder`` (the references', the baker's), imported
    from its file: nothing is added to sys.path."""
    import importlib.util

    path = os.path.join(folder, "read_ref.py")
    spec = importlib.util.spec_from_file_location(f"read_ref_{abs(hash(path))}", path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def read_ref(case: str) -> dict:
    """A three.js reference bake, e.g. ``read_ref("Fox/anim0")``, via shared/reference/read_ref.py."""
    ref = os.path.join(require_shared(), "reference")
    rr = reader(ref)
    return rr.read_ref(os.path.join(ref, case)), rr.read_manifest(os.path.join(ref, case))


def asset_file(name: str) -> str:
    folder = os.path.join(require_shared(), "assets", name)
    for f in sorted(os.listdir(folder)):
        if f.endswith((".gltf", ".glb")):
            return os.path.join(folder, f)
    raise FileNotFoundError(folder)


def reference_cases() -> list:
    """(asset, case) pairs present in shared/reference (empty without shared/)."""
    root = shared_dir()
    if root is None:
        return []
    ref = os.path.join(root, "reference")
    out = []
    for a in sorted(os.listdir(ref)):
        if os.path.isdir(os.path.join(ref, a)):
            out += [(a, c) for c in sorted(os.listdir(os.path.join(ref, a)))
                    if os.path.isfile(os.path.join(ref, a, c, "manifest.json"))]
    return out


def outputs(folder) -> list:
    """The files of a gltfbake folder output (OBJ, PC2, MDD), without its ``.gltfbake`` marker,
    which every such folder must carry."""
    names = os.listdir(folder)
    assert ".gltfbake" in names, f"{folder} has no .gltfbake marker"
    return [n for n in names if n != ".gltfbake"]


def read_gltf(path) -> tuple[dict, bytes | None]:
    """(JSON, binary chunk or None) of a .glb or .gltf, read here (not through gltfbake)."""
    import json
    import struct

    with open(path, "rb") as fh:
        data = fh.read()
    if data[:4] != b"glTF":
        return json.loads(data), None
    (n,) = struct.unpack_from("<I", data, 12)
    return json.loads(data[20:20 + n]), data[20 + n + 8:] if len(data) > 20 + n else None


def glb_bytes(doc: dict, binary: bytes | None) -> bytes:
    """A GLB of ``doc`` and ``binary`` (chunks padded as the spec says; NaN kept for hostile JSON)."""
    import json
    import struct

    js = json.dumps(doc, allow_nan=True).encode()
    js += b" " * (-len(js) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    if binary:
        binary = binary + b"\0" * (-len(binary) % 4)
        body += struct.pack("<II", len(binary), 0x004E4942) + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def write_gltf(path, doc: dict, binary: bytes | None) -> None:
    """Write ``doc`` as a .gltf (no ``binary``) or a GLB."""
    import json

    with open(path, "w" if binary is None else "wb") as fh:
        fh.write(json.dumps(doc) if binary is None else glb_bytes(doc, binary))


@contextlib.contextmanager
def full_disk(folder, size: str = "64k"):
    """A ``size`` tmpfs mounted at ``folder`` (made here) for the body: a disk that fills up.
    Skips the test where it cannot be mounted (not root)."""
    import subprocess

    os.mkdir(folder)
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                      capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], capture_output=True)


def signal_when(args, ready, sig, attempts: int = 3, timeout: float = 120, env=None, again=None) -> tuple[int, str]:
    """Run ``gltfbake ARGS`` in a child process and send it ``sig`` as soon as ``ready(stderr so
    far)`` is true (an observable state, never a fixed wait); returns (exit status, stderr).

    A run that ends before the signal lands (a fast machine) is tried again, up to ``attempts``
    times (``again()``, if given, first puts back what that run replaced); then the test is
    skipped with that reason.  ``ready`` is polled every 20 ms for at most ``timeout`` seconds.
    A child still running a minute after the signal has hung: it is made to print every thread's
    stack (faulthandler, on SIGABRT) and the test fails with that, so a hang says where it is."""
    import subprocess
    import threading
    import time

    for _ in range(attempts):
        p = subprocess.Popen([sys.executable, "-m", "gltfbake", *map(str, args)], stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE,
                             env={**os.environ, "PYTHONWARNINGS": "", "PYTHONFAULTHANDLER": "1", **(env or {})})
        seen = bytearray()

        def read(stream=p.stderr, seen=seen):
            for block in iter(lambda: stream.read1(4096), b""):
                seen.extend(block)

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        deadline = time.monotonic() + timeout
        while p.poll() is None and not ready(seen.decode(errors="replace")) and time.monotonic() < deadline:
            time.sleep(0.02)
        signalled = p.poll() is None
        if signalled:
            p.send_signal(sig)
        try:
            p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGABRT)
            p.wait(timeout=30)
            reader.join(10)
            pytest.fail(f"still running 60 s after {sig!r}; its threads:\n{seen.decode(errors='replace')[-6000:]}")
        reader.join(timeout)
        if signalled and p.returncode != 0:
            return p.returncode, seen.decode(errors="replace")
        if again is not None:
            again()
    pytest.skip(f"the command ended before the signal could land, {attempts} times: {' '.join(map(str, args))}")


def run_capped(args, megabytes: int, timeout: float = 120, env=None):
    """``gltfbake ARGS`` in a child process whose address space is capped at ``megabytes``
    (RLIMIT_AS): what it allocates past that fails there, not on the machine (CompletedProcess, text)."""
    import resource
    import subprocess

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (megabytes << 20, megabytes << 20))

    return subprocess.run([sys.executable, "-m", "gltfbake", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, preexec_fn=cap, env={**os.environ, "PYTHONWARNINGS": "", **(env or {})})


# -- small assets and readers several test files use ------------------------------------------------

TIMES = [0.0, 0.1, 0.25, 0.5, 0.75, 1.0]  # uneven times inside the arm's clips (bend is 0 to 1 s)
TETRA = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
TETRA_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.uint16)  # outward, counter-clockwise


def one_line(r) -> str:
    """The one ``error: `` line a refused command printed on stderr (asserts there is only that)."""
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    return lines[0]


def parse_obj(path):
    """A minimal OBJ reader of our own lines: v (with optional colours), vt, vn, and f corners."""
    v, vt, vn, faces, objects = [], [], [], [], []
    for line in open(path):
        head, _, rest = line.partition(" ")
        if head == "v":
            v.append([float(x) for x in rest.split()])
        elif head == "vt":
            vt.append([float(x) for x in rest.split()])
        elif head == "vn":
            vn.append([float(x) for x in rest.split()])
        elif head == "o":
            objects.append(rest.strip())
        elif head == "f":
            faces.append([[int(x) if x else 0 for x in c.split("/")] + [0] * (3 - len(c.split("/")))
                          for c in rest.split()])
    return v, vt, vn, np.array(faces), objects


def tetra_asset(path, spin=True, extra_vertex=False, colours=False, uv=False, name="tetra"):
    """A tetrahedron (TETRA, TETRA_FACES) saved at ``path``, spun 90 degrees about (1, 1, 0) over 1 s."""
    from gltfbake.gltf.builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfBuilder

    b = GltfBuilder()
    pos = TETRA if not extra_vertex else np.vstack([TETRA, [[5, 5, 5]]]).astype(np.float32)
    attrs = {"POSITION": b.accessor(pos, target=ARRAY_BUFFER)}
    if colours:
        attrs["COLOR_0"] = b.accessor(np.linspace(0, 1, len(pos) * 4).reshape(-1, 4).astype(np.float32),
                                      target=ARRAY_BUFFER, minmax=False)
    if uv:
        attrs["TEXCOORD_0"] = b.accessor(pos[:, :2].copy(), target=ARRAY_BUFFER, minmax=False)
    prim = {"attributes": attrs, "indices": b.accessor(TETRA_FACES.reshape(-1), target=ELEMENT_ARRAY_BUFFER,
                                                        minmax=False)}
    m = b.add("meshes", {"name": name, "primitives": [prim]})
    node = b.node(root=True, mesh=m, name=name)
    if spin:
        from gltfbake.samples import quat_axis_angle

        b.clip("spin", [(node, "rotation", [0.0, 1.0], quat_axis_angle([1, 1, 0], [0, 90]), "LINEAR")])
    b.save(path)
    return path
