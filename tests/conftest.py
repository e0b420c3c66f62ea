import pytest

from gltfbake.gltf.builder import GltfBuilder


@pytest.fixture
def build(tmp_path):
    """Save a GltfBuilder to a temp file and load it: ``asset = build(builder, "x.glb")``."""
    import gltfbake

    def _build(b: GltfBuilder, name: str = "asset.glb", **kw):
        path = tmp_path / name
        b.save(path, **kw)
        return gltfbake.load(path)

    return _build
