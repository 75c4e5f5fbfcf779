"""Render the report's pages: in parallel, and only those whose content changed.

A page is a :class:`PageSpec`: the name of its function in :mod:`~momsafe_cli.report.figures`
and the plain data it draws.  :func:`page_figure` builds its Figure (with the footer) — the
one path the PDF and the tests take — and :func:`render_pages` turns every page into a
one-page PDF:

* **cache**: a page's key is a sha256 over its function, its data (arrays by content), its
  footer and page number, the source of every module the page code reaches (the import graph
  of :mod:`momsafe_cli.pipeline.sources`), the house style and the matplotlib version; a
  page whose key is in the cache folder (``RUN_DIR/.momsafe/report-pages/``) is reused as it
  is, so a report rebuilt after one subject changed redraws only that subject's
  pages and the pages that summarise every subject.  The cache is best effort: a folder that
  cannot be written only costs the speed-up; entries the build did not use are removed.
* **parallel**: the other pages are drawn by the worker processes of a :class:`PagePool`
  (forked; spawned where forking is unsafe), the first started before the run is read so that
  it imports matplotlib while the main process reads; :func:`~momsafe_cli.report.pdfjoin.join_pdfs`
  joins the results.  A PDF page depends only on its inputs, so the report is the same
  whatever the number of workers.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import logging
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

log = logging.getLogger(__name__)

#: Where the pages of a run's report are kept, inside the run directory.
CACHE_DIR = Path(".momsafe") / "report-pages"
#: Most worker processes (pages are short: more only adds start-up and contention).
MAX_WORKERS = 4


@dataclass(frozen=True)
class PageSpec:
    """One page: ``figures.<fn>(*args, **kwargs)`` and its title (the contents entry)."""

    title: str
    fn: str
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class PageJob:
    """A page with what its footer shows."""

    spec: PageSpec
    number: int
    total: int
    footer: str


def page_figure(job: PageJob) -> Figure:
    """The page's Figure, footer included (call inside :func:`figures.style`)."""
    from momsafe_cli.report import figures as F

    fig = getattr(F, job.spec.fn)(*job.spec.args, **job.spec.kwargs)
    F.footer(fig, job.footer, job.number, job.total)
    return fig


def render_pdf(job: PageJob) -> bytes:
    """The page as a one-page PDF (deterministic: no date, no producer string).

    The PDF canvas prints the figure itself: ``savefig`` would first draw a figure that has a
    layout engine once more without output, only to lay it out, and the draw that follows lays
    it out again (the same bytes).  No page has one now (the map pages are laid out by
    :mod:`momsafe_cli.maps.figures` itself), but a page that gets one costs no second draw."""
    from matplotlib.backends.backend_pdf import FigureCanvasPdf, PdfPages

    from momsafe_cli.report import figures as F

    buf = io.BytesIO()
    with F.style():
        fig = page_figure(job)
        with PdfPages(buf, metadata={"CreationDate": None, "Creator": None,
                                     "Producer": None}) as pdf:
            FigureCanvasPdf(fig).print_pdf(pdf)
    return buf.getvalue()


# ------------------------------------------------------------------------------------- keys

def _feed(h, obj) -> None:
    """Feed a canonical, type-tagged form of ``obj`` to the hash ``h``."""
    if obj is None or isinstance(obj, (bool, int, float, str)):
        h.update(f"{type(obj).__name__}:{obj!r};".encode())
    elif isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        h.update(f"nd:{a.dtype.str}:{a.shape};".encode())
        h.update(a.data.cast("B"))
    elif isinstance(obj, np.generic):
        _feed(h, obj.item())
    elif isinstance(obj, dict):
        h.update(f"dict:{len(obj)};".encode())
        for k, v in obj.items():
            _feed(h, k)
            _feed(h, v)
    elif isinstance(obj, (list, tuple)):
        h.update(f"{type(obj).__name__}:{len(obj)};".encode())
        for v in obj:
            _feed(h, v)
    elif isinstance(obj, Path):
        _feed(h, str(obj))
    elif is_dataclass(obj) and not isinstance(obj, type):
        _feed(h, type(obj).__qualname__)
        _feed(h, {f.name: getattr(obj, f.name) for f in fields(obj)
                  if f.metadata.get("page_key", True)})
    else:
        raise TypeError(f"a page's data must be plain values and arrays, not {type(obj)}")


def code_salt(read=None) -> str:
    """What every page's look depends on besides its data: the source of every momsafe module
    the page code reaches (this module's :func:`page_figure` and :func:`render_pdf`, the page
    functions of :mod:`~momsafe_cli.report.figures`, the map pages' :mod:`momsafe_cli.maps`,
    :mod:`momsafe_cli.units`, ...: the import graph that stage keys use,
    :mod:`momsafe_cli.pipeline.sources`), the house style and the matplotlib version (read
    without importing matplotlib).  ``read(path) -> bytes`` replaces reading a source file."""
    import importlib.metadata as md

    from momsafe_cli import __version__
    from momsafe_cli.pipeline.sources import fingerprint, reached_modules
    from momsafe_cli.report import figures as F

    h = hashlib.sha256(f"momsafe {__version__} matplotlib {md.version('matplotlib')}".encode())
    h.update(fingerprint(reached_modules(__name__), read=read).encode())
    _feed(h, F.STYLE)
    return h.hexdigest()


def page_key(job: PageJob, salt: str) -> str:
    """The cache key of a page (hex sha256)."""
    h = hashlib.sha256(salt.encode())
    _feed(h, (job.spec.fn, job.spec.args, job.spec.kwargs, job.number, job.total, job.footer))
    return h.hexdigest()


# ------------------------------------------------------------------------------------ cache

def _cached(cache: Path | None, key: str) -> bytes | None:
    from momsafe_cli.report.pdfjoin import PdfJoinError, split_objects

    if cache is None:
        return None
    try:
        data = (cache / f"{key}.pdf").read_bytes()
        split_objects(data)            # a damaged entry is redrawn
        return data
    except (OSError, PdfJoinError):
        return None


def _store(cache: Path | None, key: str, data: bytes) -> None:
    from momsafe_cli.atomic import atomic_path
    from momsafe_cli.errors import InputError

    if cache is None:
        return
    try:
        with atomic_path(cache / f"{key}.pdf") as tmp:
            tmp.write_bytes(data)
    except (OSError, InputError) as exc:
        log.debug("report page cache not written: %s", exc)


def _prune(cache: Path | None, keep: set) -> None:
    if cache is None or not cache.is_dir():
        return
    for p in cache.glob("*.pdf"):
        if p.stem not in keep:
            with contextlib.suppress(OSError):
                p.unlink()


# ---------------------------------------------------------------------------------- workers

#: What a page worker imports as it starts (:func:`_start_worker`): a fork server imports it
#: once (:func:`_context`).
WORKER_MODULES = ("matplotlib.backends.backend_agg", "matplotlib.backends.backend_pdf",
                  "matplotlib.figure", "momsafe_cli.report.figures")


def _start_worker(modules: tuple = (), main_pid: int | None = None) -> None:
    import gc
    import importlib
    import signal

    from momsafe_cli.pipeline.executor import exit_with_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the main process stops the build
    if main_pid is not None:   # dies with the main process, as the stage workers do
        exit_with_parent(main_pid)
    # matplotlib is imported here, while the main process reads the run (0.5 s each), and so
    # are the ``modules`` the run's pages need besides (the map pages': 0.35 s, pandas); a
    # worker from a fork server has them already.
    for name in (*WORKER_MODULES, *modules):
        importlib.import_module(name)
    # Out of the collector's sight: what the worker inherited and imported lives as long as it
    # does, and each full collection while a page is drawn would walk all of it again.
    gc.freeze()


def _ready() -> bool:
    return True


def _context():
    """Fork when it is safe (POSIX, this process has one thread, not macOS).  Else, on Linux,
    from a fork server: one process, started once for this process's life, that has imported
    what a worker needs (:data:`WORKER_MODULES` and the pages' own), so that a worker starts
    at once, not after importing it all as a spawned one does (a second or two each: a Dask
    client's threads, or a test runner's, would cost that for every report).  Else spawn."""
    import multiprocessing as mp
    import threading

    from momsafe_cli.report.figures import PAGE_MODULES

    methods = mp.get_all_start_methods()
    if "fork" in methods and sys.platform != "darwin" and threading.active_count() == 1:
        return mp.get_context("fork")
    if "forkserver" in methods and sys.platform.startswith("linux"):
        ctx = mp.get_context("forkserver")
        # read when the server starts (the first time only)
        ctx.set_forkserver_preload([*WORKER_MODULES, *sorted({m for ms in PAGE_MODULES.values()
                                                              for m in ms})])
        return ctx
    return mp.get_context("spawn")


def worker_count(workers: int | None, pages: int | None = None) -> int:
    """Processes to draw ``pages`` pages with (None: not known yet; 1: in this process)."""
    import multiprocessing as mp

    if (pages is not None and pages < 2) or mp.current_process().daemon:
        return 1                                    # daemons (Dask workers) cannot fork
    if workers is None:
        from momsafe_cli.pipeline.executor import cpu_count

        workers = min(cpu_count(), MAX_WORKERS)
    return max(1, min(int(workers), pages if pages is not None else int(workers)))


class PagePool:
    """The processes that draw pages.  One is started at once, before the run is read, so that
    it imports matplotlib meanwhile (the main process never needs it) and draws at once; the
    others start when it is known how many pages must be drawn (none after a rebuild that
    reuses every page but the cover), or at once too when ``eager`` (no page cache to reuse).
    Without workers (one CPU, ``workers=1``, a daemon process) pages are drawn in this process.

    ``first_pages``: page functions (``PageSpec.fn``) that only the first worker draws, after
    importing the modules they need as it starts (:data:`~momsafe_cli.report.figures.PAGE_MODULES`:
    the map pages' take 0.35 s, which one worker pays instead of each).  A context manager."""

    def __init__(self, workers: int | None = None, eager: bool = False,
                 first_pages: tuple = ()):
        from momsafe_cli.report.figures import PAGE_MODULES

        self.workers = worker_count(workers)
        self.first_pages = frozenset(first_pages) if self.workers > 1 else frozenset()
        self._pools: list = []
        if self.workers > 1:
            # Decided now, while this process has one thread: the first pool's own manager
            # thread (which holds nothing the workers use) must not turn later forks to spawns.
            self._context = _context()
            self._start(1, tuple(m for fn in sorted(self.first_pages)
                                 for m in PAGE_MODULES.get(fn, ())))
            if eager:
                self._start(self.workers - 1)

    def _start(self, n: int, preload: tuple = ()):
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(n, mp_context=self._context, initializer=_start_worker,
                                   initargs=(preload, os.getpid()))
        pool.submit(_ready)                         # starts its processes now
        self._pools.append((pool, n))

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        for pool, _ in self._pools:                 # on an error, do not wait for imports
            pool.shutdown(wait=exc_type is None, cancel_futures=True)
        return False

    def map(self, fn, items: dict, done: Callable, first=(), more=None) -> int:
        """``done(key, fn(item))`` for every ``key: item`` of ``items``, as each finishes; the
        keys in ``first`` are drawn by the first worker, which takes them before the others.
        ``more() -> {key: item}``: further items, asked for once the first ones are with the
        workers (so that this process computes them while those are drawn).  Returns the
        number of processes that drew them."""
        if not self._pools:
            for key, item in items.items():
                done(key, fn(item))
            for key, item in (more() if more is not None else {}).items():
                done(key, fn(item))
            return 1
        from concurrent.futures import FIRST_COMPLETED, wait

        first = set(first)
        queue = sorted(items.items(), key=lambda e: e[0] not in first)
        running: dict = {}                          # future -> (its pool, item key)

        def feed():
            extra = min(self.workers, len(queue) + len(running)) - sum(n for _, n in self._pools)
            if extra > 0:                           # the workers not started yet, if needed
                self._start(extra)
            for k, (pool, n) in enumerate(self._pools):   # keep every worker busy, page by page
                busy = sum(1 for p, _ in running.values() if p is pool)
                mine = [e for e in queue if k == 0 or e[0] not in first][:max(0, n - busy)]
                for e in mine:
                    queue.remove(e)
                    running[pool.submit(fn, e[1])] = (pool, e[0])

        feed()
        if more is not None:
            queue += list(more().items())
            feed()
        while running:
            finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for fut in finished:
                done(running.pop(fut)[1], fut.result())
            feed()
        return sum(n for _, n in self._pools)


def render_pages(jobs: list, *, pool: PagePool | None = None, cache_dir=None,
                 progress: Callable[[int, int], None] | None = None,
                 rest: Callable[[], dict] | None = None) -> tuple[list, dict]:
    """Every job as a one-page PDF, in order, and what was done.

    Parameters
    ----------
    jobs : list of PageJob or None
        The pages; None for a page that ``rest`` gives.
    pool : PagePool, optional
        Where pages are drawn (default: in this process).
    cache_dir : path-like, optional
        Page cache folder (None: no cache).
    progress : callable, optional
        ``progress(done, total)`` after each page (cached pages included).
    rest : callable, optional
        ``rest() -> {index: PageJob}``: the pages that are None in ``jobs``, asked for once
        the others are with the workers, so that what they show is computed while those are
        drawn.

    Returns
    -------
    (list of bytes, dict)
        The pages, and ``{"drawn", "reused", "workers"}``.
    """
    cache = Path(cache_dir) if cache_dir is not None else None
    salt = code_salt()
    keys: dict = {}
    out: list = [None] * len(jobs)
    count = 0
    drawn = 0

    def finished(i, data, fresh):
        nonlocal count, drawn
        out[i] = data
        if fresh:
            _store(cache, keys[i], data)
            drawn += 1
        count += 1
        if progress is not None:
            progress(count, len(jobs))

    def todo(given: dict) -> dict:
        """The given jobs that are not in the cache (the others are finished)."""
        left = {}
        for i, job in given.items():
            keys[i] = page_key(job, salt)
            data = _cached(cache, keys[i])
            if data is None:
                left[i] = job
            else:
                finished(i, data, False)
        return left

    def later() -> dict:
        assert rest is not None
        given = rest()
        if sorted(given) != [i for i, j in enumerate(jobs) if j is None]:
            raise ValueError("rest() must give exactly the pages that are None in jobs")
        return todo(given)

    pool = pool or PagePool(1)
    now = todo({i: j for i, j in enumerate(jobs) if j is not None})
    used = pool.map(render_pdf, now, lambda i, data: finished(i, data, True),
                    first=[i for i, j in now.items() if j.spec.fn in pool.first_pages],
                    more=later if rest is not None else None)
    _prune(cache, set(keys.values()))
    return out, {"drawn": drawn, "reused": len(jobs) - drawn,
                 "workers": used if drawn else 0}
