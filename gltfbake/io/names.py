"""Names taken from a glTF file (clip, node, mesh, material and image names), made safe to use as
file, folder, ZIP member or OBJ/MTL names.

A name in a file is data, not a path: ``..``, ``a/b``, a control character or ``CON`` must never
make gltfbake write somewhere else, break a line-based format, or fail on another system.
"""
from __future__ import annotations

import re

MAX_LENGTH = 64
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")
# Windows device names, unusable as file names there whatever their extension.
_RESERVED = {"con", "prn", "aux", "nul", *(f"com{i}" for i in range(10)), *(f"lpt{i}" for i in range(10))}


def safe_name(name, fallback: str) -> str:
    """``name`` with every run of characters other than letters, digits, ``.``, ``-`` and ``_``
    replaced by ``_``, no leading dot (no ``.``/``..``, nothing hidden), at most
    :data:`MAX_LENGTH` characters, not a reserved device name; ``fallback`` when nothing is left."""
    text = _UNSAFE.sub("_", name) if isinstance(name, str) else ""
    text = text.lstrip(".")[:MAX_LENGTH].rstrip(".")
    if not text.strip("._-"):
        return fallback
    if text.split(".", 1)[0].lower() in _RESERVED:
        text = "_" + text
    return text


def identifier(name: str) -> str:
    """``name`` (already :func:`safe_name`) as a USD prim name: letters, digits and ``_``, not
    starting with a digit."""
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return ident if not ident[:1].isdigit() else "_" + ident


def identifiers(names, fallbacks) -> list:
    """Unique names usable as USD prim names (letters, digits and ``_``, not starting with a
    digit), made unique as :func:`unique_names` does."""
    return _unique([identifier(safe_name(n, f)) for n, f in zip(names, fallbacks)])


def primitive_names(prims) -> dict:
    """{key: name} of baked primitives: the one rule every format names them by (USD prims, OBJ
    objects, point-cache and VAT files).  A primitive's name is its glTF node's and mesh's names
    joined by ``_`` (either alone where the other has none), else its key, made an
    :func:`identifier` and unique in order (``arm``, ``arm_2``): a mesh with several primitives, or
    used by several nodes, gets a name per primitive."""
    keys = [pr.key for pr in prims]
    labels = [f"{pr.info.node_name or ''}_{pr.info.mesh_name or ''}".strip("_") or None
              for pr in prims]
    return dict(zip(keys, identifiers(labels, keys)))


def unique_names(names, fallbacks) -> list:
    """:func:`safe_name` of each, made unique (case-insensitively, for case-insensitive file
    systems) by appending ``_2``, ``_3``, ... to later repeats."""
    return _unique([safe_name(n, f) for n, f in zip(names, fallbacks)])


def _unique(bases) -> list:
    """``bases`` made unique case-insensitively, later repeats getting ``_2``, ``_3``, ...; the
    next suffix of each base is remembered, so many repeats (instances) cost linear time."""
    out: list[str] = []
    seen: set[str] = set()
    tried: dict[str, int] = {}  # lower-cased base -> the last suffix given it
    for base in bases:
        cand, n = base, tried.get(base.lower(), 1)
        while cand.lower() in seen:
            n += 1
            cand = f"{base[:MAX_LENGTH - len(str(n)) - 1]}_{n}"
        tried[base.lower()] = n
        seen.add(cand.lower())
        out.append(cand)
    return out
