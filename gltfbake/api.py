"""The library in three calls, read -> bake -> write (what the command line, batch, preview,
compare and the pytest plugin are all clients of):

    import gltfbake
    asset = gltfbake.load("Fox.glb")                      # one Asset: the document, read lazily
    job = gltfbake.bake(asset, animation="Run", fps=24)   # a Bake: prepared, evaluated on demand
    gltfbake.write(job, "run.usda")                       # any format, streamed chunk by chunk
    result = job.result()                                 # or every frame in memory (BakeResult)
    gltfbake.write(result, "run.glb")                     # which every writer takes too
"""
from __future__ import annotations

import os

from .engine.asset import Asset
from .gltf.document import load_document
from .engine.bake import Bake
from .engine.frames import FrameSource
from .engine.options import BakeOptions, WriteOptions


def load(path: str | os.PathLike, name: str | None = None) -> Asset:
    """Read a .gltf or .glb file.

    Parameters
    ----------
    path : str or os.PathLike
        The file; its buffers and images are read from beside it as the bake needs them.
    name : str, optional
        The name errors and outputs' metadata give the file (default: its base name).

    Returns
    -------
    Asset
        The document, its accessors, hierarchy, clips and primitives, each read on first use.

    Raises
    ------
    gltfbake.GltfError
        The file is not valid glTF 2.0 (the message names the file and the JSON pointer)."""
    return Asset(load_document(path, name))


def bake(asset: Asset | str | os.PathLike, options: BakeOptions | None = None, *, progress=None, **overrides) -> Bake:
    """Prepare a bake of ``asset``: the clip, the times and a plan per primitive; no frame is
    evaluated until a writer or :meth:`Bake.result` asks for it.

    Parameters
    ----------
    asset : Asset or path
        A loaded asset, or a file to :func:`load`.
    options : BakeOptions, optional
        What to bake (see :class:`~gltfbake.engine.options.BakeOptions` for every field and its default:
        the first clip at 30 fps, world space, linear blend skinning, with normals).
    progress : callable, optional
        Called with (frames done, frames in all) as chunks are evaluated.
    **overrides
        Fields of :class:`~gltfbake.engine.options.BakeOptions` to change, e.g. ``animation="Walk"``,
        ``times=[0, 0.5, 1]``, ``skinning="dqs"``.

    Returns
    -------
    Bake
        Iterate it with :meth:`Bake.chunks`, or :meth:`Bake.result` for every frame:
        positions float32 [F, V, 3] per primitive key."""
    if not isinstance(asset, Asset):
        asset = load(asset)
    return Bake(asset, options, progress=progress, **overrides)


def write(source: FrameSource, path: str | os.PathLike, format: str | None = None,
          options: WriteOptions | None = None, **overrides):
    """Write a bake (a :class:`Bake`, streamed, or a :class:`BakeResult`) to ``path``.

    Parameters
    ----------
    source : Bake or BakeResult
        What to write.
    path : str or os.PathLike
        A file (.npz, .glb, .gltf, .usd/.usda/.usdc) or a folder (obj, pc2, mdd, vat).
    format : str, optional
        One of :data:`gltfbake.formats.FORMATS` (default: from the extension).
    options : WriteOptions, optional
        How to write it; ``overrides`` change single fields (``tolerance=1e-4``,
        ``vat_encoding="png16"``, ...).  An option the format does not take is refused.

    Returns
    -------
    gltfbake.formats.WriteReport
        The files written, their bytes and frames (and the compact replay's measurements).

    Raises
    ------
    gltfbake.OutputError
        The output cannot be written; nothing is left behind."""
    from dataclasses import fields

    from .errors import ParameterError
    from .formats import check_options, infer_format, write_source

    if not isinstance(source, FrameSource):  # (a path, an Asset: what the writers would fail on far inside)
        raise TypeError(f"gltfbake.write takes a bake (gltfbake.bake(...)) or its result, not {type(source).__name__}")
    o = (options or WriteOptions()).replace(**({"format": format} if format else {}), **overrides)
    if o.all_animations:  # a bake is one clip: every clip is a file-to-file job's (it would write only this one)
        raise ParameterError("{all_animations} does nothing here: a bake holds one clip; bake every clip of a file "
                             "with gltfbake.cli.pipeline.bake_file(input, output, BakeOptions(...), "
                             "WriteOptions(all_animations=True))", "all_animations")
    defaults = WriteOptions()
    set_here = {f.name for f in fields(o) if getattr(o, f.name) != getattr(defaults, f.name)} | set(overrides)
    check_options(infer_format(path, o.format), set_here, o.replay)  # (as the command line refuses them)
    return write_source(source, path, o)
