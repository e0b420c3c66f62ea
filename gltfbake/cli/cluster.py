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

from ..errors import ParameterError, UsageError
from ..io import critical

ALLOWED_FAILURES = 3  # workers that may die running one job before it is reported as failed
MAX_WORKERS = 1024  # local:N beyond this is a typo, not a machine (the same cap as --jobs)
CONNECT_TIMEOUT = 10.0  # seconds for a scheduler to accept and speak Dask (GLTFBAKE_SCHEDULER_TIMEOUT)
MAX_HANDSHAKE = 1 << 16  # bytes: a Dask handshake is a few hundred; a peer announcing more is not one
DASK_PORT = 8786  # a scheduler address without a port: Dask's own default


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
        if not (n.isascii() and n.isdigit()) or not 1 <= int(n) <= MAX_WORKERS:
            raise ParameterError("{scheduler} {text!r}: local:N needs a number of workers from 1 to {most}",
                                 "scheduler", text=text, most=MAX_WORKERS)
        return "local", min(int(n), max(1, jobs))
    return "address", text


def connect_timeout() -> float:
    """Seconds a scheduler has to accept and speak Dask: GLTFBAKE_SCHEDULER_TIMEOUT, else
    :data:`CONNECT_TIMEOUT`."""
    import math

    text = os.environ.get("GLTFBAKE_SCHEDULER_TIMEOUT")
    if text is None:
        return CONNECT_TIMEOUT
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0 < value <= 3600):
        raise UsageError(f"GLTFBAKE_SCHEDULER_TIMEOUT={text!r}: give seconds, more than 0 and at most 3600")
    return value


def scheduler_endpoint(address: str) -> tuple[str, int]:
    """(host, port) of a ``tcp://HOST[:PORT]`` (or ``HOST:PORT``) scheduler address; any other
    scheme (tls, ucx, inproc, ws) is a usage error: gltfbake speaks plain TCP only."""
    from distributed.comm import parse_address, parse_host_port

    def bad(why):
        return ParameterError("{scheduler} {address!r} is not a Dask scheduler address (tcp://HOST:PORT) or "
                              "local[:N]: {why}", "scheduler", address=address, why=why)

    try:
        scheme, loc = parse_address(address)
    except (ValueError, TypeError) as exc:
        raise bad(exc) from None
    if scheme != "tcp":
        raise bad(f"{scheme}:// is not supported, only tcp://")
    try:
        host, port = parse_host_port(loc, DASK_PORT)
    except (ValueError, TypeError) as exc:
        raise bad(exc) from None
    if not host or not 0 < int(port) < 65536:
        raise bad("it needs a host and a port from 1 to 65535")
    return host, int(port)


def check_scheduler(address: str, timeout: float) -> None:
    """Refuse, within ``timeout`` seconds in all, a peer that does not open as a Dask scheduler
    does: it sends its handshake (a length of at most :data:`MAX_HANDSHAKE` bytes, then frames
    that decode to the handshake's fields) as soon as it accepts.  Dask's client waits for that
    handshake with no time limit and allocates whatever length the peer announces, so a silent
    socket, an HTTP server or a peer announcing 6 GiB are refused here, before it connects.
    A refused connection is retried until the time is up (a scheduler may be starting)."""
    import socket
    import struct
    import time

    host, port = scheduler_endpoint(address)
    deadline = time.monotonic() + timeout

    def left():
        t = deadline - time.monotonic()
        if t <= 0:
            raise TimeoutError(f"it did not speak Dask within {timeout:g} s")
        return t

    def read(sock, n):
        buf = bytearray()
        while len(buf) < n:
            sock.settimeout(left())
            try:
                chunk = sock.recv(min(n - len(buf), 1 << 16))
            except TimeoutError:
                raise TimeoutError(f"it accepted but did not speak Dask within {timeout:g} s") from None
            if not chunk:
                raise ConnectionError("it closed the connection before its Dask handshake")
            buf += chunk
        return bytes(buf)

    wait = 0.05
    while True:
        try:
            sock = socket.create_connection((host, port), timeout=left())
            break
        except ConnectionRefusedError as exc:
            if deadline - time.monotonic() <= wait:
                raise ConnectionRefusedError(f"{exc.strerror} for {timeout:g} s") from None
            time.sleep(wait)  # until the deadline: a scheduler may still be starting
            wait = min(1.0, wait * 2)
        except TimeoutError:
            raise TimeoutError(f"nothing accepted the connection within {timeout:g} s") from None
    with sock:
        (length,) = struct.unpack("Q", read(sock, 8))  # Dask's framing: the length in native order
        if length > MAX_HANDSHAKE:
            raise ValueError(f"it announced a first message of {length} bytes, not a Dask handshake")
        _check_handshake(read(sock, length))


def _check_handshake(payload: bytes) -> None:
    from distributed.protocol import loads
    from distributed.protocol.utils import unpack_frames

    try:
        msg = loads(unpack_frames(payload), deserialize=False)
    except Exception as exc:  # noqa: BLE001 - whatever a garbled message makes the decoder raise
        raise ValueError(f"its first message is not a Dask handshake ({type(exc).__name__})") from None
    if not (isinstance(msg, dict) and "compression" in msg and "pickle-protocol" in msg):
        raise ValueError("its first message is not a Dask handshake")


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
        self.cluster, self._config = None, None
        import dask

        # one job per worker process at a time, as --jobs runs them; a worker killed once more
        # than ALLOWED_FAILURES times per job makes the job fail instead of looping
        timeout = connect_timeout()
        # in force while the cluster is, then put back (a batch run inside a host process)
        self._config = dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES - 1,
                                        "distributed.comm.timeouts.connect": f"{timeout}s"})
        try:
            if kind == "local":
                # not cut short by a signal: a half-started cluster's processes cannot be found to
                # stop, and they print tracebacks as they die; once it runs, they can be killed
                with critical.section():
                    self.cluster = self._local(distributed, value)
                    self.client = distributed.Client(self.cluster)
            else:
                check_scheduler(value, timeout)
                self.client = distributed.Client(value, timeout=f"{timeout}s")
        except (OSError, TimeoutError) as exc:
            self.close()
            raise ParameterError("{scheduler}: cannot reach the Dask scheduler at {value}: {exc}", "scheduler",
                                 value=value, exc=exc) from None
        except KeyboardInterrupt:  # a signal that arrived while it started
            self._stop_local_workers([])
            self.close()
            raise
        except ValueError as exc:  # a peer that is no Dask scheduler, or Dask's own parse of the address
            self.close()
            raise ParameterError("{scheduler} {value!r}: no Dask scheduler there: {exc}", "scheduler",
                                 value=value, exc=exc) from None

    @staticmethod
    def _local(distributed, workers: int):
        return distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                        dashboard_address=None, silence_logs=50,
                                        # its HTTP server (health checks) on a free port: Dask's
                                        # default, 8787, warns when another cluster has it
                                        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})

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

        from ..io.atomic import alive, remove_stale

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
        config, self._config = self._config, None
        if config is not None:
            config.__exit__(None, None, None)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
