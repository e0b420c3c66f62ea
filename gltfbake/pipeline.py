"""One bake from file to file, as the command line runs it (``gltfbake bake`` and each job of
``gltfbake batch``): load, choose the clip(s) and times, bake, write, and the Make depfile."""
from __future__ import annotations

import os

from .engine.bake import Bake
from .options import BakeOptions, WriteOptions
from .names import unique_names
from .writers import FOLDER_FORMATS, WriteReport


def clip_labels(asset) -> list:
    """Folder and member names of the clips: each clip's name made safe (no separators, ``..``,
    control characters; bounded; unique), else ``animation{index}``."""
    anims = asset.gltf.animations or []
    return unique_names([a.name for a in anims], [f"animation{i}" for i in range(len(anims))])


def planned_outputs(output, fmt: str, depfile=None) -> list:
    """(path, is a folder) of everything a bake to ``output`` writes, known before it runs."""
    out = [(os.fspath(output), fmt in FOLDER_FORMATS)]
    if fmt == "gltf":
        out.append((os.path.splitext(os.fspath(output))[0] + ".bin", False))
    if depfile:
        out.append((os.fspath(depfile), False))
    return out


def bake_file(input, output, bake: BakeOptions = BakeOptions(), write: WriteOptions = WriteOptions(), *,
              depfile=None, progress=None, make_parents=False) -> WriteReport:
    """Bake ``input`` to ``output`` (and ``depfile``): everything is written, or nothing.

    Before anything is read past the document, every planned output is checked against the files
    the asset names (itself, its buffers and images): writing over any of them is refused.
    Returns the writer's report with the bakes made (``bakes``)."""
    from .api import load
    from .writers import infer_format, write_source
    from .writers.atomic import transaction

    fmt = infer_format(output, write.format)  # a bad name fails before the bake, not after
    asset = load(input)
    with transaction(protect=asset.doc.referenced_files()) as outputs:
        for path, folder in planned_outputs(output, fmt, depfile):
            outputs.claim(path, folder=folder)
        if make_parents:
            outputs.make_parents(output)
        if write.all_animations and asset.gltf.animations:
            bakes = [(label, Bake(asset, bake, animation=i, progress=progress))
                     for i, label in enumerate(clip_labels(asset))]
            info = write_source(bakes, output, write.replace(format=fmt))
        else:
            bakes = [(None, Bake(asset, bake, progress=progress))]
            info = write_source(bakes[0][1], output, write.replace(format=fmt))
        if depfile:
            write_depfile(depfile, output, asset.doc.files_read)
    info.bakes = bakes
    return info


def _escape(path: str) -> str:
    """A path as Make reads it in a rule (spaces, '#', ':' and '$' escaped)."""
    return (path.replace("\\", "\\\\").replace(" ", "\\ ").replace("#", "\\#").replace(":", "\\:")
            .replace("$", "$$"))


def write_depfile(depfile, target, inputs) -> None:
    """A Make rule ``target: every file the bake read`` (the .gltf, its .bin files, images)."""
    from .writers.atomic import atomic_file

    cwd = os.getcwd()
    seen = []
    for p in inputs:
        rel = os.path.relpath(p, cwd)
        name = p if rel.startswith("..") else rel  # relative below the working folder, else absolute
        if name not in seen:
            seen.append(name)
    text = f"{_escape(os.fspath(target))}: " + " ".join(_escape(p) for p in seen) + "\n"
    with atomic_file(depfile, "w") as fh:
        fh.write(text)
