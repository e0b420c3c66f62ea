"""Node-based checkers the tests use: the Khronos glTF-Validator (tests/node) and the three.js
reference baker (shared/tools/three-bake).  Each is installed from the npm registry on first use
(``npm ci``; .ci/run does it up front) and skipped, with the reason, where Node or the registry
is not available."""
from __future__ import annotations

import json
import os
import shutil
import subprocess

import pytest

from shared import REPO, reader, require_shared

NODE_DIR = os.path.join(REPO, "tests", "node")
CACHE = os.path.join(REPO, ".cache")


def _npm_ci(folder: str, package: str) -> None:
    marker = os.path.join(folder, "node_modules", package, "package.json")
    if os.path.isfile(marker):  # not just the folder: a failed install can leave it half made
        return
    if not (shutil.which("node") and shutil.which("npm")):
        pytest.skip("Node.js and npm are not installed (needed for the glTF-Validator and three.js checks)")
    r = subprocess.run(["npm", "ci", "--silent", "--no-audit", "--no-fund"], cwd=folder, capture_output=True,
                       text=True, timeout=600)
    if r.returncode != 0 or not os.path.isfile(marker):
        pytest.skip(f"npm ci failed in {folder} (no registry?): {r.stderr.strip()[:200]}")


def validate(*paths) -> list:
    """The validator's reports [{file, issues}] for glTF/GLB files."""
    _npm_ci(NODE_DIR, "gltf-validator")
    r = subprocess.run(["node", os.path.join(NODE_DIR, "validate.mjs"), *map(str, paths)], capture_output=True,
                       text=True, timeout=600, check=True)
    return json.loads(r.stdout)


def three_bake_dir() -> str:
    src = os.path.join(require_shared(), "tools", "three-bake")
    dst = os.path.join(CACHE, "three-bake")
    if not os.path.isfile(os.path.join(dst, "bake.mjs")):
        os.makedirs(CACHE, exist_ok=True)
        shutil.copytree(src, dst, dirs_exist_ok=True)
        for root, dirs, files in os.walk(dst):  # shared/ is read-only; the copy must not be
            for n in dirs + files:
                os.chmod(os.path.join(root, n), 0o755 if n in dirs else 0o644)
    _npm_ci(dst, "three")
    return dst


def three_bake(path, out_dir, times, animation=0, normals=False) -> dict:
    """Positions three.js computes for ``path`` at ``times``: {key: [F, V, 3]}."""
    folder = three_bake_dir()
    cmd = ["node", os.path.join(folder, "bake.mjs"), str(path), "--times", ",".join(repr(float(t)) for t in times),
           "--animation", str(animation), "--out", str(out_dir), "--quiet"]
    if not normals:
        cmd.append("--no-normals")
    subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    return {k: v["positions"] for k, v in reader(folder).read_ref(str(out_dir)).items()}


def three_bake_normals(path, out_dir, times, animation=0) -> dict:
    """Normals three.js computes for ``path`` at ``times`` (its morph and skinning path): {key: [F, V, 3]}."""
    three_bake(path, out_dir, times, animation=animation, normals=True)
    return {k: v["normals"] for k, v in reader(three_bake_dir()).read_ref(str(out_dir)).items()
            if v.get("normals") is not None}


CHROMIUM_FLAGS = ["--headless=new", "--no-sandbox", "--disable-gpu-sandbox", "--use-angle=swiftshader",
                  "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("headless Chromium is not installed (Debian's chromium; .ci/run installs it)")


def browser_result(page: str, routes: dict, timeout: float = 120.0) -> dict:
    """Open ``page`` (a path such as ``/examples/vat/index.html?...``) in headless Chromium,
    served from 127.0.0.1 with ``routes`` ({url prefix: folder}), and return the JSON the page
    POSTs to any ``.../result`` URL."""
    import http.server
    import tempfile
    import threading
    import urllib.parse

    exe = chromium()
    got: dict = {}
    done = threading.Event()

    class Handler(http.server.SimpleHTTPRequestHandler):
        def translate_path(self, path):
            path = urllib.parse.unquote(urllib.parse.urlsplit(path).path)
            for prefix, folder in sorted(routes.items(), key=lambda kv: -len(kv[0])):
                if path.startswith(prefix):
                    return os.path.join(folder, os.path.normpath(path[len(prefix):]).lstrip("/"))
            return "/nonexistent"

        def do_POST(self):
            body = self.rfile.read(int(self.headers["Content-Length"]))
            got.update(json.loads(body))
            self.send_response(204)
            self.end_headers()
            done.set()

        def log_message(self, *args):
            pass

    Handler.extensions_map = {**Handler.extensions_map, ".mjs": "text/javascript", ".js": "text/javascript"}
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    profile = tempfile.mkdtemp(prefix="gltfbake-chromium-")
    url = f"http://127.0.0.1:{server.server_address[1]}{page}"
    proc = subprocess.Popen([exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", url],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        if not done.wait(timeout):
            proc.kill()
            raise AssertionError(f"the page posted no result within {timeout:g} s: {proc.stderr.read()[-500:]}")
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        server.shutdown()
        shutil.rmtree(profile, ignore_errors=True)
    return got


# The compressors users run, with their default settings (tests/node: npm ci): Draco and meshopt
# through glTF-Transform, meshopt through gltfpack (-kn -km keep nodes and materials apart).
COMPRESSORS = {
    "draco": ["gltf-transform", "draco"],
    "meshopt": ["gltf-transform", "meshopt"],
    "gltfpack-c": ["gltfpack", "-c", "-kn", "-km"],
    "gltfpack-cc": ["gltfpack", "-cc", "-kn", "-km"],
    "gltfpack-khr": ["gltfpack", "-cz", "-ce", "khr", "-kn", "-km"],  # KHR_meshopt_compression, its v1 codec
}


def compressed(src: str, variant: str, required: bool = True) -> str | None:
    """``src`` compressed by ``variant`` (:data:`COMPRESSORS`), made once into .cache/compressed;
    skipped (or None when not ``required``) where the npm tools are not installed."""
    import hashlib

    name = os.path.splitext(os.path.basename(src))[0]
    out = os.path.join(CACHE, "compressed", f"{name}-{variant}-{hashlib.sha1(src.encode()).hexdigest()[:8]}.glb")
    if os.path.isfile(out):
        return out
    tool, *args = COMPRESSORS[variant]
    exe = os.path.join(NODE_DIR, "node_modules", ".bin", tool)
    if not os.path.isfile(exe):
        if not required:
            return None
        _npm_ci(NODE_DIR, "gltfpack" if tool == "gltfpack" else "@gltf-transform/cli")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    cmd = [exe, *args, "-i", src, "-o", out + ".tmp.glb"] if tool == "gltfpack" else [exe, *args, src, out + ".tmp.glb"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} failed: {r.stderr[-500:]}")
    os.replace(out + ".tmp.glb", out)
    return out


def decompressed(path: str, out: str) -> str:
    """An uncompressed copy of ``path`` decoded by glTF-Transform (tests/node/decompress.mjs).
    glTF-Transform 4.5 knows EXT_meshopt_compression only: a KHR_meshopt_compression file is
    handed to it renamed (the same JSON and streams; its JS decoder reads both codec versions)."""
    from shared import read_gltf, write_gltf

    _npm_ci(NODE_DIR, "@gltf-transform/cli")
    doc, binary = read_gltf(path)
    text = json.dumps(doc)
    if "KHR_meshopt_compression" in text:
        path = out + ".ext.glb"
        write_gltf(path, json.loads(text.replace("KHR_meshopt_compression", "EXT_meshopt_compression")), binary)
    subprocess.run(["node", os.path.join(NODE_DIR, "decompress.mjs"), path, out], check=True, capture_output=True,
                   timeout=300)
    return out
