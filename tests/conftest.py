import signal

import pytest

from gltfbake.gltf.builder import GltfBuilder

# The suite judges how gltfbake handles signals as a terminal starts it: a run of the suite under
# nohup, or in a script's background, starts with SIGHUP or SIGINT ignored, which gltfbake keeps
# ignored (and its children inherit), as they would expect.
signal.signal(signal.SIGHUP, signal.SIG_DFL)
signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def build(tmp_path):
    """Save a GltfBuilder to a temp file and load it: ``asset = build(builder, "x.glb")``."""
    import gltfbake

    def _build(b: GltfBuilder, name: str = "asset.glb", **kw):
        path = tmp_path / name
        b.save(path, **kw)
        return gltfbake.load(path)

    return _build
