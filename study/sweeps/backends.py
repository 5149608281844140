"""Where a sweep's participants run: Dask distributed, or the local process pool without it.

Every backend runs ``study.pilot.run_participant`` (one simulated participant's whole session, writing only
to its own cell's database) and hands back a ``concurrent.futures.Future``, so ``study.pilot.run_participants``
drives either exactly as it drives the pilot's pool; ``call`` runs any other function there (a finished
cell's analysis, so analyses spread over the workers and overlap the cells still running).

* ``DaskBackend``: a ``distributed.Client`` on a ``LocalCluster`` (one worker process per core,
  ``threads_per_worker=1``: PyBullet and the session are single-threaded), or on an existing scheduler
  (``--scheduler tcp://host:8786``, e.g. a dask-jobqueue SLURM cluster's, docs/scaling.md). SQLite's WAL lets
  several processes write one database only when they share a host, so on a cluster of several hosts each
  cell's participants are kept on one host (Dask's ``workers=`` restriction by host name), cells spread over
  the hosts; a cell whose host leaves the cluster moves to another.
* ``ProcessPoolBackend``: ``study.pilot.worker_pool``, the pilot's own pool, when Dask is not installed (or
  ``--local-pool``).
"""

from __future__ import annotations

import logging
import math
import os
import re
import socket
import struct
import time
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable
from concurrent.futures import Executor, Future
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

from study.errors import UserError
from study.pilot import ParticipantJob, redirect_output, run_participant, worker_pool

if TYPE_CHECKING:  # checked against Dask's real class (make's install includes [scale]); at run time it may be absent
    from distributed.diagnostics.plugin import WorkerPlugin
else:
    try:  # the [scale] extra; without it only the process pool is there
        from distributed.diagnostics.plugin import WorkerPlugin
    except ImportError:  # pragma: no cover - exercised where Dask is not installed
        WorkerPlugin = object

SCALE_EXTRA = "pip install -e '.[scale]'"
INFO_REFRESH_S = 2.0
CONNECT_TIMEOUT_S = 20.0
# A Dask scheduler sends its handshake as soon as a client connects: silence this long is something else.
PROBE_TIMEOUT_S = 5.0
# The first 8 bytes of a Dask message are its length; a handshake is a few hundred bytes.
MAX_HANDSHAKE_BYTES = 1 << 26
_SCHEME = re.compile(r"(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*)://(?P<rest>.*)")
_ENDPOINT = re.compile(r"(?P<host>\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+):(?P<port>\d{1,5})")
_EXAMPLE = "tcp://HOST:PORT, such as tcp://10.0.0.5:8786"


def scheduler_endpoint(address: str) -> tuple[str, str, int]:
    """(scheme, host, port) of a Dask scheduler's address ``[tcp|tls://]HOST:PORT``; UserError for anything
    else (``inproc://`` names a scheduler inside another Python process, which a sweep cannot reach)."""
    text = address.strip()
    scheme, rest = "tcp", text
    if (prefixed := _SCHEME.fullmatch(text)) is not None:
        scheme, rest = prefixed.group("scheme").lower(), prefixed.group("rest")
    if scheme not in ("tcp", "tls"):
        raise UserError(f"--scheduler {address!r}: {scheme}:// is not a scheduler a sweep can reach; expected a "
                        f"running Dask scheduler's address {_EXAMPLE}")
    match = _ENDPOINT.fullmatch(rest)
    if match is None or not 1 <= int(match.group("port")) <= 65535:
        raise UserError(f"--scheduler {address!r}: not an address; expected a running Dask scheduler's address "
                        f"{_EXAMPLE}")
    return scheme, match.group("host").strip("[]"), int(match.group("port"))


def probe_scheduler(address: str, timeout_s: float | None = None) -> None:
    """Check within ``timeout_s`` (default ``PROBE_TIMEOUT_S``) that a Dask scheduler answers at ``address``,
    before anything is written: it must accept a connection and start with a Dask handshake (plain TCP only:
    a tls:// scheduler is only connected to). UserError naming what answered instead: nothing, a server that
    says nothing (a web server, the dashboard's port), or one that speaks another protocol."""
    scheme, host, port = scheduler_endpoint(address)
    wait = PROBE_TIMEOUT_S if timeout_s is None else timeout_s
    try:
        sock = socket.create_connection((host, port), timeout=wait)
    except OSError as exc:
        raise UserError(f"--scheduler {address}: cannot connect ({exc.strerror or exc}); expected a running Dask "
                        f"scheduler's address {_EXAMPLE}") from None
    with sock:
        if scheme != "tcp":
            return
        head = b""
        try:
            while len(head) < 8:
                chunk = sock.recv(8 - len(head))
                if not chunk:
                    break
                head += chunk
        except TimeoutError:
            raise UserError(f"--scheduler {address}: a server answers there but sends no Dask handshake within "
                            f"{wait:g} s (a web server, or the dashboard's port?); expected the scheduler's own "
                            f"port, {_EXAMPLE}") from None
        except OSError as exc:
            raise UserError(f"--scheduler {address}: the connection failed ({exc.strerror or exc})") from None
    if len(head) < 8:
        raise UserError(f"--scheduler {address}: the server closed the connection without a Dask handshake; "
                        f"expected a running Dask scheduler's address {_EXAMPLE}")
    if struct.unpack("<Q", head)[0] > MAX_HANDSHAKE_BYTES:
        raise UserError(f"--scheduler {address}: the server there speaks another protocol (it sent {head!r}), not "
                        f"Dask's; expected a running Dask scheduler's address {_EXAMPLE}")


class Backend(ABC):
    """Runs participant jobs. ``description``: one line for the console. ``dashboard``: the Dask dashboard's
    address, or None."""

    description: str = ""
    dashboard: str | None = None

    @abstractmethod
    def submit(self, job: ParticipantJob) -> Future[Any]:
        """Start ``run_participant(job.db_path, job.code, job.seed)``; a future of its result."""

    @abstractmethod
    def call(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        """Run ``fn(*args)`` on any worker (a cell's analysis); a future of its result."""

    @abstractmethod
    def capacity(self) -> int:
        """How many jobs can run at once now (worker processes, or a cluster's worker threads)."""

    @abstractmethod
    def close(self) -> None:
        """Stop what this backend started (a local cluster or pool); an existing scheduler is left running."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


class ProcessPoolBackend(Backend):
    """The pilot's process pool: ``workers`` spawned processes on this machine, output to ``log_path``."""

    def __init__(self, workers: int, log_path: Path) -> None:
        self.workers = workers
        self.pool = worker_pool(workers, log_path)
        self.description = f"local process pool, {workers} worker process(es)"

    def submit(self, job: ParticipantJob) -> Future[Any]:
        return self.pool.submit(run_participant, job.db_path, job.code, job.seed)

    def call(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        return self.pool.submit(fn, *args)

    def capacity(self) -> int:
        return self.workers

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class QuietWorker(WorkerPlugin):
    """A Dask worker plugin: the worker process's own output (PyBullet and EGL print from C) goes to a log
    file, so the console's progress bar stays readable (used on the local cluster only). Dask's nanny, not
    ``study.signals.end_with_parent``, ends these workers with the cluster."""

    def __init__(self, log_path: str) -> None:
        self.log_path = log_path

    def setup(self, worker: Any) -> None:
        redirect_output(self.log_path)


class DaskBackend(Backend):
    """Participants as tasks on a Dask ``client``; ``cluster``: the LocalCluster this backend started (closed
    with it), or None for an existing scheduler."""

    def __init__(self, client: Any, cluster: Any = None) -> None:
        self.client, self.cluster = client, cluster
        self._executors: dict[str | None, Executor] = {}
        self._cell_host: dict[str, str] = {}
        self._info: tuple[float, dict[str, Any]] = (-math.inf, {})
        self.dashboard = client.dashboard_link
        where = "local cluster" if cluster is not None else f"scheduler {client.scheduler.address}"
        self.description = f"Dask distributed, {where}, {len(self._workers())} worker(s)"

    def _workers(self) -> dict[str, Any]:
        now = time.monotonic()
        if now - self._info[0] > INFO_REFRESH_S:
            self._info = (now, dict(self.client.scheduler_info().get("workers", {})))
        return self._info[1]

    def _executor(self, host: str | None) -> Executor:
        if host not in self._executors:
            if host is None:
                self._executors[host] = self.client.get_executor(pure=False)
            else:
                # Loose: a task waits for its host's workers while that host has any, and runs elsewhere only
                # once the host has left the cluster (its writers gone with it), rather than waiting forever.
                self._executors[host] = self.client.get_executor(pure=False, workers=[host],
                                                                 allow_other_workers=True)
        return self._executors[host]

    def host_for(self, db_path: str) -> str | None:
        """The host a cell's participants run on: None (anywhere) on a one-host cluster; else the host its
        earlier participants went to, or for a new cell the host with the fewest cells per worker thread."""
        threads: Counter[str] = Counter()
        for info in self._workers().values():
            threads[str(info.get("host", ""))] += int(info.get("nthreads", 1))
        if len(threads) <= 1:
            return None
        host = self._cell_host.get(db_path)
        if host is None or host not in threads:
            load = Counter(self._cell_host.values())
            host = min(sorted(threads), key=lambda h: load[h] / threads[h])
            self._cell_host[db_path] = host
        return host

    def submit(self, job: ParticipantJob) -> Future[Any]:
        return self._executor(self.host_for(job.db_path)).submit(run_participant, job.db_path, job.code, job.seed)

    def call(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        return self._executor(None).submit(fn, *args)

    def capacity(self) -> int:
        return sum(int(info.get("nthreads", 1)) for info in self._workers().values())

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def dask_available() -> bool:
    """Dask distributed can be imported (the ``[scale]`` extra)."""
    return WorkerPlugin is not object


def make_backend(workers: int | None, scheduler: str | None, log_path: Path, local_pool: bool = False) -> Backend:
    """The backend a sweep runs on: the scheduler at ``scheduler`` (needs Dask); else a LocalCluster of
    ``workers`` processes (default: every core) when Dask is installed and ``local_pool`` is False; else the
    local process pool. UserError for a scheduler that cannot be reached or Dask missing for ``--scheduler``."""
    n = max(1, int(workers or os.cpu_count() or 1))
    if scheduler is None and (local_pool or not dask_available()):
        return ProcessPoolBackend(n, log_path)
    if not dask_available():
        raise UserError(f"--scheduler {scheduler}: needs Dask distributed, which is not installed; {SCALE_EXTRA}")
    from distributed import Client, LocalCluster

    if scheduler is not None:
        probe_scheduler(scheduler)
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
        except Exception as exc:  # whatever a wrong server makes Dask raise: one line
            raise UserError(f"--scheduler {scheduler}: cannot connect ({type(exc).__name__}: {exc}); expected a "
                            f"running Dask scheduler's address {_EXAMPLE}") from None
        return DaskBackend(client)
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, silence_logs=logging.CRITICAL)
    client = Client(cluster)
    client.register_plugin(QuietWorker(str(log_path)), name="vosa-quiet-worker")
    return DaskBackend(client, cluster)
