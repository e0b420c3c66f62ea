import os
import signal
import tempfile

import pytest

from gltfbake.gltf.builder import GltfBuilder

# The suite judges how gltfbake handles signals as a terminal starts it: a run of the suite under
# nohup, or in a script's background, starts with SIGHUP or SIGINT ignored, which gltfbake keeps
# ignored (and its children inherit), as they would expect.
signal.signal(signal.SIGHUP, signal.SIG_DFL)
signal.signal(signal.SIGINT, signal.default_int_handler)

# The children the tests start run from cached bytecode, as an installed gltfbake does: where the
# environment forbids writing it (PYTHONDONTWRITEBYTECODE), each of them would compile the package
# first (about 0.15 s, a few hundred children).  Their cache goes to a folder of its own
# (PYTHONPYCACHEPREFIX), not beside the sources.
if os.environ.get("PYTHONDONTWRITEBYTECODE"):
    del os.environ["PYTHONDONTWRITEBYTECODE"]
    os.environ.setdefault("PYTHONPYCACHEPREFIX", os.path.join(tempfile.gettempdir(), f"gltfbake-tests-pycache-{os.getuid()}"))


@pytest.fixture
def build(tmp_path):
    """Save a GltfBuilder to a temp file and load it: ``asset = build(builder, "x.glb")``."""
    import gltfbake

    def _build(b: GltfBuilder, name: str = "asset.glb", **kw):
        path = tmp_path / name
        b.save(path, **kw)
        return gltfbake.load(path)

    return _build
