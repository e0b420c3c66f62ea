"""The one home of gltfbake's defaults, read by the library, the command line and the pytest
plugin alike (so ``--help``, ``gltfbake.bake(asset).result()`` and the fixture cannot disagree)."""
from __future__ import annotations



class _FirstClip:
    """The default clip: the asset's first animation, or the rest pose when it has none.

    A sentinel object, not a string, so that a clip really named "default" can be asked for."""

    _instance = None

    def __new__(cls):
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "FIRST_CLIP"

    def __reduce__(self):  # batch workers receive it pickled: it must stay the one object
        return (_FirstClip, ())


FIRST_CLIP = _FirstClip()
FPS = 30.0
MAX_OUTPUT_GB = 16.0


def gib_bytes(gib: float) -> int:
    """``gib`` GiB in bytes; a limit past 2**63 bytes (``--max-output-gb 1e300``) is that: no
    machine holds more, and a float that large has no int of its own to round to (inf)."""
    return int(min(float(gib), 2.0**33) * 2**30)


MAX_OUTPUT_BYTES = gib_bytes(MAX_OUTPUT_GB)  # refused unless raised: a corrupt input, not real work
COMPARE_TOLERANCE = 1e-4  # gltfbake compare: largest error allowed, relative to the diagonal
GOLDEN_RTOL = 1e-5  # the pytest plugin's default


def clip_index(text: str) -> int | None:
    """A clip given as text (``-a 2``), as an index where it reads as one, else None (a name):
    ASCII digits, fewer than ten of them (``str.isdigit`` alone takes "²", which int() refuses).
    Names are tried first; this is the one rule for what else the text can mean."""
    return int(text) if text.isascii() and text.isdigit() and len(text) < 10 else None
