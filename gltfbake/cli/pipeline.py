"""One bake from file to file, as the command line runs it (``gltfbake bake`` and each job of
``gltfbake batch``): load, choose the clip(s) and times, bake, write, and the Make depfile."""
from __future__ import annotations

import os

from ..engine.bake import Bake
from ..engine.options import BakeOptions, WriteOptions
from ..io.names import unique_names
from ..formats import FOLDER_FORMATS, WriteReport


def clip_labels(asset) -> list:
    """Folder and member names of the clips: each clip's name made safe (no separators, ``..``,
    control characters; bounded; unique), else ``animation{index}``."""
    anims = asset.gltf.animations or []
    return unique_names([a.name for a in anims], [f"animation{i}" for i in range(len(anims))])


PER_CLIP_FILES = ("usd",)  # the formats whose --all-animations bake writes a file per clip


def planned_clips(input) -> list | None:
    """The clip labels an ``--all-animations`` bake of ``input`` would use (:func:`clip_labels`),
    from its JSON alone: a GLB's first chunk is read, not its binary chunk, nor any buffer.  None
    without clips, or where the JSON cannot be read (the input's own bake reports that)."""
    import json
    import struct

    from ..gltf.document import MAX_JSON_BYTES
    from ..gltf.spec import CHUNK_JSON, GLB_MAGIC

    try:
        with open(input, "rb") as fh:
            head = fh.read(20)
            if head[:4] == GLB_MAGIC and len(head) == 20:
                size, kind = struct.unpack_from("<II", head, 12)
                text = fh.read(size) if kind == CHUNK_JSON and size <= MAX_JSON_BYTES else b"null"
            else:
                text = head + fh.read(MAX_JSON_BYTES)
        doc = json.loads(text.decode("utf-8-sig"))
    except (OSError, ValueError, RecursionError):
        return None
    anims = doc.get("animations") if isinstance(doc, dict) else None
    if not isinstance(anims, list) or not anims:
        return None
    return unique_names([a.get("name") if isinstance(a, dict) else None for a in anims],
                        [f"animation{i}" for i in range(len(anims))])


def planned_outputs(output, fmt: str, depfile=None, clips=None) -> list:
    """(path, is a folder) of everything a bake to ``output`` writes, known before it runs (all
    but USD's copied textures, whose names need the images' types).  ``clips``: the labels
    (:func:`clip_labels`) of an ``--all-animations`` bake, for the formats that write a file per
    clip (USD)."""
    output = os.fspath(output)
    if fmt in PER_CLIP_FILES and clips:
        from ..formats.usd import clip_paths

        out = [(p, False) for p in clip_paths(output, clips)]
    else:
        out = [(output, fmt in FOLDER_FORMATS)]
    if fmt == "gltf":
        out.append((os.path.splitext(output)[0] + ".bin", False))
    if depfile:
        out.append((os.fspath(depfile), False))
    return out


def bake_file(input, output, bake: BakeOptions = BakeOptions(), write: WriteOptions = WriteOptions(), *,
              depfile=None, progress=None, make_parents=False) -> WriteReport:
    """Bake ``input`` to ``output`` (and ``depfile``): everything is written, or nothing.

    Before anything is read past the document, every planned output is checked against the files
    the asset names (itself, its buffers and images): writing over any of them is refused.
    Returns the writer's report with the bakes made (``bakes``)."""
    from ..api import load
    from ..formats import guarded, infer_format, write_source
    from ..io.atomic import check_distinct, transaction

    fmt = infer_format(output, write.format)  # a bad name fails before the bake, not after
    asset = load(input)
    labels = clip_labels(asset) if write.all_animations and asset.gltf.animations else None
    planned = planned_outputs(output, fmt, depfile, labels)
    check_distinct(planned)
    with transaction() as outputs, guarded(asset):  # the library's check, before the bake
        for path, folder in planned:
            outputs.claim(path, folder=folder)
        if make_parents:
            outputs.make_parents(output)
        if labels:
            bakes = [(label, Bake(asset, bake, animation=i, progress=progress)) for i, label in enumerate(labels)]
            info = write_source(bakes, output, write.replace(format=fmt))
        else:
            bakes = [(None, Bake(asset, bake, progress=progress))]
            info = write_source(bakes[0][1], output, write.replace(format=fmt))
        if depfile:
            write_depfile(depfile, depfile_targets(output, fmt, info.files), asset.doc.files_read)
    info.bakes = bakes
    return info


def _escape(path: str) -> str:
    """A path as Make reads it in a rule (spaces, '#', ':' and '$' escaped)."""
    return (path.replace("\\", "\\\\").replace(" ", "\\ ").replace("#", "\\#").replace(":", "\\:")
            .replace("$", "$$"))


def depfile_targets(output, fmt: str, files) -> list:
    """What a depfile names as written: a folder output itself (it is replaced whole), else every
    file the writer reports (a ``.gltf`` and its ``.bin``, USD's file per clip and its textures),
    spelled from ``output`` as given, the way the Makefile's rule names it (``$@``)."""
    output = os.fspath(output)
    if fmt in FOLDER_FORMATS:
        return [output]
    folder = os.path.dirname(output)
    return [output if os.path.basename(f) == os.path.basename(output) else os.path.join(folder, os.path.basename(f))
            for f in files]


def write_depfile(depfile, targets, inputs) -> None:
    """A Make rule ``targets: every file the bake read`` (the .gltf, its .bin files, images).
    ``targets``: the files written (a path, or a list of them)."""
    from ..io.atomic import atomic_file

    cwd = os.getcwd()
    seen = []
    for p in inputs:
        rel = os.path.relpath(p, cwd)
        name = p if rel.startswith("..") else rel  # relative below the working folder, else absolute
        if name not in seen:
            seen.append(name)
    targets = [os.fspath(targets)] if isinstance(targets, (str, os.PathLike)) else [os.fspath(t) for t in targets]
    text = " ".join(_escape(t) for t in dict.fromkeys(targets)) + ": " + " ".join(_escape(p) for p in seen) + "\n"
    with atomic_file(depfile, "w") as fh:
        fh.write(text)
