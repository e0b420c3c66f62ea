"""Reading back the NPZ files gltfbake writes (the other half of :mod:`.npz`): one clip
(``times`` and ``{key}/...`` members) or several (``--all-animations``: ``{clip}/times`` and
``{clip}/{key}/...``), checked before any array is read, so that a hostile or truncated file
cannot make numpy allocate what it claims.  ``compare`` and ``preview`` read NPZ files here."""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from ..defaults import MAX_OUTPUT_GB, gib_bytes
from ..errors import GltfError, UsageError

UNRECORDED = object()  # an NPZ whose manifest does not say which clip it holds


@dataclass
class Clip:
    """One clip of a bake as compare reads it: ``label`` is its member prefix in an NPZ of several
    clips (None for one clip); ``animation`` the manifest's record of the clip (``{"index",
    "name", ...}``, None for the rest pose, :data:`UNRECORDED`); ``triangles`` {key: [T, 3]}
    where the NPZ has them."""

    label: str | None
    times: np.ndarray
    positions: dict
    animation: object = UNRECORDED
    triangles: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)  # space, skinning, scene as the manifest records them
    info: dict = field(default_factory=dict)  # key -> {"node_name", "mesh_name", "primitive", ...} where known

    @property
    def name(self) -> str | None:
        """The clip's name as a replay or an NPZ of several clips calls it."""
        if self.label is not None:
            return self.label
        rec = self.animation
        if rec is UNRECORDED:
            return None
        if rec is None:
            return "bake"
        assert isinstance(rec, dict)  # read_clip keeps a dict, None or UNRECORDED
        return rec.get("name") or f"animation{rec.get('index')}"


def check_members(zf, name: str, limit: int | None = None, wanted=None) -> None:
    """Refuse, before any array is read, a member whose .npy header claims more data than the
    archive holds for it (a hostile or truncated file must not make numpy allocate its claim),
    and members to be read (``wanted(filename)``) that together declare more than ``limit``
    bytes uncompressed (a zip bomb's deflate ratio stays within what deflate can hold)."""
    import zipfile

    total = 0
    for info in zf.infolist():
        if not info.filename.endswith(".npy"):
            continue
        if info.compress_type == zipfile.ZIP_DEFLATED and info.file_size > 1100 * max(info.compress_size, 1):
            raise GltfError(f"member {info.filename} claims {info.file_size} bytes from {info.compress_size}, more "
                            "than deflate can hold", None, name)
        if wanted is None or wanted(info.filename):
            total += info.file_size
            if limit is not None and total > limit:
                raise GltfError(f"its members declare more than {limit / 2**30:.3g} GiB uncompressed (at "
                                f"{info.filename}): over what --max-output-gb allows compare to hold (both bakes together)", None,
                                name)
        with zf.open(info) as f:
            major, _ = np.lib.format.read_magic(f)
            read = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
            shape, _, dtype = read(f)
            head = f.tell()
        if dtype.hasobject:
            raise GltfError(f"member {info.filename} holds Python objects", None, name)
        need = int(np.prod(shape, dtype=object)) * dtype.itemsize
        if head + need != info.file_size:
            raise GltfError(f"member {info.filename} declares shape {shape} ({need} bytes), it holds "
                            f"{info.file_size - head}", None, name)


def read_member(name: str) -> bool:
    """The members compare reads (normals are not)."""
    return name.endswith(("times.npy", "/positions.npy", "/indices.npy")) or name == "manifest.npy"


def read_manifest(d) -> dict:
    try:
        raw = d["manifest"] if "manifest" in d.files else None
        m = json.loads(str(raw.reshape(-1)[0])) if raw is not None and raw.dtype.kind == "U" and raw.size == 1 else {}
    except (ValueError, TypeError, IndexError):
        return {}
    return m if isinstance(m, dict) else {}


def clip_prefixes(d, manifest: dict, name: str) -> list:
    """(label, member prefix) of each clip in file order: one clip, or the manifest's clips."""
    if "times" in d.files:
        return [(None, "")]
    labels = manifest.get("clips")
    if isinstance(labels, list) and labels and all(isinstance(x, str) and f"{x}/times" in d.files for x in labels):
        return [(x, f"{x}/") for x in labels]
    raise GltfError("not a gltfbake NPZ (no 'times' member, and no clips in its manifest)", None, name)


def read_clip(d, label, prefix: str, record: dict, name: str) -> Clip:
    times = d[prefix + "times"]
    if times.ndim != 1 or times.dtype.kind != "f" or not np.all(np.isfinite(times)):
        raise GltfError(f"'{prefix}times' must be a 1-D array of finite floats, is {times.dtype} {times.shape}",
                        None, name)
    prims, tris = {}, {}
    for f in d.files:
        if f.startswith(prefix) and f.endswith("/positions"):
            key = f[len(prefix): -len("/positions")]
            if label is not None and "/" in key:
                continue  # another clip's member
            p = d[f]
            if p.ndim != 3 or p.shape[2] != 3 or p.dtype.kind != "f" or len(p) != len(times):
                raise GltfError(f"'{f}' must be floats [{len(times)}, V, 3] (one row per time), is "
                                f"{p.dtype} {p.shape}", None, name)
            prims[key] = p
            if f"{prefix}{key}/indices" in d.files:
                tris[key] = d[f"{prefix}{key}/indices"]
    animation = record.get("animation", UNRECORDED) if isinstance(record, dict) else UNRECORDED
    if animation is not UNRECORDED and animation is not None and not isinstance(animation, dict):
        animation = UNRECORDED
    record = record if isinstance(record, dict) else {}
    settings = {k: record[k] for k in ("space", "skinning", "scene") if k in record}
    info = record.get("primitives")
    if not isinstance(info, dict):
        info = {}
    return Clip(label, times, prims, animation, tris, settings, {k: v for k, v in info.items() if isinstance(v, dict)})


def read_npz(path, max_output_gb: float = MAX_OUTPUT_GB) -> list:
    """Every :class:`Clip` of a gltfbake NPZ (one, or each of an ``--all-animations`` bake),
    checked: times 1-D finite floats, positions float arrays [F, V, 3] with F = len(times); the
    members read declare at most ``max_output_gb`` GiB (refused before any is read)."""
    import zipfile

    from ..io.files import open_regular

    name = os.path.basename(os.fspath(path))
    try:
        os.close(open_regular(path))
        with zipfile.ZipFile(path) as zf:
            check_members(zf, name, gib_bytes(max_output_gb), read_member)
        with np.load(path, allow_pickle=False) as d:
            manifest = read_manifest(d)
            records = manifest.get("manifests")
            if not isinstance(records, dict):
                records = {}
            return [read_clip(d, label, prefix, manifest if label is None else records.get(label, {}), name)
                    for label, prefix in clip_prefixes(d, manifest, name)]
    except GltfError:
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, NotImplementedError) as exc:
        raise GltfError(f"cannot read NPZ: {getattr(exc, 'strerror', None) or exc}", None, name) from None


def load_npz(path, clip: str | None = None) -> tuple[np.ndarray, dict]:
    """(times, {key: positions}) of one clip of a gltfbake NPZ: its only clip, or of an NPZ of
    several the one labelled ``clip`` (default: the first), whose keys are then the member
    prefixes (``{clip}/{key}``, as the NPZ names its members)."""
    clips = read_npz(path)
    if clips[0].label is None:
        return clips[0].times, clips[0].positions
    chosen = select_clip(clips, clip, os.path.basename(os.fspath(path))) if clip is not None else clips[0]
    return chosen.times, {f"{chosen.label}/{k}": p for k, p in chosen.positions.items()}


def select_clip(clips: list, wanted, file: str) -> Clip:
    for c in clips:
        if c.name == str(wanted):
            return c
    raise UsageError(f"{file} has no clip {wanted!r}; its clips: {', '.join(repr(c.name) for c in clips)}")
