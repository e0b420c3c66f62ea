"""PNG, the part of it vertex animation textures need: RGB, 8 or 16 bits per channel, written a
block of rows at a time with filter type 0 (None) or 2 (Up) and a fixed deflate (same pixels,
same bytes): ISA-L's (the ``isal`` package) at level 1 where it is installed, else zlib's at
level 1 with a strategy chosen by the first rows; read back with filter types 0 (None), 1 (Sub)
and 2 (Up), the ones that vectorise over a row."""
from __future__ import annotations

import struct
import zlib

import numpy as np

from ..errors import GltfError

SIGNATURE = b"\x89PNG\r\n\x1a\n"
ROWS_PER_BLOCK = 256  # rows handed to deflate at a time: the encoded image is never held twice
IDAT_BYTES = 1 << 18  # deflate's output per IDAT chunk: written as it comes (a texture never holds more)
PIECE = 1 << 16  # bytes of filtered rows handed to ISA-L's deflate at a time (see PngWriter)


def isal_zlib():
    """ISA-L's zlib-compatible module (``isal.isal_zlib``), or None where ``isal`` is not installed.
    Imported here, when a PNG is written, not with gltfbake."""
    try:
        from isal import isal_zlib as module
    except ImportError:
        return None
    return module


def _bad(path: str, message: str) -> GltfError:
    return GltfError(message, None, path)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


SAMPLE_ROWS = 64  # rows both strategies deflate, to choose one (see PngWriter)
RLE_AT_MOST = 1.05  # Z_RLE is chosen when its sample is at most this much larger than the default's


class PngWriter:
    """A PNG written a block of rows at a time (:meth:`write`, then :meth:`close`): the image is
    never held whole.  ``up``: every row after the first is stored as its difference from the
    row above (filter type 2, Up), where rows above are alike (a vertex animation texture of
    one row per frame: the same vertices a frame earlier); otherwise filter type 0.

    ``deflate``: ``"isal"`` (the default where ``isal`` is installed, see :func:`isal_zlib`, for
    a ``level`` of 0 to 3 and no ``strategy``: ISA-L has neither higher levels nor strategies):
    ISA-L at ``level`` 1, about 4x as fast as zlib's fastest strategy here for the same size
    within 2%.  Its output depends on how its input is split, so the filtered rows are handed to
    it in pieces of exactly :data:`PIECE` bytes whatever the blocks of rows written.  ``"zlib"``
    (the default without ``isal``): zlib at ``level``, with ``strategy``, or (None) with the one
    its first :data:`SAMPLE_ROWS` rows choose: run-length matches only (``zlib.Z_RLE``, about
    twice as fast) where that deflates them within :data:`RLE_AT_MOST` of the default
    strategy's size (noise-like rows: the many-primitive benchmark's), else the default strategy
    (smooth rows with repeats: Fox's are 1.7x larger under Z_RLE).  Either way the bytes depend
    on the pixels alone, not on how the rows are handed in."""

    def __init__(self, fh, width: int, height: int, depth: int = 16, level: int = 1,
                 strategy: int | None = None, up: bool = False, deflate: str | None = None):
        if depth not in (8, 16):
            raise ValueError("PngWriter writes 8- or 16-bit RGB")
        self.fh, self.width, self.height, self.depth, self.up, self.level = fh, width, height, depth, up, level
        self.rows = 0
        self.prev: np.ndarray | None = None  # the last row's bytes, for the Up filter
        # ISA-L by default only where it honours the call: its levels are 0 to 3 and it has no
        # strategies (an explicit level past 3, or a strategy, is zlib's)
        isal = isal_zlib() if deflate == "isal" or (deflate is None and strategy is None and 0 <= level <= 3) else None
        if deflate == "isal" and isal is None:
            raise ValueError("deflate='isal' needs the isal package")
        self.carry: bytearray | None = None  # ISA-L: filtered bytes short of a PIECE
        if isal is not None:
            self.z, self.carry = isal.compressobj(level, isal.DEFLATED, 15, 8), bytearray()
        else:
            self.z = None if strategy is None else zlib.compressobj(level, zlib.DEFLATED, 15, 8, strategy)
        self.head: list = []  # rows kept until the sample is complete (strategy None)
        self.out: list = []
        self.pending = 0
        fh.write(SIGNATURE + _chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, depth, 2, 0, 0, 0)))

    def write(self, rgb: np.ndarray) -> None:
        """Append rows ``rgb`` [n, width, 3] (uint16 for depth 16, uint8 for 8)."""
        want = np.uint16 if self.depth == 16 else np.uint8
        if rgb.ndim != 3 or rgb.shape[1:] != (self.width, 3) or rgb.dtype != want:
            raise ValueError(f"PngWriter takes [n, {self.width}, 3] {np.dtype(want).name} rows")
        if self.rows + len(rgb) > self.height:
            raise ValueError("more rows than the PNG's height")
        self.rows += len(rgb)
        if self.z is None:
            self.head.append(rgb.copy())  # (the caller may reuse its buffer)
            if sum(map(len, self.head)) < min(SAMPLE_ROWS, self.height):
                return
            rgb = self._choose()
        for s in range(0, len(rgb), ROWS_PER_BLOCK):
            self._block(rgb[s:s + ROWS_PER_BLOCK])

    def _choose(self) -> np.ndarray:
        """Choose the strategy on the first rows kept; returns every row kept."""
        rows = (np.concatenate(self.head) if self.head else
                np.zeros((0, self.width, 3), np.uint16 if self.depth == 16 else np.uint8))
        self.head = []
        sample = self._framed(rows[:SAMPLE_ROWS], None)
        size = {}
        for strategy in (zlib.Z_RLE, zlib.Z_DEFAULT_STRATEGY):
            z = zlib.compressobj(self.level, zlib.DEFLATED, 15, 8, strategy)
            size[strategy] = len(z.compress(sample.data)) + len(z.flush())
        rle = size[zlib.Z_RLE] <= RLE_AT_MOST * size[zlib.Z_DEFAULT_STRATEGY]
        self.z = zlib.compressobj(self.level, zlib.DEFLATED, 15, 8, zlib.Z_RLE if rle else zlib.Z_DEFAULT_STRATEGY)
        return rows

    def _framed(self, rows: np.ndarray, prev) -> np.ndarray:
        """``rows`` as PNG stores them: each its filter byte, then its bytes (Up: less ``prev``,
        the row above the first, or none)."""
        n = len(rows)
        raw = rows.astype(">u2" if self.depth == 16 else np.uint8, copy=False).reshape(n, -1).view(np.uint8)
        framed = np.empty((n, 1 + raw.shape[1]), np.uint8)
        if self.up:
            framed[:, 0] = 2
            framed[0, 1:] = raw[0] if prev is None else raw[0] - prev
            np.subtract(raw[1:], raw[:-1], out=framed[1:, 1:])
        else:
            framed[:, 0] = 0
            framed[:, 1:] = raw
        return framed

    def _block(self, rows: np.ndarray) -> None:
        framed = self._framed(rows, self.prev)
        if self.up:
            self.prev = rows[-1:].astype(">u2" if self.depth == 16 else np.uint8).reshape(-1).view(np.uint8).copy()
        assert self.z is not None
        if self.carry is None:
            self._emit(self.z.compress(framed.data))
        else:
            self._pieces(framed.reshape(-1))

    def _pieces(self, data: np.ndarray) -> None:
        """ISA-L: ``data`` deflated :data:`PIECE` bytes at a time, the rest kept for the next rows."""
        assert self.carry is not None and self.z is not None
        if self.carry:
            need = PIECE - len(self.carry)
            self.carry += data[:need].tobytes()
            data = data[need:]
            if len(self.carry) < PIECE:
                return
            self._emit(self.z.compress(self.carry))
        whole = len(data) - len(data) % PIECE
        for s in range(0, whole, PIECE):
            self._emit(self.z.compress(data[s:s + PIECE]))
        self.carry = bytearray(data[whole:].tobytes())

    def _emit(self, data: bytes) -> None:
        """Deflate's output, written as IDAT chunks of exactly :data:`IDAT_BYTES` (the last one
        shorter): where the chunks split depends on the stream alone, not on how much each
        call to deflate happened to give back."""
        self.out.append(data)
        self.pending += len(data)
        if self.pending >= IDAT_BYTES:
            stream = b"".join(self.out)
            cut = len(stream) - len(stream) % IDAT_BYTES
            for s in range(0, cut, IDAT_BYTES):
                self.fh.write(_chunk(b"IDAT", stream[s:s + IDAT_BYTES]))
            self.out, self.pending = [stream[cut:]], len(stream) - cut

    def close(self) -> None:
        """Finish the image (every row must have been written)."""
        if self.rows != self.height:
            raise ValueError(f"{self.rows} rows written of the PNG's {self.height}")
        if self.z is None:  # fewer rows than the sample
            rows = self._choose()
            for s in range(0, len(rows), ROWS_PER_BLOCK):
                self._block(rows[s:s + ROWS_PER_BLOCK])
        assert self.z is not None
        if self.carry:
            self.out.append(self.z.compress(self.carry))
        self.out.append(self.z.flush())
        self.fh.write(_chunk(b"IDAT", b"".join(self.out)) + _chunk(b"IEND", b""))


def write_png(fh, rgb: np.ndarray, level: int = 1, strategy: int | None = None, up: bool = False,
              deflate: str | None = None) -> None:
    """Write ``rgb`` [H, W, 3] (uint8 or uint16) to the binary file ``fh`` as a PNG (see
    :class:`PngWriter`)."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype not in (np.uint8, np.uint16):
        raise ValueError("write_png takes an [H, W, 3] uint8 or uint16 array")
    w = PngWriter(fh, rgb.shape[1], rgb.shape[0], 16 if rgb.dtype == np.uint16 else 8, level, strategy, up, deflate)
    w.write(rgb)
    w.close()


def read_png(path: str) -> np.ndarray:
    """The pixels [H, W, 3] (uint8 or uint16) of an RGB PNG as :func:`write_png` writes them (or a
    tool that keeps to filter types 0-2); anything else is an :class:`~gltfbake.errors.GltfError` naming ``path``."""
    with open(path, "rb") as fh:
        data = fh.read()
    if not data.startswith(SIGNATURE):
        raise _bad(path, "not a PNG file")
    pos, header, idat = len(SIGNATURE), None, []
    while pos + 8 <= len(data):
        (n,), kind = struct.unpack(">I", data[pos:pos + 4]), data[pos + 4:pos + 8]
        body = data[pos + 8:pos + 8 + n]
        if len(body) != n:
            raise _bad(path, f"truncated {kind.decode('latin-1')!r} chunk")
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
        pos += 12 + n
    if header is None:
        raise _bad(path, "no IHDR chunk")
    w, h, depth, colour, _, _, interlace = header
    if colour != 2 or depth not in (8, 16) or interlace:
        raise _bad(path, f"an RGB, 8- or 16-bit, non-interlaced PNG is expected "
                         f"(colour type {colour}, depth {depth}, interlace {interlace})")
    bpp = 3 * depth // 8
    stride = 1 + w * bpp
    if w * h * bpp > 1 << 33:
        raise _bad(path, f"{w} x {h} pixels is too large to decode")
    try:
        raw = zlib.decompressobj().decompress(b"".join(idat), h * stride)
    except zlib.error as exc:
        raise _bad(path, f"corrupt image data ({exc})") from None
    if len(raw) != h * stride:
        raise _bad(path, f"{len(raw)} bytes of image data, {h * stride} expected")
    rows = np.frombuffer(raw, np.uint8).reshape(h, stride)
    filters, pix = rows[:, 0], rows[:, 1:].copy()
    if np.any(filters > 2):
        raise _bad(path, f"PNG filter type {int(filters.max())} (Average or Paeth) is not read here; "
                         "re-save it without filters")
    for y in np.flatnonzero(filters):
        if filters[y] == 1:  # Sub: each byte adds the one bpp bytes before it, a running sum per channel byte
            pix[y] = np.cumsum(pix[y].reshape(w, bpp), axis=0, dtype=np.uint8).reshape(-1)
        elif y:  # Up: the row above (decoded) is added; on the first row it is zero
            pix[y] += pix[y - 1]
    if depth == 16:
        return pix.view(">u2").reshape(h, w, 3).astype(np.uint16)
    return pix.reshape(h, w, 3)
