"""gltfbake: bake glTF 2.0 skinned, morphed and node animation to per-frame geometry.

    import gltfbake
    asset = gltfbake.load("samples/arm2d.gltf")
    result = asset.bake(animation="bend", fps=30)      # or times=[0, 0.5, 1]
    result["node3_mesh0_prim0"].positions               # float32 [F, V, 3], world space
    gltfbake.save(result, "arm.npz")
"""
from __future__ import annotations

__version__ = "0.1.0"

from .errors import GltfError, GltfWarning, GltfbakeError, OutputError  # noqa: E402  (tiny, no numpy)

__all__ = ["load", "save", "Asset", "BakeResult", "GltfError", "GltfWarning", "GltfbakeError", "OutputError",
           "__version__"]


def __getattr__(name):
    # numpy loads on first use, so `gltfbake --help` starts fast.
    if name == "load":
        from .bake import load

        return load
    if name == "Asset":
        from .asset import Asset

        return Asset
    if name == "save":
        from .writers.npz import save

        return save
    if name == "BakeResult":
        from .bake import BakeResult

        return BakeResult
    raise AttributeError(f"module 'gltfbake' has no attribute {name!r}")
