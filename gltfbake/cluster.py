"""``gltfbake batch --scheduler``: the batch's jobs on a Dask cluster (``dask.distributed``, the
``[dask]`` extra), with the semantics of ``--jobs``: each file independent, its outputs written
atomically by the worker that bakes it, a failed file reported while the rest go on.

Inputs and outputs must be on a filesystem every worker sees under the same paths, and the
workers need the same gltfbake.  A worker that dies during a job (killed, out of memory) leaves
only hidden temporaries (the transaction renames nothing until a bake has succeeded); the
scheduler gives the job to another worker, whose run to the same output removes them.  A job
whose workers died :data:`ALLOWED_FAILURES` times is reported as failed, never lost.
"""
from __future__ import annotations

import contextlib
import os

from .errors import ParameterError

ALLOWED_FAILURES = 3  # workers that may die running one job before it is reported as failed
MAX_WORKERS = 1024  # local:N beyond this is a typo, not a machine (the same cap as --jobs)
CONNECT_TIMEOUT = "10s"


def _distributed():
    try:
        import distributed
    except ImportError:
        raise ParameterError('{scheduler} needs Dask: pip install "gltfbake[dask]"', "scheduler") from None
    return distributed


def parse_scheduler(text: str, jobs: int):
    """("local", N) for ``local`` / ``local:N`` (no more workers than ``jobs``), else
    ("address", text)."""
    if text == "local" or text.startswith("local:"):
        n = text.partition(":")[2] or str(os.cpu_count() or 1)
        if not n.isdigit() or not 1 <= int(n) <= MAX_WORKERS:
            raise ParameterError("{scheduler} {text!r}: local:N needs a number of workers from 1 to {most}",
                                 "scheduler", text=text, most=MAX_WORKERS)
        return "local", min(int(n), max(1, jobs))
    return "address", text


def _run_job(job, task):
    """On a worker: the job, and where it ran."""
    import distributed

    try:
        where = distributed.get_worker().address
    except ValueError:
        where = "?"
    return job(task), where


class Cluster:
    """A Dask client (and, for ``local[:N]``, the local cluster it started), closed on exit."""

    def __init__(self, scheduler: str, jobs: int):
        distributed = _distributed()
        kind, value = parse_scheduler(scheduler, jobs)
        self.cluster = None
        import dask

        # one job per worker process at a time, as --jobs runs them; a worker killed once more
        # than ALLOWED_FAILURES times per job makes the job fail instead of looping
        dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES - 1,
                         "distributed.comm.timeouts.connect": CONNECT_TIMEOUT})
        try:
            if kind == "local":
                self.cluster = distributed.LocalCluster(n_workers=value, threads_per_worker=1, processes=True,
                                                        host="127.0.0.1", dashboard_address=None,
                                                        silence_logs=50)
                self.client = distributed.Client(self.cluster)
            else:
                self.client = distributed.Client(value, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as exc:
            self.close()
            raise ParameterError("{scheduler}: cannot reach the Dask scheduler at {value}: {exc}", "scheduler",
                                 value=value, exc=exc) from None
        except ValueError as exc:  # Dask's own parse of the address
            self.close()
            raise ParameterError("{scheduler} {value!r} is not a Dask scheduler address (tcp://HOST:PORT) or "
                                 "local[:N]: {exc}", "scheduler", value=value, exc=exc) from None

    def run(self, job, tasks, lost):
        """Yield ``(job(task), worker address)`` for every task as it finishes; a task whose
        workers kept dying yields ``lost(task, reason)`` (an error result) instead."""
        import distributed

        futures = {self.client.submit(_run_job, job, t, pure=False, key=f"gltfbake-{i}-{os.getpid()}"): t
                   for i, t in enumerate(tasks)}
        try:
            for fut in distributed.as_completed(futures):
                try:
                    yield fut.result()
                except distributed.KilledWorker:
                    yield lost(futures[fut], f"its worker died {ALLOWED_FAILURES} times while baking it"), "-"
                except Exception as exc:  # noqa: BLE001 - the job itself never raises: this is Dask's
                    yield lost(futures[fut], f"the cluster could not run it ({type(exc).__name__}: {exc})"), "-"
        except KeyboardInterrupt:  # Ctrl-C, SIGTERM, SIGHUP
            self._stop_local_workers([t[1] for t in tasks])
            raise
        finally:
            for fut in futures:
                fut.cancel()

    def _stop_local_workers(self, outputs) -> None:
        """An interrupted batch on a local cluster: its worker processes are killed (a running
        task cannot be stopped any other way, and none may write after the command is gone),
        then the temporaries of their unfinished jobs removed.  On an external cluster the
        queued jobs are cancelled; a job already running there finishes (Dask cannot stop it)."""
        import signal
        import time

        from .writers.atomic import alive, remove_stale

        if self.cluster is None:
            return
        pids = []
        for nanny in list(self.cluster.workers.values()):
            proc = getattr(getattr(nanny, "process", None), "process", None)  # the worker process
            if proc is not None and proc.pid:
                pids.append(proc.pid)
                with contextlib.suppress(ProcessLookupError):
                    os.kill(proc.pid, signal.SIGKILL)
        deadline = time.monotonic() + 5  # SIGKILL is delivered, not waited for: their temporaries
        while any(alive(p) for p in pids) and time.monotonic() < deadline:  # are stale once they are gone
            time.sleep(0.02)
        for out in outputs:
            remove_stale(out)

    def close(self):
        for thing in (getattr(self, "client", None), self.cluster):
            if thing is not None:
                try:
                    thing.close()
                except Exception:  # noqa: BLE001 - closing after an error must not hide it
                    pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
