"""Run many pure tasks on Dask (``dask.distributed``), store first, interrupts that stop.

As the distributed documentation shows: a ``Client`` on a ``LocalCluster`` (default: one
single-threaded worker process per core) or on any scheduler (``address``); the tasks are
submitted with ``Client.map`` under keys derived from their inputs (``pure``: the same
input is one task), and collected with ``as_completed``. The engine:

- reads the store first and submits only the tasks it has no record of (an interrupted or
  repeated run recomputes nothing done);
- writes each task's record to the store as soon as it arrives (client side, so any
  cluster works and a killed run keeps every finished task);
- records a task that raised, or whose worker died (``KilledWorker`` after
  ``allowed_failures`` reschedulings), as ``{"status": "failed", "reason": ...}``: it is
  never lost and never retried forever (a later run reuses its record and counts it as
  failed, unless ``retry_failed`` asks to compute it again), and an exception that is none
  of our errors as an internal error (a bug: its record is reused only by the same version
  of the package, :func:`failure_record`); a task stopped by a
  cancellation (its solve's ``Cancelled``, or distributed's ``FutureCancelledError`` when
  another client or a closing scheduler cancelled it) is counted as failed but not stored,
  since it says nothing about the task;
- prints a progress line per finished task (``progress``);
- on KeyboardInterrupt (Ctrl-C; SIGTERM in the CLI) cancels every pending future, closes a
  cluster it started (which ends its worker processes) and re-raises. The worker processes
  of a LocalCluster started here ignore SIGINT (:func:`dask_setup`, run in each as a Dask
  preload): Ctrl-C in a terminal reaches the whole process group, and the client alone
  handles it (each worker would otherwise print a KeyboardInterrupt traceback).

Workers carry no global state: a task function gets everything in its argument and builds
what it needs; worker processes get ``FIVEBAR_PIN_THREADS=1`` and ``OMP_NUM_THREADS=1`` so
that K workers use K cores.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import gc
import os
import signal
import socket
import sys
import time
import traceback
from dataclasses import dataclass, field
from typing import Callable

from ..errors import Cancelled, ProblemError
from .store import TaskStore

WORKER_ENV = {"FIVEBAR_PIN_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1"}


@dataclass(frozen=True)
class Engine:
    """Where tasks run.

    Attributes:
        workers: LocalCluster worker count (default: os.cpu_count()).
        address: a running scheduler's address (``tcp://host:8786``); then ``workers`` and
            ``processes`` are ignored.
        processes: worker processes (True) or a worker thread in this process (False:
            tests). In-process, ONE worker runs whatever ``workers`` says: CasADi's symbolic
            construction is not thread-safe (two threads building an NLP at once segfault, as
            a clean CI run showed), so in-process tasks run one at a time.
        allowed_failures: reschedulings of a task whose worker died, then it is failed.
        client: an existing ``distributed.Client`` to use as it is (not closed here).
    """

    workers: int | None = None
    address: str | None = None
    processes: bool = True
    allowed_failures: int = 1
    client: object = field(default=None, compare=False)

    @contextlib.contextmanager
    def connect(self):
        """A ``distributed.Client`` for the run; a LocalCluster started here is closed."""
        import logging

        import dask
        from distributed import Client, LocalCluster

        tornado_log = logging.getLogger("tornado.application")
        if _not_sync_cancel_bug not in tornado_log.filters:
            tornado_log.addFilter(_not_sync_cancel_bug)

        if self.client is not None:
            yield self.client
            return
        with dask.config.set({"distributed.scheduler.allowed-failures": self.allowed_failures,
                              "distributed.worker.daemon": False}):
            if self.address:
                _refuse_unreachable(self.address)
                failure = None
                try:
                    client = Client(self.address)
                except (ValueError, TypeError, OSError, UnicodeError) as exc:
                    # a malformed address (ValueError), no scheduler there (OSError after
                    # distributed's connect timeout): the user's input, said in one line
                    failure = _cannot_connect(self.address, exc)
                if failure is not None:  # raised here, not in the handler: no __context__,
                    # which would keep the half-made Client alive. Unreferenced, it is a
                    # cycle: collected now, it stops the IO-loop thread it had started
                    gc.collect()
                    raise failure
                try:
                    yield client
                finally:
                    client.close()
                return
            n = (self.workers or os.cpu_count() or 1) if self.processes else 1
            kwargs = dict(n_workers=n, threads_per_worker=1, processes=self.processes,
                          dashboard_address=":0")
            if self.processes:
                kwargs["env"] = dict(WORKER_ENV)
                kwargs["preload"] = [__name__]  # dask_setup below: SIGINT ignored there
            cluster = client = None
            try:
                # distributed can close neither a LocalCluster interrupted while it starts
                # (its workers are left starting, and the exit-time close fails on them)
                # nor one whose close was interrupted: both run to their end, an interrupt
                # meanwhile is acted on just after (_HeldInterrupts)
                with _HeldInterrupts():
                    cluster = LocalCluster(**kwargs)
                    client = Client(cluster)
                yield client
            finally:
                with _HeldInterrupts():
                    if client is not None:
                        client.close()
                    if cluster is not None:
                        cluster.close()


class _HeldInterrupts:
    """Context manager (main thread): SIGINT and SIGTERM, when a Python handler takes them
    (Ctrl-C's KeyboardInterrupt; the CLI's SIGTERM), are held while the block runs, and the
    first one that arrived is raised again at its end, to its own handler. A signal ignored
    or left to the system is not touched; in another thread (where no signal handler runs)
    nothing is done.

    Around the start and the close of a LocalCluster. Ctrl-C inside ``LocalCluster()``
    cancels its ``_correct_state`` task (``distributed.utils.sync``) while the Nannies it
    created are still starting: they are never added to ``cluster.workers``, the cluster is
    never returned (nothing can close it but distributed's exit-time ``close_clusters``,
    whose ``SpecCluster._close`` then fails on ``assert w.status in {closing, closed,
    failed}`` for a Nanny left in ``Status.init``: an "Exception ignored in atexit
    callback" traceback, and "Nanny failed to start" ones when a start then fails on the
    closed scheduler). Ctrl-C inside ``cluster.close()`` cancels ``_close`` with the
    cluster left in ``Status.closing``: ``close_clusters`` then waits its 10 s timeout for
    a close that never ends. Held, the start (or the close) runs to its end, and the
    interrupt is acted on just after, the cluster being whole: closed the way distributed
    supports. Another signal while one is held is dropped (the first one already stops the
    run), unless the first has been held for ``patience_s``: then a start or a close that
    hangs is interrupted at once, as without the hold. An exception already leaving the
    block that is an interrupt itself is not replaced."""

    _SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, patience_s: float = 5.0):
        self.patience_s = patience_s
        self.previous: dict[int, object] = {}
        self.held: list[int] = []
        self.first_held_at = 0.0

    def _hold(self, signum, frame) -> None:
        if not self.held:
            self.first_held_at = time.monotonic()
        elif time.monotonic() - self.first_held_at >= self.patience_s:
            handler = self.previous[signum]
            self._restore()
            handler(signum, frame)  # raises (KeyboardInterrupt, Interrupted) in the block
            return
        self.held.append(signum)

    def _restore(self) -> None:
        while self.previous:
            signum, handler = self.previous.popitem()
            signal.signal(signum, handler)

    def __enter__(self):
        import threading

        if threading.current_thread() is not threading.main_thread():
            return self
        try:
            for signum in self._SIGNALS:
                handler = signal.getsignal(signum)
                if callable(handler):  # not SIG_IGN, SIG_DFL or None (set outside Python)
                    self.previous[signum] = handler
                    signal.signal(signum, self._hold)
        except BaseException:
            self._restore()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self._restore()
        if self.held and not (exc_type is not None and issubclass(exc_type, KeyboardInterrupt)):
            signal.raise_signal(self.held[0])  # its handler runs now: KeyboardInterrupt, ...
        return False


def dask_setup(worker) -> None:
    """Dask preload hook, run in each worker process of a LocalCluster this module starts
    (``preload=["fivebar_pin.batch.engine"]``): ignore SIGINT there. A terminal's Ctrl-C goes
    to every process of the foreground group; the client handles it (cancels the futures,
    closes the cluster, which ends the workers) and the workers need not see it. Only in the
    process's main thread (where Python allows signal handlers), never in the client's
    own process. Also drops the worker's one warning per cancelled task ("Async instruction
    for <Task cancelled ...> ended with CancelledError"): cancelling is what the client does
    on Ctrl-C, and its own message says so."""
    import logging
    import multiprocessing
    import threading

    if (multiprocessing.parent_process() is not None  # a child process (the nanny's)
            and threading.current_thread() is threading.main_thread()):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        logging.getLogger("distributed.worker.state_machine").addFilter(_not_a_cancellation)


def _not_sync_cancel_bug(record) -> bool:
    """logging filter (client side): False for the traceback tornado logs when Ctrl-C lands in
    ``distributed.utils.sync`` before its future exists: its ``cancel`` callback then raises
    NameError ("cannot access free variable 'future'"), harmlessly, since there is nothing to
    cancel. Seen in 1 of about 10 interrupted atlas runs of the test suite; any other record
    passes."""
    exc = record.exc_info[1] if record.exc_info else None
    if not isinstance(exc, NameError) or "'future'" not in str(exc):
        return True
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    code = tb.tb_frame.f_code if tb is not None else None
    return not (code is not None and code.co_name == "cancel"
                and code.co_filename.replace("\\", "/").endswith("distributed/utils.py"))


def _not_a_cancellation(record) -> bool:
    """logging filter: False for distributed's warning that a cancelled task's instruction
    ended with CancelledError."""
    return not str(record.getMessage()).endswith("ended with CancelledError")


def _cannot_connect(address: str, exc: BaseException) -> ProblemError:
    reason = str(exc).splitlines()[0] if str(exc) else repr(exc)
    return ProblemError(f"--scheduler {address!r}: cannot connect to a Dask scheduler there "
                        f"({type(exc).__name__}: {reason}); give tcp://HOST:PORT of a running "
                        "scheduler")


def _refuse_unreachable(address: str) -> None:
    """A ``tcp://HOST:PORT`` that refuses a connection (nothing listens there) or whose host
    does not resolve: ProblemError at once. distributed itself retries a refused connection
    until its connect timeout (``distributed.comm.timeouts.connect``, 30 s by default),
    which this probe also waits at most. A tcp address without a port is refused here too.
    Other schemes, and addresses it cannot parse, are left to ``Client`` (which says why)."""
    import dask
    from dask.utils import parse_timedelta
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, location = parse_address(address)
    except (ValueError, TypeError, UnicodeError):
        return
    if scheme != "tcp":
        return
    try:
        host, port = parse_host_port(location)
    except (ValueError, TypeError, UnicodeError) as exc:
        # no port (``foo``, ``tcp://host``): Client would fail the same way, but only after
        # starting its IO-loop thread
        raise _cannot_connect(address, exc) from None
    timeout = parse_timedelta(dask.config.get("distributed.comm.timeouts.connect"), "s")
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except (OSError, UnicodeError) as exc:
        raise _cannot_connect(address, exc) from None


#: how a record of an internal error (a bug) begins, as the command line says it
INTERNAL_ERROR = "internal error (a bug, please report it): "


def failure_record(key: str, exc: BaseException) -> dict:
    """The record of a task that raised (or whose worker died).

    A task's expected failures are our own errors (:class:`~fivebar_pin.errors.
    FivebarPinError`: bad input, no assembly, a refused solve); the task functions catch
    those and return a failed record themselves. Any other exception but the machine's (a
    dead worker, ``KilledWorker``; OSError, MemoryError) or a cancellation is an internal
    error: its reason says so (:data:`INTERNAL_ERROR`) and the record carries the package's
    code version (:func:`~fivebar_pin.disk_cache.code_version`), so that a store reuses it
    only under the same code (the audit: an AttributeError of the task-space guess, stored as
    a failed start, would have been reused after the fix)."""
    from ..disk_cache import code_version
    from ..errors import FivebarPinError

    reason = f"{type(exc).__name__}: {exc}".strip()
    tb = "".join(traceback.format_exception_only(type(exc), exc)).strip()
    record = {"key": key, "status": "failed", "reason": reason[:2000], "traceback": tb[:4000]}
    # stopped by a cancellation (our solve's, or the future's: another client's Ctrl-C on a
    # shared scheduler, a scheduler closing): nothing about the task, so not stored
    if isinstance(exc, (Cancelled, concurrent.futures.CancelledError)):
        record["cancelled"] = True
    elif not isinstance(exc, (FivebarPinError, OSError, MemoryError)) \
            and type(exc).__name__ != "KilledWorker":  # the machine's failures are not bugs
        record["reason"] = (INTERNAL_ERROR + reason)[:2000]
        record["internal_error_code_version"] = code_version()
    return record


def reusable(record: dict) -> bool:
    """Whether a stored record stands for this code: every record but an internal error
    recorded by another version of the package (:func:`failure_record`)."""
    from ..disk_cache import code_version

    version = record.get("internal_error_code_version")
    return version is None or version == code_version()


def run_tasks(fn: Callable[[object], dict], tasks: dict[str, object], store: TaskStore | None,
              engine: Engine, progress: Callable[[str, dict, int, int], None] | None = None,
              prefix: str = "task", retry_failed: bool = False,
              announce: Callable[[int, int], None] | None = None,
              ) -> tuple[dict[str, dict], dict]:
    """Run ``fn(task)`` for every ``tasks[key]`` not in ``store``; returns (records by key,
    stats).

    Stats: ``tasks``; ``reused`` (records read from the store) and ``computed`` (this run);
    ``failed``, every record of status "failed" wherever it came from, split into
    ``failed_reused`` (failed records read from the store) and ``failed_computed``;
    ``retried`` (failed records of the store computed again, ``retry_failed``); ``wall_s``.

    ``retry_failed``: compute again the tasks whose stored record is failed (by default they
    are reused, and counted as failed, like any other record: a rerun computes nothing done).
    ``announce(reused, to_compute)``: called once the store is read, before any cluster
    starts (nothing to compute: none starts).

    ``fn`` must be a pure module-level function of its one argument returning a
    JSON/Parquet-ready dict (its own failures, if it catches them, as
    ``{"status": "failed", "reason": ...}``).
    """
    t0 = time.perf_counter()
    records: dict[str, dict] = {}
    retried = 0
    if store is not None:
        for key in tasks:
            rec = store.get(key)
            if rec is None or not reusable(rec):
                continue
            if retry_failed and is_failed(rec):
                retried += 1
                continue
            records[key] = rec
    todo = [k for k in tasks if k not in records]
    failed_reused = sum(map(is_failed, records.values()))
    stats = {"tasks": len(tasks), "reused": len(records), "computed": 0,
             "failed": failed_reused, "failed_reused": failed_reused, "failed_computed": 0,
             "retried": retried}
    if announce is not None:
        announce(len(records), len(todo))
    if todo:
        from distributed import as_completed

        with engine.connect() as client:
            futures = client.map(fn, [tasks[k] for k in todo],
                                 key=[f"{prefix}-{k}" for k in todo], pure=True, retries=0)
            by_future = {f.key: k for f, k in zip(futures, todo, strict=True)}
            try:
                for future in as_completed(futures):
                    key = by_future[future.key]
                    try:
                        record = future.result()
                    except KeyboardInterrupt:
                        raise
                    except Exception as exc:  # noqa: BLE001 - a task's failure, recorded
                        record = failure_record(key, exc)
                    record = dict(record, key=key)
                    if store is not None and not record.get("cancelled"):
                        store.put(key, record)
                    records[key] = record
                    stats["computed"] += 1
                    stats["failed"] += is_failed(record)
                    stats["failed_computed"] += is_failed(record)
                    if progress is not None:
                        progress(key, record, stats["reused"] + stats["computed"], len(tasks))
            except KeyboardInterrupt:  # not force: another client of a shared scheduler
                client.cancel(futures)   # that wants the same (pure) tasks keeps them
                raise
    stats["wall_s"] = time.perf_counter() - t0
    return records, stats


def is_failed(record: dict) -> bool:
    """A record of a task that failed (raised, or its worker died): status "failed"."""
    return record.get("status") == "failed"


def stderr_progress(what: str, describe: Callable[[dict], str]):
    """A ``progress`` callback printing ``what k/n: <describe(record)>`` to stderr."""
    def show(key: str, record: dict, done: int, total: int) -> None:
        width = 20
        filled = int(width * done / max(total, 1))
        try:
            print(f"[{'#' * filled}{'.' * (width - filled)}] {what} {done}/{total}: "
                  f"{describe(record)}", file=sys.stderr, flush=True)
        except (BrokenPipeError, ValueError):
            pass
    return show
