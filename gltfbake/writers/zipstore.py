"""A minimal, deterministic writer of stored (uncompressed) ZIP64 archives.

``zipfile`` copies every array into bytes chunks and computes each CRC-32 in line with the
write; for bakes of hundreds of megabytes that doubles the cost of writing.  Here the array's
memory goes to the file as it is, and the CRC of each chunk is computed on a second thread
while the chunk is written (both release the GIL).  Entries carry fixed timestamps (1980-01-01)
so that the same arrays always give the same bytes.  Readers: any ZIP64 reader (numpy.load,
Python's zipfile, Info-ZIP).
"""
from __future__ import annotations

import struct
import zlib
from concurrent.futures import ThreadPoolExecutor

CHUNK = 32 << 20
_DOS_DATE = (0 << 9) | (1 << 5) | 1  # 1980-01-01
_DOS_TIME = 0
_V = 45  # version needed: ZIP64


class StoredZipWriter:
    def __init__(self, fileobj):
        self.f = fileobj
        self.entries = []  # (name bytes, crc, size, offset)
        self._crc_pool = ThreadPoolExecutor(1)

    def add(self, name: str, parts) -> None:
        """Write one member made of ``parts`` (bytes-like objects, e.g. memoryviews of arrays)."""
        f = self.f
        bname = name.encode("utf-8")
        offset = f.tell()
        extra = struct.pack("<HHQQ", 1, 16, 0, 0)
        f.write(struct.pack("<IHHHHHIIIHH", 0x04034B50, _V, 0x0800, 0, _DOS_TIME, _DOS_DATE, 0,
                            0xFFFFFFFF, 0xFFFFFFFF, len(bname), len(extra)))
        f.write(bname)
        f.write(extra)
        crc = 0
        size = 0
        pending = None
        for part in parts:
            mv = memoryview(part).cast("B")
            for s in range(0, len(mv), CHUNK):
                chunk = mv[s : s + CHUNK]
                prev = pending
                pending = self._crc_pool.submit(lambda c, p: zlib.crc32(c, p.result() if p else 0), chunk, prev)
                f.write(chunk)
                size += len(chunk)
        if pending is not None:
            crc = pending.result()
        end = f.tell()
        f.seek(offset + 14)
        f.write(struct.pack("<I", crc))
        f.seek(offset + 30 + len(bname) + 4)
        f.write(struct.pack("<QQ", size, size))
        f.seek(end)
        self.entries.append((bname, crc, size, offset))

    def close(self) -> None:
        self._crc_pool.shutdown()
        f = self.f
        cd_start = f.tell()
        for bname, crc, size, offset in self.entries:
            extra = struct.pack("<HHQQQ", 1, 24, size, size, offset)
            f.write(struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, (3 << 8) | _V, _V, 0x0800, 0, _DOS_TIME, _DOS_DATE,
                                crc, 0xFFFFFFFF, 0xFFFFFFFF, len(bname), len(extra), 0, 0, 0, 0o100644 << 16,
                                0xFFFFFFFF))
            f.write(bname)
            f.write(extra)
        cd_end = f.tell()
        n = len(self.entries)
        f.write(struct.pack("<IQHHIIQQQQ", 0x06064B50, 44, (3 << 8) | _V, _V, 0, 0, n, n, cd_end - cd_start, cd_start))
        f.write(struct.pack("<IIQI", 0x07064B50, 0, cd_end, 1))
        f.write(struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, min(n, 0xFFFF), min(n, 0xFFFF), 0xFFFFFFFF, 0xFFFFFFFF, 0))
