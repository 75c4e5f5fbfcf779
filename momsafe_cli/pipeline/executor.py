"""Executors: run independent tasks serially, on a local process pool, or on Dask.

A task is a top-level function and its arguments (picklable).  Every task is wrapped so that an
exception becomes a failed :class:`Outcome` instead of stopping the batch; results come back in
submission order whatever the executor, so outputs do not depend on how the work was spread.

Every process that runs a task computes with one thread in the numeric libraries' pools
(:func:`pin_numeric_threads`): a multithreaded BLAS sums in an order that depends on its thread
count, which moves the fitted parameters at 1e-6 relative, so results would otherwise depend on
the executor and the machine.  Parallelism comes from ``--workers``.  The local pool's workers
exit when the process that started them dies (:func:`exit_with_parent`), and a worker that dies
fails only the items it took down with it.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import logging
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from momsafe_cli.atomic import is_disk_full
from momsafe_cli.errors import ConfigError, DiskFullError, MomsafeError, quote, shorten

log = logging.getLogger(__name__)

EXECUTORS = ("local", "dask")

#: Environment variables that size the numeric libraries' thread pools when they load.
THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

#: Dask settings of the local cluster momsafe starts (not of a cluster given by address).
LOCAL_CLUSTER_CONFIG = {"distributed.worker.profile.enabled": False,
                        "distributed.admin.system-monitor.interval": "5s",
                        "distributed.worker.memory.monitor-interval": "1s"}

#: Most local worker processes per CPU (``--workers``): more only share the CPUs, each a
#: process with its own memory (docs/cli.md).  Above the CPU count a warning says so.
MAX_WORKERS_PER_CPU = 4

#: The error of an item whose worker process died under it (or while it waited in the pool).
WORKER_DIED = ("a worker process died (killed, or crashed in native code) before this item "
               "finished; run again to retry it")


@dataclass
class Outcome:
    """The result of one task: ``ok`` with ``value``, or not ok with a one-line ``error``.

    ``disk_full``: the task failed for lack of space, so the run stops (every other item would
    fail the same way).
    """

    ok: bool
    value: Any = None
    error: str | None = None
    disk_full: bool = False


_pinned_pid: int | None = None


def pin_numeric_threads() -> None:
    """One thread for BLAS/OpenMP/MKL in this process and the processes it starts.

    Sets :data:`THREAD_VARS` (read when a library loads: the workers this process starts, and
    numpy here if not imported yet) and limits the pools of libraries already loaded, through
    threadpoolctl when installed, else by calling OpenBLAS, MKL and OpenMP directly.  Done once
    per process.
    """
    global _pinned_pid
    if _pinned_pid == os.getpid():
        return
    for var in THREAD_VARS:
        os.environ[var] = "1"
    if any(m in sys.modules for m in ("numpy", "scipy")):
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:
            _limit_loaded_pools()
        else:
            threadpool_limits(1)
    _pinned_pid = os.getpid()


#: Shared-library name fragment -> functions that set its thread count (one argument).
_THREAD_SETTERS = {
    "openblas": ("openblas_set_num_threads", "openblas_set_num_threads64_",
                 "scipy_openblas_set_num_threads", "scipy_openblas_set_num_threads64_"),
    "mkl_rt": ("MKL_Set_Num_Threads",),
    "gomp": ("omp_set_num_threads",),
    "libomp": ("omp_set_num_threads",),
    "iomp": ("omp_set_num_threads",),
}


def _limit_loaded_pools() -> None:
    """Without threadpoolctl: one thread for the pools of the libraries loaded in this process
    (found in /proc/self/maps; elsewhere the environment variables must do)."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as fh:
            libs = {line.split(None, 5)[5].strip() for line in fh if len(line.split(None, 5)) == 6}
    except OSError:
        return
    for lib in sorted(libs):
        base = os.path.basename(lib).lower()
        names = [n for key, ns in _THREAD_SETTERS.items() if key in base for n in ns]
        if not names or ".so" not in base:
            continue
        try:
            handle = ctypes.CDLL(lib)
        except OSError:
            continue
        for name in names:
            setter = getattr(handle, name, None)
            if setter is not None:
                setter(ctypes.c_int(1))


def _momsafe_modules() -> list[str]:
    """The momsafe modules this process has imported."""
    return sorted(m for m in sys.modules if m == "momsafe_cli" or m.startswith("momsafe_cli."))


def _import_modules(names: list[str]) -> None:
    """Import ``names`` (run on Dask workers by :class:`Executor`)."""
    for name in names:
        importlib.import_module(name)


def _worker_init(parent_pid: int) -> None:
    """Initializer of the local pool's workers: ignore Ctrl-C (the main process stops the run
    between items), one numeric thread, and exit when the main process dies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    pin_numeric_threads()
    exit_with_parent(parent_pid)


def exit_with_parent(parent_pid: int) -> None:
    """Make this process (a worker) exit when ``parent_pid``, the process whose pool it serves,
    dies, even by SIGKILL.  A worker left alive would hold its pool's pipes and memory with
    parent 1 for good.  The stage pool's workers and the report's page workers
    (:mod:`momsafe_cli.report.render`) call it as they start.

    Its parent: Linux kills it then (:func:`_die_with_parent`), elsewhere a thread watches
    (:func:`_watch_parent`); it exits at once if the parent is already gone.  Another process
    (a fork server forked it): a thread watches that process (:func:`_watch_process`) — the
    server itself lives as long as its workers, which hold its liveness pipe."""
    if os.getppid() != parent_pid:
        threading.Thread(target=_watch_process, args=(parent_pid,), daemon=True,
                         name="momsafe-parent-watch").start()
        return
    if not _die_with_parent():
        threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True,
                         name="momsafe-parent-watch").start()
    if os.getppid() != parent_pid:  # it died before the request took effect
        os._exit(1)


_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> bool:
    """Ask Linux to kill this process when its parent dies (``prctl(PR_SET_PDEATHSIG)``);
    False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int, every: float = 1.0) -> None:
    """Exit this worker once its parent is gone (it is then adopted: another parent PID)."""
    while True:
        time.sleep(every)
        if os.getppid() != parent_pid:
            os._exit(1)


def _watch_process(pid: int, every: float = 1.0) -> None:
    """Exit this worker once process ``pid`` (not its parent) has ended: at once through a
    process file descriptor (Linux >= 5.3, readable when the process ends, a zombie too), else
    polled every ``every`` seconds."""
    try:
        fd = os.pidfd_open(pid)
    except (AttributeError, OSError):
        fd = None
    if fd is not None:
        import select

        select.select([fd], [], [])
        os._exit(1)
    while True:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            os._exit(1)
        except OSError:
            pass                         # alive, another user's (cannot be signalled)
        time.sleep(every)


def _guarded(fn: Callable, args: tuple) -> Outcome:
    pin_numeric_threads()
    try:
        return Outcome(True, fn(*args))
    except DiskFullError as exc:
        return Outcome(False, error=str(exc), disk_full=True)
    except MomsafeError as exc:
        return Outcome(False, error=str(exc))
    except Exception as exc:  # a bug or an unforeseen failure: keep the batch going
        log.debug("task failed:\n%s", traceback.format_exc())
        if is_disk_full(exc):  # a write outside momsafe's atomic outputs
            filename = getattr(exc, "filename", None)
            where = f"{filename}: " if filename else ""
            return Outcome(False, error=f"{where}no space left on device", disk_full=True)
        return Outcome(False, error=shorten(f"{type(exc).__name__}: {exc}"))


def cpu_count() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:                      # not Linux
        return os.cpu_count() or 1


def check_workers(workers: int) -> None:
    """Refuse more local workers than :data:`MAX_WORKERS_PER_CPU` times the CPUs (``--workers
    100000`` ran the machine out of memory), and warn above the CPU count."""
    cpus = cpu_count()
    cap = MAX_WORKERS_PER_CPU * cpus
    if workers > cap:
        raise ConfigError(f"--workers {workers:,} is more than {MAX_WORKERS_PER_CPU} x the "
                          f"{cpus} CPUs of this machine ({cap}): each worker is a process with "
                          f"its own memory; give at most {cap} (a Dask cluster for more: "
                          "--executor dask --scheduler ADDR)")
    if workers > cpus:
        log.warning("--workers %d is more than the %d CPUs: the workers share them (no "
                    "faster, more memory)", workers, cpus)


class Executor:
    """Runs batches of tasks; use as a context manager so pools and clusters are shut down."""

    def __init__(self, kind: str = "local", workers: int = 1, scheduler: str | None = None):
        if kind not in EXECUTORS:
            raise ConfigError(f"executor must be one of {', '.join(EXECUTORS)}, got {quote(kind)}")
        if workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {workers}")
        if scheduler and kind != "dask":
            raise ConfigError("--scheduler goes with --executor dask")
        if not scheduler:   # processes on this machine (a cluster's workers are its own)
            check_workers(workers)
        self.kind, self.workers, self.scheduler = kind, workers, scheduler
        self._pool: ProcessPoolExecutor | None = None
        self._client: Any = None
        self._stack = contextlib.ExitStack()

    def __enter__(self):
        # Before any worker starts: they inherit the environment.
        pin_numeric_threads()
        if self.kind == "dask":
            # Dask's INFO chatter only with -vv (momsafe's own logger at DEBUG).
            quiet = not logging.getLogger("momsafe_cli").isEnabledFor(logging.DEBUG)
            try:
                from dask.distributed import Client, LocalCluster
            except ImportError:
                raise ConfigError("--executor dask needs the dask extra: "
                                  "pip install 'momsafe[dask]'") from None
            if quiet:  # after the import: distributed sets its own levels when imported
                logging.getLogger("distributed").setLevel(logging.WARNING)
            if self.scheduler:
                try:
                    self._client = self._stack.enter_context(Client(self.scheduler, timeout=20))
                except OSError as exc:
                    raise ConfigError(f"cannot reach Dask scheduler {self.scheduler}: {exc}") \
                        from None
            else:
                import dask

                # Its dashboard is off, so Dask's own monitors only take CPU from the work on
                # a machine with a worker per core (about 5 % of a map's time on 2 cores): the
                # statistical profiler (every 10 ms), the system monitor (0.5 s), the memory
                # monitor (0.1 s; it still stops a runaway worker, within a second).
                self._stack.enter_context(dask.config.set(LOCAL_CLUSTER_CONFIG))
                cluster = self._stack.enter_context(LocalCluster(
                    n_workers=self.workers, threads_per_worker=1, processes=True,
                    dashboard_address=None,
                    # The scheduler's HTTP server (health checks only, without the dashboard)
                    # on a free port: on 8787 a second cluster on the machine would warn.
                    scheduler_kwargs={"dashboard_address": ":0"},
                    silence_logs=logging.WARNING if quiet else logging.INFO))
                self._client = self._stack.enter_context(Client(cluster))
            # A forked pool worker starts with this process's modules imported; a Dask worker is
            # a fresh interpreter that would import them inside its first task (seconds on a
            # small machine, billed to the work): import them on every worker now, where a
            # worker without momsafe also fails at once rather than in a task.
            self._client.run(_import_modules, _momsafe_modules())
        return self

    def __exit__(self, *exc):
        self.release()
        self._stack.close()
        return False

    def release(self) -> None:
        """Shut the local pool's workers down (the next :meth:`map` that needs them starts new
        ones), before work in this process that starts processes of its own: the report's page
        workers are forked only from a process with one thread, and a pool keeps two."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def map(self, fn: Callable, arg_list: Sequence[tuple], on_done=None) -> list[Outcome]:
        """Run ``fn(*args)`` for each args tuple, results in submission order.

        ``on_done(index, outcome)`` is called in this process as each task finishes (so that
        finished work can be recorded at once, not at the end of the batch).  If it raises,
        the tasks not yet started are cancelled and the exception propagates.
        """
        def tick(i):
            if on_done is not None:
                on_done(i, results[i])

        results: list[Outcome | None] = [None] * len(arg_list)
        if self._client is None and self._pool is None and self.workers > 1 and arg_list:
            # started by the first batch that needs it (again after release() or a death)
            self._pool = ProcessPoolExecutor(self.workers, initializer=_worker_init,
                                             initargs=(os.getpid(),))
        if self._client is not None:
            from dask.distributed import as_completed as dask_completed

            futures = {self._client.submit(_guarded, fn, args, pure=False): i
                       for i, args in enumerate(arg_list)}
            try:
                for fut in dask_completed(futures):
                    results[futures[fut]] = fut.result()
                    tick(futures[fut])
            except BaseException:
                self._client.cancel(list(futures))
                raise
        elif self._pool is not None:
            futures = {self._pool.submit(_guarded, fn, args): i for i, args in enumerate(arg_list)}
            broken = False
            try:
                for fut in as_completed(futures):
                    try:
                        results[futures[fut]] = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        results[futures[fut]] = Outcome(False, error=WORKER_DIED)
                    tick(futures[fut])
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
            finally:
                if broken:  # unusable from now on: the next batch gets a new pool
                    log.warning("a worker process died; the next batch starts new workers")
                    self.release()
        else:
            for i, args in enumerate(arg_list):
                results[i] = _guarded(fn, args)
                tick(i)
        return results  # type: ignore[return-value]
