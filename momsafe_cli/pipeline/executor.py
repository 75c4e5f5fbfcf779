"""Executors: run independent tasks serially, on a local process pool, or on Dask.

A task is a top-level function and its arguments (picklable).  Every task is wrapped so that an
exception becomes a failed :class:`Outcome` instead of stopping the batch; results come back in
submission order whatever the executor, so outputs do not depend on how the work was spread.
"""

from __future__ import annotations

import contextlib
import logging
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

from momsafe_cli.errors import ConfigError, MomsafeError

log = logging.getLogger(__name__)

EXECUTORS = ("local", "dask")


@dataclass
class Outcome:
    """The result of one task: ``ok`` with ``value``, or not ok with a one-line ``error``."""

    ok: bool
    value: Any = None
    error: str | None = None


def _ignore_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _guarded(fn: Callable, args: tuple) -> Outcome:
    try:
        return Outcome(True, fn(*args))
    except MomsafeError as exc:
        return Outcome(False, error=str(exc))
    except Exception as exc:  # a bug or an unforeseen failure: keep the batch going
        log.debug("task failed:\n%s", traceback.format_exc())
        return Outcome(False, error=f"{type(exc).__name__}: {exc}")


class Executor:
    """Runs batches of tasks; use as a context manager so pools and clusters are shut down."""

    def __init__(self, kind: str = "local", workers: int = 1, scheduler: str | None = None):
        if kind not in EXECUTORS:
            raise ConfigError(f"executor must be one of {', '.join(EXECUTORS)}, got {kind!r}")
        if workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {workers}")
        if scheduler and kind != "dask":
            raise ConfigError("--scheduler goes with --executor dask")
        self.kind, self.workers, self.scheduler = kind, workers, scheduler
        self._pool = None
        self._client = None
        self._stack = contextlib.ExitStack()

    def __enter__(self):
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
                cluster = self._stack.enter_context(LocalCluster(
                    n_workers=self.workers, threads_per_worker=1, processes=True,
                    dashboard_address=None,
                    silence_logs=logging.WARNING if quiet else logging.INFO))
                self._client = self._stack.enter_context(Client(cluster))
        elif self.workers > 1:
            # Workers ignore Ctrl-C: the main process stops the run between items.
            self._pool = self._stack.enter_context(
                ProcessPoolExecutor(self.workers, initializer=_ignore_sigint))
        return self

    def __exit__(self, *exc):
        self._stack.close()
        return False

    def map(self, fn: Callable, arg_list: Sequence[tuple], on_done=None) -> list[Outcome]:
        """Run ``fn(*args)`` for each args tuple, results in submission order.

        ``on_done(index, outcome)`` is called in this process as each task finishes (so that
        finished work can be recorded at once, not at the end of the batch).
        """
        def tick(i):
            if on_done is not None:
                on_done(i, results[i])

        results: list[Outcome | None] = [None] * len(arg_list)
        if self._client is not None:
            from dask.distributed import as_completed as dask_completed

            futures = {self._client.submit(_guarded, fn, args, pure=False): i
                       for i, args in enumerate(arg_list)}
            for fut in dask_completed(futures):
                results[futures[fut]] = fut.result()
                tick(futures[fut])
        elif self._pool is not None:
            futures = {self._pool.submit(_guarded, fn, args): i for i, args in enumerate(arg_list)}
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                tick(futures[fut])
        else:
            for i, args in enumerate(arg_list):
                results[i] = _guarded(fn, args)
                tick(i)
        return results  # type: ignore[return-value]
