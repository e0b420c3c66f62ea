"""Write-then-rename, so that a failed or interrupted bake never leaves a partial file behind
that Make would take for an up-to-date target."""
from __future__ import annotations

import contextlib
import os
import tempfile

from ..errors import OutputError


@contextlib.contextmanager
def atomic_file(path, mode: str = "wb"):
    """Yield a file object for a temporary name beside ``path``; rename over ``path`` on success."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
        # mkstemp creates 0600; give the result the permissions a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
        raise


@contextlib.contextmanager
def atomic_folder(folder):
    """Yield a temporary folder inside ``folder`` (created if missing); on success its files are
    moved into ``folder``, on failure it is removed with everything in it."""
    import shutil

    folder = os.fspath(folder)
    try:
        os.makedirs(folder, exist_ok=True)
        tmp = tempfile.mkdtemp(prefix=".gltfbake-", dir=folder)
    except OSError as exc:
        raise OutputError(f"cannot write into {folder}: {exc.strerror or exc}") from None
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        for name in sorted(os.listdir(tmp)):
            os.chmod(os.path.join(tmp, name), 0o666 & ~umask)
            os.replace(os.path.join(tmp, name), os.path.join(folder, name))
    except OSError as exc:
        raise OutputError(f"cannot write into {folder}: {exc.strerror or exc}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
