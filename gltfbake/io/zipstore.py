"""A minimal, deterministic writer of stored (uncompressed) ZIP64 archives.

``zipfile`` copies every array into bytes chunks and computes each CRC-32 in line with the
write; for bakes of hundreds of megabytes that doubles the cost of writing.  Here the array's
memory goes to the file as it is, and the CRC of each chunk is computed on a second thread
while the chunk is written (both release the GIL).

Every member's size is known before its data (a bake's arrays have known shapes), so members
are laid out up front (:meth:`StoredZipWriter.reserve`) and filled later, each in order but
several at once: a streamed bake writes its positions and normals chunk by chunk into their
own members.  Entries carry fixed timestamps (1980-01-01) so that the same arrays always give
the same bytes.  Readers: any ZIP64 reader (numpy.load, Python's zipfile, Info-ZIP).
"""
from __future__ import annotations

import os
import struct
import zlib
from concurrent.futures import Future, ThreadPoolExecutor

CHUNK = 32 << 20
_DOS_DATE = (0 << 9) | (1 << 5) | 1  # 1980-01-01
_DOS_TIME = 0
_V = 45  # version needed: ZIP64


def byte_view(data) -> memoryview:
    """``data`` (bytes or a C-contiguous array) as a flat memoryview of bytes, an empty array
    included (a memoryview of an array with a zero in its shape cannot be cast)."""
    mv = memoryview(data)
    return mv.cast("B") if mv.nbytes else memoryview(b"")


def _pwrite(fd: int, data, offset: int) -> None:
    mv = byte_view(data)
    while len(mv):
        n = os.pwrite(fd, mv, offset)
        mv, offset = mv[n:], offset + n


class Member:
    """One reserved member: :meth:`append` its bytes in order; the CRC follows on a thread."""

    def __init__(self, zw: "StoredZipWriter", bname: bytes, offset: int, data: int, size: int):
        self.zw, self.bname, self.offset, self.data, self.size = zw, bname, offset, data, size
        self.written = 0
        self._crc: Future[int] | None = None  # future of the CRC so far

    def append(self, buf) -> None:
        mv = byte_view(buf)
        if self.written + len(mv) > self.size:
            raise ValueError(f"{self.bname.decode()}: more bytes than reserved")
        for s in range(0, len(mv), CHUNK):
            chunk = mv[s : s + CHUNK]
            self._crc = self.zw._crc_pool.submit(lambda c, p: zlib.crc32(c, p.result() if p else 0), chunk, self._crc)
            _pwrite(self.zw.fd, chunk, self.data + self.written)
            self.written += len(chunk)

    def sync(self) -> int:
        """The CRC of what was appended; once returned, the appended buffers may be reused."""
        return self._crc.result() if self._crc is not None else 0


class StoredZipWriter:
    def __init__(self, fileobj):
        fileobj.flush()
        self.f = fileobj
        self.fd = fileobj.fileno()
        self.end = fileobj.tell()  # where the next member goes
        self.entries: list[Member] = []
        self._crc_pool = ThreadPoolExecutor(1)

    def reserve(self, name: str, size: int) -> Member:
        """Lay out a member of ``size`` bytes after the last one; fill it with ``append``."""
        bname = name.encode("utf-8")
        offset = self.end
        extra = struct.pack("<HHQQ", 1, 16, size, size)
        head = struct.pack("<IHHHHHIIIHH", 0x04034B50, _V, 0x0800, 0, _DOS_TIME, _DOS_DATE, 0,
                           0xFFFFFFFF, 0xFFFFFFFF, len(bname), len(extra)) + bname + extra
        _pwrite(self.fd, head, offset)  # its CRC is patched in by close()
        m = Member(self, bname, offset, offset + len(head), size)
        self.end = m.data + size
        self.entries.append(m)
        return m

    def add(self, name: str, parts) -> None:
        """Write one member made of ``parts`` (bytes-like objects, e.g. memoryviews of arrays)."""
        parts = [byte_view(p) for p in parts]
        m = self.reserve(name, sum(len(p) for p in parts))
        for p in parts:
            m.append(p)

    def close(self) -> None:
        try:
            cd = []
            for m in self.entries:
                if m.written != m.size:
                    raise ValueError(f"{m.bname.decode()}: {m.written} of {m.size} bytes written")
                crc = m.sync()
                _pwrite(self.fd, struct.pack("<I", crc), m.offset + 14)
                extra = struct.pack("<HHQQQ", 1, 24, m.size, m.size, m.offset)
                cd.append(struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, (3 << 8) | _V, _V, 0x0800, 0, _DOS_TIME,
                                      _DOS_DATE, crc, 0xFFFFFFFF, 0xFFFFFFFF, len(m.bname), len(extra), 0, 0, 0,
                                      0o100644 << 16, 0xFFFFFFFF) + m.bname + extra)
            directory = b"".join(cd)
            cd_start, cd_end = self.end, self.end + len(directory)
            n = len(self.entries)
            tail = (struct.pack("<IQHHIIQQQQ", 0x06064B50, 44, (3 << 8) | _V, _V, 0, 0, n, n, len(directory), cd_start)
                    + struct.pack("<IIQI", 0x07064B50, 0, cd_end, 1)
                    + struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, min(n, 0xFFFF), min(n, 0xFFFF), 0xFFFFFFFF,
                                  0xFFFFFFFF, 0))
            _pwrite(self.fd, directory + tail, cd_start)
            self.f.seek(cd_end + len(tail))
        finally:
            self.shutdown()

    def shutdown(self) -> None:
        """Stop the CRC thread (also on failure, when the archive is abandoned)."""
        self._crc_pool.shutdown()
