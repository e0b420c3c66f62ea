"""OpenEXR scanline images written a block of rows at a time, with the bytes OpenEXR gives the
image written whole.

OpenEXR's ZIP compression deflates each block of :data:`BLOCK_ROWS` scanlines alone, and a
single-part scanline file is its header, a table of each block's offset, then the blocks in
order (each its first row's y, its size and its data).  So the rows are handed to OpenEXR a
piece at a time (a whole number of blocks, as a small image of its own written into memory),
each piece's blocks are copied into the file with their y moved to where the piece starts, and
the header of the first piece, its data and display windows given the whole image's height, is
written first; the offset table is written last, in the space left for it.  OpenEXR (the
``OpenEXR`` package) is imported by the caller and handed in."""
from __future__ import annotations

import io
import struct

import numpy as np

BLOCK_ROWS = 16  # scanlines per block of ZIP_COMPRESSION (OpenEXR's ZIP; ZIPS would be 1)


def _attributes(data: bytes) -> tuple[dict, int]:
    """({name: (offset of its value, size)}, the header's end) of a single-part EXR file."""
    pos, found = 8, {}
    while data[pos] != 0:
        name_end = data.index(b"\0", pos)
        type_end = data.index(b"\0", name_end + 1)
        (size,) = struct.unpack_from("<i", data, type_end + 1)
        found[data[pos:name_end].decode("latin-1")] = (type_end + 5, size)
        pos = type_end + 5 + size
    return found, pos + 1


class ExrWriter:
    """An RGB scanline EXR of ``width`` x ``height`` (``dtype`` float16: half, float32: float),
    ZIP-compressed, written to the seekable binary file ``fh`` a block of rows at a time
    (:meth:`write`, then :meth:`close`); ``threads``: OpenEXR's for each piece (its blocks are
    compressed alone: the bytes do not depend on it).  OpenEXR's failures are its RuntimeErrors."""

    def __init__(self, openexr, fh, width: int, height: int, dtype, threads: int = 0):
        if width < 1 or height < 1:  # OpenEXR refuses an empty data window too ("Invalid display window")
            raise ValueError(f"an EXR image is at least 1 x 1 texels, not {width} x {height}")
        self.openexr, self.fh, self.width, self.height, self.threads = openexr, fh, width, height, threads
        self.dtype = np.dtype(dtype)
        self.rows = 0  # rows handed to OpenEXR so far
        self.tail: np.ndarray | None = None  # rows short of a whole block, kept for the next rows
        self.blocks = -(-height // BLOCK_ROWS)
        self.offsets: list[int] = []
        self.table = 0  # where the offset table goes

    def write(self, rgb: np.ndarray) -> None:
        """Append rows ``rgb`` [n, width, 3] of the writer's dtype."""
        if rgb.ndim != 3 or rgb.shape[1:] != (self.width, 3) or rgb.dtype != self.dtype:
            raise ValueError(f"ExrWriter takes [n, {self.width}, 3] {self.dtype.name} rows")
        if self.tail is not None:
            rgb = np.concatenate([self.tail, rgb])
            self.tail = None
        if self.rows + len(rgb) > self.height:
            raise ValueError("more rows than the EXR's height")
        whole = len(rgb) if self.rows + len(rgb) == self.height else len(rgb) - len(rgb) % BLOCK_ROWS
        if whole:
            self._piece(rgb[:whole])
        if whole < len(rgb):
            self.tail = rgb[whole:].copy()  # (the caller may reuse its buffer)

    def _piece(self, rgb: np.ndarray) -> None:
        """Rows ``rgb`` (whole blocks, or the image's last rows) through OpenEXR, into the file."""
        ox = self.openexr
        buf = io.BytesIO()
        header = {"compression": ox.ZIP_COMPRESSION, "type": ox.scanlineimage}
        with ox.File(header, {"RGB": np.ascontiguousarray(rgb)}, self.threads) as f:
            f.write(buf)
        data = buf.getbuffer()
        attrs, end = _attributes(bytes(data[:min(len(data), 1 << 16)]))
        count = -(-len(rgb) // BLOCK_ROWS)
        if not self.offsets:  # the first piece: its header, with the whole image's windows
            head = bytearray(data[:end])
            for name in ("dataWindow", "displayWindow"):
                at, size = attrs[name]
                assert size == 16, "a box2i is four int32s"
                struct.pack_into("<i", head, at + 12, self.height - 1)  # (xmin, ymin, xmax, ymax)
            self.fh.write(head)
            self.table = self.fh.tell()
            self.fh.write(bytes(8 * self.blocks))  # the offsets, once every block's is known
        starts = struct.unpack_from(f"<{count}Q", data, end)
        for start in starts:
            y, size = struct.unpack_from("<ii", data, start)
            self.offsets.append(self.fh.tell())
            self.fh.write(struct.pack("<ii", y + self.rows, size))
            self.fh.write(data[start + 8:start + 8 + size])
        del data
        self.rows += len(rgb)

    def close(self) -> None:
        """Finish the image (every row must have been written): the offset table."""
        if self.rows != self.height or self.tail is not None:
            raise ValueError(f"{self.rows} rows written of the EXR's {self.height}")
        end = self.fh.tell()
        self.fh.seek(self.table)
        self.fh.write(struct.pack(f"<{self.blocks}Q", *self.offsets))
        self.fh.seek(end)
