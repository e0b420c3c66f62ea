"""gltfbake: bake glTF 2.0 skinned, morphed and node animation to per-frame geometry.

    import gltfbake
    asset = gltfbake.load("samples/arm2d.gltf")
    job = gltfbake.bake(asset, animation="bend", fps=30)   # or times=[0, 0.5, 1]
    gltfbake.write(job, "arm.usda")                        # any format: npz, glb, gltf, obj, ...
    result = job.result()                                  # every frame in memory
    result["node3_mesh0_prim0"].positions                  # float32 [F, V, 3], world space

See :mod:`gltfbake.api` for the three calls and :class:`gltfbake.engine.options.BakeOptions` /
:class:`gltfbake.engine.options.WriteOptions` for every option.
"""
from __future__ import annotations

__version__ = "0.1.0"

# tiny, no numpy: `gltfbake --help` starts fast, and the command's entry point (__main__.run)
# installs its signal handlers after this much alone (the options' dataclasses load on first use)
from .errors import GltfbakeError, GltfError, GltfWarning, OutputError, ParameterError, UsageError  # noqa: E402

__all__ = ["load", "bake", "write", "save", "Asset", "Bake", "BakeResult", "BakedPrimitive", "BakeOptions",
           "WriteOptions", "GltfError", "GltfWarning", "GltfbakeError", "OutputError", "ParameterError", "UsageError",
           "__version__"]

_LAZY = {  # numpy loads on first use of these (the options: dataclasses, no numpy)
    "BakeOptions": ("gltfbake.engine.options", "BakeOptions"), "WriteOptions": ("gltfbake.engine.options", "WriteOptions"),
    "load": ("gltfbake.api", "load"), "bake": ("gltfbake.api", "bake"), "write": ("gltfbake.api", "write"),
    "Asset": ("gltfbake.engine.asset", "Asset"), "Bake": ("gltfbake.engine.bake", "Bake"),
    "BakeResult": ("gltfbake.engine.result", "BakeResult"), "BakedPrimitive": ("gltfbake.engine.result", "BakedPrimitive"),
    "save": ("gltfbake.formats.npz", "save"),
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'gltfbake' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
