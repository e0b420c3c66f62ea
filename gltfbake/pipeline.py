"""One bake from file to file, as the command line runs it (``gltfbake bake`` and each job of
``gltfbake batch``): load, choose the clip(s) and times, bake, write, and the Make depfile."""
from __future__ import annotations

import os

from .bake import DEFAULT, Bake
from .times import TimeSpec


def clip_label(asset, index) -> str:
    """A clip's name for folder and member names: its name, else ``animation{index}``."""
    name = asset.gltf.animations[index].name
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in (name or ""))
    return safe or f"animation{index}"


def bake_file(input, output, *, fmt=None, animation=None, all_animations=False, spec: TimeSpec | None = None,
              space="world", normals=True, interpolation="linear", frame_start=0, compress=False,
              max_output_bytes=None, depfile=None, progress=None, precision="single") -> dict:
    """Bake ``input`` to ``output``; returns the writer's report plus the bakes made."""
    from .asset import load
    from .writers import infer_format, write, write_multi

    fmt = infer_format(output, fmt)  # a bad name fails before the bake, not after
    asset = load(input)
    spec = spec or TimeSpec()
    common = dict(times=spec, normals=normals, space=space, max_output_bytes=max_output_bytes, progress=progress,
                  precision=precision)
    options = {"npz": {"compress": compress, "normals": normals},
               "glb": {"interpolation": interpolation, "normals": normals},
               "gltf": {"interpolation": interpolation, "normals": normals},
               "obj": {"frame_start": frame_start, "normals": normals},
               "pc2": {"frame_start": frame_start},
               "mdd": {}}[fmt]
    if all_animations and asset.gltf.animations:
        bakes = [(clip_label(asset, i), Bake(asset, animation=i, **common)) for i in range(len(asset.gltf.animations))]
        labels = [label for label, _ in bakes]
        if len(set(labels)) != len(labels):  # two clips with one name: number them all
            bakes = [(f"{i}_{label}", b) for i, (label, b) in enumerate(bakes)]
        info = write_multi(bakes, output, format=fmt, **options)
    else:
        job = Bake(asset, animation=DEFAULT if animation is None else animation, **common)
        bakes = [(None, job)]
        info = write(job, output, format=fmt, **options)
    if depfile:
        write_depfile(depfile, output, asset.doc.files_read)
    info["bakes"] = bakes
    return info


def _escape(path: str) -> str:
    return path.replace("\\", "\\\\").replace(" ", "\\ ").replace("#", "\\#").replace("$", "$$")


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
