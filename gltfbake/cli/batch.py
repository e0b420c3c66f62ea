"""``gltfbake batch``: many inputs, one output pattern, several processes."""
from __future__ import annotations

import os
import sys
from collections.abc import Iterator

import click

from ..errors import ParameterError
from . import main, message, show_warnings
from .options import bake_kwargs, bake_options, given, named, refuse_idle, size_text


def _job(args):
    """One file, in a worker process: returns (input, output, error or None, bytes, warnings,
    report lines).  ``args``: (input, output, bake_file's options, the job's settings: strict,
    depfile, verbose, quiet, progress)."""
    import warnings

    from ..errors import GltfbakeError, GltfWarning

    input, output, kwargs, job, *in_worker = args
    if in_worker:  # a pool worker: SIGTERM cleans up this job's outputs, then ends the process quietly
        from .signals import Terminated, default_signals, install

        install()
        try:
            return _job((input, output, kwargs, job))
        except KeyboardInterrupt as exc:
            os._exit(128 + (exc.signum if isinstance(exc, Terminated) else 2))
        finally:
            default_signals()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("error" if job["strict"] else "always", GltfWarning)
        try:
            size, lines, where = _bake(input, output, kwargs, job)
            return input, where, None, size, [str(w.message) for w in caught], lines
        except (GltfbakeError, GltfWarning) as exc:
            text = message(exc)  # (every line names its job's input: "error: FILE: ...")
            text = text if text.startswith(f"{input}: ") else f"{input}: {text}"
            return input, output, text, 0, [str(w.message) for w in caught], []
        except MemoryError:
            return input, output, f"{input}: out of memory", 0, [], []
        except Exception as exc:  # noqa: BLE001 - one broken file must not stop the others
            return input, output, f"{input}: internal error ({type(exc).__name__}: {exc})", 0, [], []


def _bake(input, output, kwargs, job) -> tuple:
    """(bytes written, the lines bake would report: -v's and the compact or skinned replay's,
    what was written as bake's line names it: a USD output of every clip is a file per clip)."""
    from .pipeline import bake_file
    from .bake import detail_lines, replay_line, written
    from .progress import Progress

    bar = Progress(enabled=False if job["quiet"] else job["progress"], label=f"baking {input}")
    try:
        info = bake_file(input, output, depfile=job["depfile"], progress=bar, make_parents=True, **kwargs)
    finally:
        bar.close()
    lines = [] if job["quiet"] else detail_lines(info) if job["verbose"] else []
    compact = None if job["quiet"] else replay_line(info)
    return info.bytes, lines + ([compact] if compact else []), written(info.files, output)


def _worker_start():
    """A batch worker gets SIGTERM when its parent dies (so it never writes after the command is
    gone); Ctrl-C in the terminal goes to the parent, which stops the workers."""
    import signal

    from .signals import die_with_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # (a Ctrl-C that came as it started is dropped with it)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked as it started (see _pool)
    die_with_parent()


def _check_paths(inputs, outputs, fmt, all_animations: bool = False, depfiles=None) -> None:
    """Refuse, before any bake, two jobs writing one file, or a job writing a file another reads
    (compared by real path: links and ``./x`` versus ``x`` alike); ``depfiles``: each job's.
    Where a format writes a file per clip, each input's document is read (not its buffers) for
    its clips' names."""
    from ..io.atomic import check_distinct, check_kind
    from ..io.files import inside, same_file
    from .pipeline import PER_CLIP_FILES, planned_clips, planned_outputs

    seen: dict = {}  # real path -> (job, its input): one input given twice is two jobs too
    reads = [(os.path.realpath(i), i) for i in inputs]
    for job, (i, o, d) in enumerate(zip(inputs, outputs, depfiles or [None] * len(inputs))):
        clips = planned_clips(i) if all_animations and fmt in PER_CLIP_FILES else None
        planned = planned_outputs(o, fmt, d, clips=clips)
        check_distinct(planned)  # a depfile pattern naming the output or its companion
        for path, folder in planned:
            check_kind(path, folder)
            real = os.path.realpath(path)
            hint = "'--depfile'" if d is not None and path == os.fspath(d) else "'-o'"
            if real in seen and seen[real][0] != job:
                other = seen[real][1]
                if same_file(other, i):
                    twice = f"{i} is given twice" if other == i else f"{other} and {i} are one file given twice"
                    raise click.BadParameter(f"{twice}: two jobs would both write {path}", param_hint=hint)
                raise click.BadParameter(f"{other} and {i} would both write {path}; add {{dir}} or {{name}} "
                                         "to the pattern", param_hint=hint)
            seen[real] = (job, i)
            for r, name in reads:
                if r == real or (folder and inside(r, real)):
                    raise click.BadParameter(f"the output {path} of {i} would overwrite the input {name}",
                                             param_hint=hint)


NAME_MAX, PATH_MAX = 255, 4096  # bytes of a file name and of a path (Linux's limits; most filesystems')
WIDTH_MAX = 9999  # a field's width or precision: more is no file name


def output_for(pattern: str, input: str) -> str:
    """The output of ``input`` by ``pattern``: a field's format spec is checked before it is
    formatted (a width of 10^9 would be a 1 GB string first), the name after (each part at most
    NAME_MAX bytes, the whole at most PATH_MAX)."""
    import re
    import string

    def bad(why):
        return click.BadParameter(f"bad pattern {pattern!r}: {why}", param_hint="'-o'")

    try:
        fields = list(string.Formatter().parse(pattern))
    except ValueError as exc:
        raise bad(f"use {{stem}}, {{name}} or {{dir}} ({exc})") from None
    for _, field, spec, conversion in fields:
        if field is not None and (field not in ("stem", "name", "dir") or conversion):
            # ({stem.upper} names a method's address, {stem!r} quotes: no name a Makefile can expect)
            raise bad(f"{{{field}{'!' + conversion if conversion else ''}}} is not a field: use {{stem}}, {{name}} "
                      "or {dir}, with a format spec if you like ({stem:>8})")
        if field is not None and ("{" in (spec or "") or any(int(n) > WIDTH_MAX for n in re.findall("[0-9]+", spec or ""))):
            raise bad(f"the format spec {spec!r} of {{{field}}} is not a width of at most {WIDTH_MAX}")
    stem = os.path.splitext(os.path.basename(input))[0]
    try:
        out = pattern.format(stem=stem, name=os.path.basename(input), dir=os.path.dirname(input) or ".")
    except (KeyError, IndexError, ValueError, AttributeError, TypeError) as exc:
        raise bad(f"use {{stem}}, {{name}} or {{dir}} ({exc})") from None
    longest = max((len(os.fsencode(part)) for part in out.split(os.sep)), default=0)
    if longest > NAME_MAX or len(os.fsencode(out)) > PATH_MAX:
        raise bad(f"for {input} it names {f'a file of {longest}' if longest > NAME_MAX else f'a path of {len(os.fsencode(out))}'} "
                  f"bytes (at most {NAME_MAX} a name, {PATH_MAX} a path)")
    return out


@main.command()
@click.argument("inputs", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("-o", "--output", "pattern", required=True, callback=named,
              help="Output pattern with {stem}, {name} or {dir} of each input, e.g. 'out/{stem}.npz'.")
@click.option("-j", "--jobs", type=click.IntRange(1, 1024), default=1,
              help="Files baked at once (processes; never more than there are files).")
@click.option("--scheduler", default=None, metavar="ADDRESS|local[:N]",
              help="Run the jobs on a Dask cluster: a scheduler's address (tcp://host:8786), or local[:N] for a "
                   "local cluster of N worker processes.  Inputs and outputs must be on a filesystem every worker "
                   "sees.  Needs gltfbake[dask].  [default: --jobs, no Dask]")
@bake_options
@click.option("--depfile", "depfile_pattern", default=None, metavar="PATTERN", callback=named,
              help="Also write a Make dependency file per job, named by a pattern like -o's (e.g. 'deps/{stem}.d'): "
                   "its output depends on every file its bake read.")
@click.option("--progress/--no-progress", default=None,
              help="With --jobs 1, a progress line on stderr for each job's frames.  "
                   "[default: on a terminal, for bakes over a second]")
@click.option("-v", "--verbose", is_flag=True, help="Say what was baked, per job and primitive, on stderr.")
@click.option("-q", "--quiet", is_flag=True, help="Print only the failures.")
def batch(inputs, pattern, jobs, scheduler, depfile_pattern, progress, verbose, quiet, **options):
    """Bake every INPUT to the file named by the output pattern, each independently: a file
    that fails is reported and the others go on; the exit status is 1 if any failed.

    \b
    Examples:
      gltfbake batch assets/*.glb -o 'baked/{stem}.npz' --jobs 2
      gltfbake batch rigs/*.gltf -o 'replay/{stem}.glb' --fps 24
      gltfbake batch lib/*.glb -o '/shared/out/{stem}.npz' --scheduler tcp://farm:8786
      gltfbake batch lib/*.glb -o 'out/{stem}.npz' --scheduler local:4
      gltfbake batch rigs/*.glb -o 'out/{stem}.glb' --depfile 'deps/{stem}.d'
    """
    show_warnings(quiet, options["strict"])
    kwargs = bake_kwargs(options)
    outputs = [output_for(pattern, i) for i in inputs]
    try:
        depfiles = [output_for(depfile_pattern, i) for i in inputs] if depfile_pattern else [None] * len(inputs)
    except click.BadParameter as exc:
        exc.param_hint = "'--depfile'"
        raise
    from ..formats import infer_format

    ctx = click.get_current_context()
    refuse_idle(ctx, [infer_format(o, kwargs["write"].format) for o in outputs], kwargs)
    if progress and "progress" in given(ctx) and (jobs > 1 or scheduler):
        raise ParameterError("{progress} shows one job's frames at a time: with {jobs} above 1 or {scheduler}, "
                             "the line each job prints as it ends is the progress", "progress")
    fmt = infer_format(outputs[0], kwargs["write"].format)
    _check_paths(inputs, outputs, fmt, kwargs["write"].all_animations, depfiles)
    absolute = os.path.abspath if scheduler else (lambda p: p)
    tasks = [(absolute(i), absolute(o), kwargs,
              dict(strict=options["strict"], depfile=d and absolute(d), verbose=verbose, quiet=quiet,
                   progress=progress if jobs == 1 and not scheduler else False))
             for i, o, d in zip(inputs, outputs, depfiles)]
    from ..io.atomic import shared_parents

    # made once, so no job's rollback removes a folder another writes into
    with shared_parents(outputs + [d for d in depfiles if d]):
        _run(tasks, jobs, scheduler, quiet)


def _run(tasks, jobs, scheduler, quiet) -> None:
    if scheduler is not None:
        if jobs != 1:
            raise click.UsageError("--jobs and --scheduler are two ways to run jobs: give one")
        from .cluster import Cluster

        with Cluster(scheduler, len(tasks)) as cluster:
            _report(map(_as_given, cluster.run(_job, tasks, _lost)), quiet, len(tasks), where=True)
        return
    pool = None
    results: Iterator[tuple]
    try:
        if jobs == 1:
            results = map(_job, tasks)
        else:
            from ..io import critical

            tasks = [t + (True,) for t in tasks]
            with critical.section():  # a signal as the workers start lands once the pool is here to stop
                pool = _pool(min(jobs, len(tasks)))
            results = pool.imap(_job, tasks)
        _report(((r, None) for r in results), quiet, len(tasks))
    finally:
        if pool is not None:
            _stop(pool)


STOP_GRACE = 5.0  # seconds a stopped worker has to clean up before it is killed


def _pool(workers: int):
    """The worker processes, started with SIGINT blocked (a signal mask outlives exec, where a
    handler does not): a Ctrl-C to the terminal's process group never reaches a worker, not even
    while its interpreter starts (where it would print a fatal error); the parent stops them.
    "spawn": workers start clean (no inherited BLAS thread pools); results come back in order.
    multiprocessing.Pool, for its terminate(): an interrupted batch stops its workers at once."""
    import multiprocessing
    import signal

    mask = getattr(signal, "pthread_sigmask", None)  # (not on Windows)
    if mask:  # started first: starting it unblocks SIGINT (multiprocessing.resource_tracker masks it its own way)
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()
    before = mask(signal.SIG_BLOCK, {signal.SIGINT}) if mask else None
    try:
        return multiprocessing.get_context("spawn").Pool(workers, initializer=_worker_start)
    finally:
        if mask:
            mask(signal.SIG_SETMASK, before)


def _stop(pool) -> None:
    """The pool's terminate(): SIGTERM to each worker (one still baking removes its temporaries
    and ends; an idle one just ends), then a wait for them all.  A worker still there STOP_GRACE
    seconds later is killed, so that the command always ends: one that missed its signal would
    otherwise wait for its next job forever, and the parent for it."""
    import multiprocessing
    import threading

    workers = multiprocessing.active_children()  # (the pool's: the only processes a batch starts)
    stopped = threading.Event()

    def kill_stragglers():
        if not stopped.wait(STOP_GRACE):
            for p in workers:
                p.kill()

    watchdog = threading.Thread(target=kill_stragglers, daemon=True)
    watchdog.start()
    try:
        pool.terminate()
        pool.join()
    finally:
        stopped.set()
        watchdog.join()


def _lost(task, reason):
    """The result of a job the cluster could not finish."""
    input, output = task[0], task[1]
    return input, output, f"{input}: {reason}", 0, [], []


def _as_given(result):
    """A cluster job's result with this folder's absolute prefix taken off again: the jobs get
    absolute paths (a worker runs elsewhere), the lines name them as given, as --jobs's do."""
    (input, output, error, size, warned, lines), worker = result
    here = os.path.join(os.getcwd(), "")

    def given(text):
        return text.replace(here, "") if isinstance(text, str) else text

    return (given(input), given(output), given(error), size, [given(w) for w in warned],
            [given(line) for line in lines]), worker


def _report(results, quiet, count: int, where: bool = False):
    """Print each job's outcome as it arrives ([done/total]); ``where``: and which worker ran it."""
    failed = total = 0
    ran: dict = {}
    for (_input, output, error, size, warned, lines), worker in results:
        total += 1
        ran[worker] = ran.get(worker, 0) + 1
        for w in warned if not quiet else []:
            click.echo(f"warning: {w}", err=True)
        if error:
            failed += 1
            click.echo(f"error: {error}", err=True)
        elif not quiet:
            on = f" on {worker}" if where else ""
            click.echo(f"[{total}/{count}] wrote {output}: {size_text(size)}{on}", err=True)
            for line in lines:
                click.echo(line, err=True)
    if not quiet or failed:
        click.echo(f"{total - failed} of {total} baked" + (f", {failed} failed" if failed else ""), err=True)
    if where and not quiet:
        click.echo("ran on: " + ", ".join(f"{w} ({n} job{'s' if n > 1 else ''})" for w, n in sorted(ran.items())),
                   err=True)
    if failed:
        sys.exit(1)
