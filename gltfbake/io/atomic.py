"""Outputs that appear whole, together, or not at all.

Every file or folder a bake writes goes to a hidden temporary name beside its final path first;
only when the whole bake has succeeded are they renamed into place, one after another (a
``.gltf`` with its ``.bin``, an output with its depfile).  A failure, an exception or a
termination signal (see :mod:`gltfbake.cli.signals`) removes the temporaries, so nothing that
Make would take for up to date is left behind and an existing output stays untouched.

- A folder output (OBJ, PC2, MDD) is replaced as a whole: the new folder is renamed over the old
  one, so it holds exactly one bake.  To make that safe, an existing folder is replaced only if it
  is empty or holds the ``.gltfbake`` marker that every folder output carries.
- Nothing is written over a file the bake reads: :class:`Outputs` is given the input's files
  (the asset, its buffers and images) and refuses an output that is one of them (compared with
  ``os.path.samefile``: symlinks, hard links and ``./x`` versus ``x`` alike), or a folder output
  that contains one.
- One bake writes each path once: a second output at a path (a depfile named like the output or
  a companion) or inside a folder output is refused (:func:`check_distinct`, and again as the
  temporaries are made).
- Nothing is written over an existing path that is neither a regular file nor a folder (a
  device such as ``/dev/null``, a FIFO): :func:`check_kind` refuses it, untouched.
- Temporary names are short (``.gltfbake-<hash of the name>-<pid>-<random>.tmp``), so any legal
  output name works, and carry the writer's process id: a run killed outright (SIGKILL) leaves
  at most such a hidden file, which the next run to the same output removes.

Outside a :func:`transaction`, :func:`atomic_file` and :func:`atomic_folder` each commit on
their own (library use); inside one, they commit when the transaction does.
"""
from __future__ import annotations

import contextlib
import contextvars
import hashlib
import json
import os
import shutil
import stat
import tempfile

from ..errors import OutputError, UsageError
from . import critical
from .files import inside, kind, same_file

MARKER = ".gltfbake"  # in every folder output: it may be replaced by the next bake
_PREFIX = ".gltfbake-"


def _tag(path: str) -> str:
    return hashlib.sha1(os.path.basename(os.path.abspath(path)).encode("utf-8", "surrogatepass")).hexdigest()[:12]


def alive(pid: int) -> bool:
    """Whether process ``pid`` still runs; a zombie (killed, not yet reaped: an init that reaps
    late, a parent killed with it) is gone."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[-1].split()[0] != b"Z"
    except (OSError, IndexError):
        return True


def remove_stale(path: str) -> None:
    """Remove temporaries that a killed run to ``path`` left beside it (their process is gone)."""
    folder = os.path.dirname(os.path.abspath(path))
    head = f"{_PREFIX}{_tag(path)}-"
    try:
        names = [n for n in os.listdir(folder) if n.startswith(head)]
    except OSError:
        return
    for n in names:
        pid = n[len(head):].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not alive(int(pid)):
            full = os.path.join(folder, n)
            if os.path.isdir(full) and not os.path.islink(full):
                shutil.rmtree(full, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    os.unlink(full)


def make_parents(path) -> list:
    """Create the missing folders above ``path``; returns those this call made, outermost first
    (named as ``path`` names them: relative stays relative, so an error names what was given)."""
    parent = os.path.dirname(os.path.normpath(os.fspath(path)))
    missing = []
    while parent and not os.path.exists(parent):
        missing.append(parent)
        parent = os.path.dirname(parent)
    if parent and not os.path.isdir(parent):  # a file where a folder must be: no output fits under it
        raise OutputError(f"cannot write {parent}: Not a directory")
    made = []
    for p in reversed(missing):
        try:
            os.mkdir(p)
        except FileExistsError:  # another process made it first: it is theirs too
            continue
        except OSError as exc:
            raise _oserror(p, exc) from None
        made.append(p)
    return made


@contextlib.contextmanager
def shared_parents(paths):
    """The folders above every path in ``paths``, made once for a group of jobs that run side by
    side (a batch): a job that fails then removes only its own temporaries, never a folder
    another job is writing into.  Those this block made and that are still empty at its end
    (every job writing there failed) are removed then, when no job is running."""
    made: list = []
    try:
        for p in paths:
            made.extend(make_parents(p))
        yield
    finally:
        for p in reversed(made):
            with contextlib.suppress(OSError):
                os.rmdir(p)  # only if empty


def refuse_protected(path, protect, folder: bool = False) -> None:
    """Refuse (:class:`UsageError`) writing ``path`` when it is one of ``protect`` (the files a
    bake reads: compared with ``os.path.samefile``, so links and ``./x`` versus ``x`` alike) or,
    a folder output, contains one: the one check every writer, command and the pytest plugin
    apply before anything is written."""
    path = os.fspath(path)
    for p in protect:
        if same_file(path, p) or (folder and inside(p, path)):
            what = "is" if same_file(path, p) else "contains"
            raise UsageError(f"refusing to write {path}: it {what} {p}, which this bake reads "
                             "(gltfbake never overwrites its input)")


def check_kind(path, folder: bool = False) -> None:
    """Refuse (:class:`UsageError`) an existing ``path`` that is neither a regular file nor a
    folder (a device such as ``/dev/null``, a FIFO, a socket, or a link to one): renaming a new
    file over it would replace the node itself.  Links are followed; a dangling one is replaced."""
    try:
        mode = os.stat(os.fspath(path)).st_mode
    except (OSError, ValueError):
        return
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise UsageError(f"refusing to write {os.fspath(path)}: it is {kind(mode)}, not a regular file"
                         f"{' or a folder' if folder else ''} (an existing output is replaced, never written into)")


def _overlap(path: str, folder: bool, other: str, other_folder: bool) -> str | None:
    """How ``path`` meets ``other`` (two outputs, either a folder): "twice" (the same name), "is",
    "is inside", "contains" or None, by real paths."""
    real, them = os.path.realpath(path), os.path.realpath(other)
    if real == them:
        return "is" if path != other else "twice"
    if other_folder and inside(real, them):
        return "is inside"
    if folder and inside(them, real):
        return "contains"
    return None


def _twice(path: str, how: str, other: str) -> UsageError:
    if how == "twice":
        return UsageError(f"refusing to write {path} twice in one bake (an output, a companion or the depfile "
                          "named alike)")
    return UsageError(f"refusing to write {path}: it {how} {other}, which this bake also writes")


def check_distinct(planned) -> None:
    """Refuse (:class:`UsageError`) two of one bake's outputs ``planned`` ((path, is a folder),
    in the order they are named: the output, its companions, the depfile) that are one file, or a
    file inside a folder output: the later would silently replace the earlier."""
    planned = [(os.fspath(p), f) for p, f in planned]
    for n, (path, folder) in enumerate(planned):
        for other, other_folder in planned[:n]:
            how = _overlap(path, folder, other, other_folder)
            if how:
                raise _twice(path, how, other)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _oserror(path, exc: OSError) -> OutputError:
    return OutputError(f"cannot write {os.fspath(path)}: {exc.strerror or exc}")


class Outputs:
    """The files and folders of one bake, written under temporary names and committed together.

    ``protect``: paths that must never be written over (the files the bake reads)."""

    def __init__(self, protect=()):
        self.protect = [os.fspath(p) for p in protect]
        self.pending: list = []  # (temporary, final path, is a folder)
        self.created: list = []  # parent folders made for the outputs (removed again on failure)

    def claim(self, path, folder: bool = False) -> str:
        """Check that ``path`` may be written (refusing with a one-line error otherwise) and
        clear stale temporaries of earlier, killed runs."""
        path = os.fspath(path)
        if path == "-":
            raise UsageError("-o -: gltfbake writes files, not standard output; name an output file")
        refuse_protected(path, self.protect, folder)
        check_kind(path, folder)
        if os.path.isdir(path) and not os.path.islink(path):
            if not folder:
                raise OutputError(f"cannot write {path}: it is a folder")
            try:
                names = os.listdir(path)
            except OSError as exc:
                raise _oserror(path, exc) from None
            if names and MARKER not in names:
                raise OutputError(f"cannot write {path}: the folder exists and is not a gltfbake output (no {MARKER} "
                                  "marker); remove it or choose another folder")
        elif folder and os.path.lexists(path):
            raise OutputError(f"cannot write {path}: it exists and is not a folder")
        remove_stale(path)
        return path

    def make_parents(self, path) -> None:
        """Create the missing folders above ``path``; a failed bake removes them again."""
        self.created.extend(make_parents(path))

    def _distinct(self, path: str, folder: bool = False) -> None:
        """Refuse a second output of this transaction at ``path`` (or inside, or around, a folder
        output of it): committing both would keep only the later (a depfile named like a USD
        output's copied texture)."""
        for _, final, is_folder in self.pending:
            how = _overlap(path, folder, final, is_folder)
            if how:
                raise _twice(path, how, final)

    def _pending_file(self, path: str, suffix: str) -> tuple[int, str]:
        """A new temporary file beside ``path`` (pid-stamped, so a later run can tell a killed
        run's leftovers), registered to be renamed over ``path`` at :meth:`commit`."""
        self._distinct(path)
        with critical.section():  # created and recorded together: an interrupt finds it to remove
            try:
                fd, tmp = tempfile.mkstemp(prefix=f"{_PREFIX}{_tag(path)}-{os.getpid()}-", suffix=suffix,
                                           dir=os.path.dirname(os.path.abspath(path)))
            except OSError as exc:
                raise _oserror(path, exc) from None
            self.pending.append((tmp, path, False))
        return fd, tmp

    def _temp_name(self, path: str, suffix: str) -> str:
        folder = os.path.dirname(os.path.abspath(path))
        return tempfile.mktemp(prefix=f"{_PREFIX}{_tag(path)}-{os.getpid()}-", suffix=suffix, dir=folder)

    @contextlib.contextmanager
    def file(self, path, mode: str = "wb"):
        """A file object for a temporary beside ``path``, renamed over it at :meth:`commit`."""
        path = self.claim(path)
        fd, tmp = self._pending_file(path, ".tmp")
        try:
            text = {} if "b" in mode else {"encoding": "utf-8", "newline": "\n"}
            with os.fdopen(fd, mode, **text) as f:  # type: ignore[call-overload]
                yield f
                f.flush()
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; the result gets what open() would give
        except OSError as exc:
            raise _oserror(path, exc) from None

    @contextlib.contextmanager
    def path(self, path):
        """A temporary path beside ``path`` ending in the same extension (for libraries that pick
        a format by it and write the file themselves), renamed over ``path`` at :meth:`commit`."""
        path = self.claim(path)
        fd, tmp = self._pending_file(path, os.path.splitext(path)[1])
        os.close(fd)
        try:
            yield tmp
            os.chmod(tmp, 0o666 & ~_umask())
        except OSError as exc:
            raise _oserror(path, exc) from None

    @contextlib.contextmanager
    def folder(self, path):
        """A temporary folder beside ``path`` (with the marker in it), renamed over ``path`` as a
        whole at :meth:`commit`; yields the temporary folder's path."""
        path = self.claim(path, folder=True)
        self._distinct(path, folder=True)
        self.make_parents(path)
        with critical.section():
            try:
                tmp = tempfile.mkdtemp(prefix=f"{_PREFIX}{_tag(path)}-{os.getpid()}-", suffix=".tmp",
                                       dir=os.path.dirname(os.path.abspath(path)))
            except OSError as exc:
                raise _oserror(path, exc) from None
            self.pending.append((tmp, path, True))
        try:
            os.chmod(tmp, 0o777 & ~_umask())
            with open(os.path.join(tmp, MARKER), "w", encoding="utf-8", newline="\n") as fh:
                fh.write(json.dumps({"generator": "gltfbake", "note": "a gltfbake output folder: the next bake "
                                     "to it replaces it whole"}) + "\n")
            yield tmp
        except OSError as exc:
            raise _oserror(path, exc) from None

    def commit(self) -> None:
        """Rename every temporary into place (a folder output replaces the old folder whole).
        The renames are one critical section: a termination signal lands after the last (the
        outputs are all new, never some new beside others old); the old folders are removed
        after it (hidden temporaries the next run removes, should a signal cut that short)."""
        replaced: list[str] = []
        try:
            with critical.section():
                while self.pending:
                    tmp, final, is_folder = self.pending[0]
                    if is_folder and os.path.isdir(final) and not os.path.islink(final):
                        old = self._temp_name(final, ".old")
                        os.rename(final, old)
                        try:
                            os.rename(tmp, final)
                        except OSError:
                            os.rename(old, final)  # the old output back in its place
                            raise
                        replaced.append(old)
                    else:
                        os.replace(tmp, final)
                    self.pending.pop(0)
            self.created = []
        except OSError as exc:
            raise _oserror(self.pending[0][1], exc) from None
        finally:
            for old in replaced:
                shutil.rmtree(old, ignore_errors=True)

    def abort(self) -> None:
        """Remove every temporary and the folders made for them; existing outputs stay as they were."""
        for tmp, _, is_folder in self.pending:
            if is_folder:
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
        self.pending = []
        for p in reversed(self.created):
            with contextlib.suppress(OSError):
                os.rmdir(p)
        self.created = []


_current: contextvars.ContextVar = contextvars.ContextVar("gltfbake_outputs", default=None)


@contextlib.contextmanager
def transaction(protect=()):
    """Everything :func:`atomic_file` and :func:`atomic_folder` write inside this block is
    committed together at its end, or removed if it raises (also on KeyboardInterrupt and the
    termination signals the command line turns into exceptions)."""
    outputs = Outputs(protect)
    token = _current.set(outputs)
    try:
        yield outputs
        outputs.commit()
    except BaseException:
        outputs.abort()
        raise
    finally:
        _current.reset(token)


@contextlib.contextmanager
def protecting(paths):
    """Inside this block, nothing is written over ``paths`` (the files a bake reads): they are
    added to the enclosing :func:`transaction`'s protected files, or to one of this block's own
    (committed at its end) outside one.  Yields the transaction's :class:`Outputs`."""
    with _within() as outputs:
        outputs.protect.extend(p for p in map(os.fspath, paths) if p not in outputs.protect)
        yield outputs


def pending_path(path) -> str:
    """Where ``path``'s new content is now: its temporary while the transaction is open."""
    current = _current.get()
    path = os.fspath(path)
    if current is not None:
        for tmp, final, _ in current.pending:
            if final == path:
                return tmp
    return path


@contextlib.contextmanager
def _within():
    current = _current.get()
    if current is not None:
        yield current
    else:
        with transaction() as outputs:
            yield outputs


@contextlib.contextmanager
def atomic_file(path, mode: str = "wb"):
    """Yield a file object for a temporary name beside ``path``; it replaces ``path`` when the
    enclosing :func:`transaction` (or, outside one, this block) succeeds."""
    with _within() as outputs, outputs.file(path, mode) as f:
        yield f


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path (same extension) that replaces ``path`` when the transaction succeeds."""
    with _within() as outputs, outputs.path(path) as tmp:
        yield tmp


@contextlib.contextmanager
def atomic_folder(folder):
    """Yield a temporary folder that replaces ``folder`` as a whole on success."""
    with _within() as outputs, outputs.folder(folder) as tmp:
        yield tmp
