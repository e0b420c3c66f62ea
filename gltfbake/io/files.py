"""Reading files that a bake is given: only regular files, never more than a declared size.

Everything gltfbake reads from disk (the input, its buffers and images, an NPZ to compare) comes
through :func:`read_regular`.  A FIFO, a device such as ``/dev/zero`` or a directory would block
or never end, so the file is opened without blocking and refused unless ``fstat`` says it is a
regular file; its size is checked against the caller's limit before a byte is read.
"""
from __future__ import annotations

import os
import stat


class NotRegular(OSError):
    """The path exists but is not a regular file (a FIFO, a device, a folder, a socket)."""


class TooLarge(OSError):
    """The file is larger than the caller allows."""


def kind(mode: int) -> str:
    """What a file of ``mode`` (``st_mode``) is, in words: "a folder", "a FIFO", ..."""
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def open_regular(path) -> int:
    """A read-only descriptor of ``path``, refused (:class:`NotRegular`) unless it is a regular
    file.  O_NONBLOCK makes opening a FIFO return at once instead of waiting for a writer."""
    fd = os.open(os.fspath(path), os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise NotRegular(f"{kind(st.st_mode)}, not a regular file")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def regular_size(path) -> int:
    """The size of the regular file ``path`` (:class:`NotRegular` for anything else)."""
    fd = open_regular(path)
    try:
        return os.fstat(fd).st_size
    finally:
        os.close(fd)


def read_regular(path, max_size: int | None = None, prefix: int | None = None) -> bytes:
    """The bytes of the regular file ``path``.

    ``max_size``: refuse (:class:`TooLarge`) a larger file before reading it.  ``prefix``: read
    at most this many bytes (a buffer file longer than its declared byteLength is read only up to
    what is used)."""
    fd = open_regular(path)
    try:
        size = os.fstat(fd).st_size
        if max_size is not None and size > max_size and prefix is None:
            raise TooLarge(f"{size} bytes, more than the {max_size} allowed")
        want = size if prefix is None else min(size, prefix)
        with os.fdopen(os.dup(fd), "rb") as f:
            data = f.read(want)
        return data
    finally:
        os.close(fd)


def same_file(a, b) -> bool:
    """Whether two paths name one file (symlinks, hard links, ``./x`` and ``x`` alike)."""
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):
        return os.path.realpath(a) == os.path.realpath(b)


def inside(path, folder) -> bool:
    """Whether ``path`` is ``folder`` or lies below it, by real paths."""
    p, f = os.path.realpath(path), os.path.realpath(folder)
    try:
        return os.path.commonpath([p, f]) == f
    except ValueError:
        return False
