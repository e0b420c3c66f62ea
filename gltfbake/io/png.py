"""PNG, the part of it vertex animation textures need: RGB, 8 or 16 bits per channel, written
with filter type 0 and a fixed deflate level (same pixels, same bytes); read back with filter
types 0 (None), 1 (Sub) and 2 (Up), the ones that vectorise over a row."""
from __future__ import annotations

import struct
import zlib

import numpy as np

from ..errors import GltfError

SIGNATURE = b"\x89PNG\r\n\x1a\n"
ROWS_PER_BLOCK = 256  # rows handed to deflate at a time: the encoded image is never held twice


def _bad(path: str, message: str) -> GltfError:
    return GltfError(message, None, path)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def write_png(fh, rgb: np.ndarray, level: int = 1) -> None:
    """Write ``rgb`` [H, W, 3] (uint8 or uint16) to the binary file ``fh`` as a PNG."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype not in (np.uint8, np.uint16):
        raise ValueError("write_png takes an [H, W, 3] uint8 or uint16 array")
    h, w, _ = rgb.shape
    depth = 16 if rgb.dtype == np.uint16 else 8
    fh.write(SIGNATURE + _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, 2, 0, 0, 0)))
    z = zlib.compressobj(level)
    big = rgb.astype(">u2" if depth == 16 else np.uint8, copy=False)
    out = []
    for s in range(0, h, ROWS_PER_BLOCK):
        rows = big[s:s + ROWS_PER_BLOCK].reshape(-1, w * 3)
        framed = np.zeros((len(rows), 1 + rows.nbytes // len(rows)), np.uint8)  # filter byte 0, then the row
        framed[:, 1:] = rows.view(np.uint8).reshape(len(rows), -1)
        out.append(z.compress(framed.tobytes()))
        if sum(map(len, out)) > 1 << 24:
            fh.write(_chunk(b"IDAT", b"".join(out)))
            out = []
    out.append(z.flush())
    fh.write(_chunk(b"IDAT", b"".join(out)) + _chunk(b"IEND", b""))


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
