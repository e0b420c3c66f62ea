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


def identifiers(names, fallbacks) -> list:
    """Unique names usable as USD prim names (letters, digits and ``_``, not starting with a
    digit), from :func:`unique_names`."""
    out = []
    for n in unique_names(names, fallbacks):
        ident = re.sub(r"[^A-Za-z0-9_]", "_", n)
        out.append(ident if not ident[:1].isdigit() else "_" + ident)
    seen: dict = {}
    for i, n in enumerate(out):  # replacing '.' and '-' can make two equal again
        if n in seen:
            seen[n] += 1
            out[i] = f"{n}_{seen[n]}"
        else:
            seen[n] = 1
    return out


def unique_names(names, fallbacks) -> list:
    """:func:`safe_name` of each, made unique (case-insensitively, for case-insensitive file
    systems) by appending ``_2``, ``_3``, ... to later repeats."""
    out, seen = [], set()
    for name, fallback in zip(names, fallbacks):
        base = safe_name(name, fallback)
        cand, n = base, 1
        while cand.lower() in seen:
            n += 1
            cand = f"{base[:MAX_LENGTH - len(str(n)) - 1]}_{n}"
        seen.add(cand.lower())
        out.append(cand)
    return out
