"""What lets the report's page workers start by fork (momsafe_cli/report/render.py forks only
from a process with one thread, else spawns: every worker then imports anew, seconds per
report): the threads a ``momsafe run`` leaves before its report stage."""

from __future__ import annotations

import os
import threading

from momsafe_cli.cli.options import progress_bar
from momsafe_cli.pipeline.executor import Executor


def _square(x):
    return x * x, os.getpid()


def test_a_progress_bar_starts_no_thread():
    before = set(threading.enumerate())
    with progress_bar(total=3, desc="test") as bar:
        bar.update(3)
    assert set(threading.enumerate()) <= before   # tqdm's monitor would outlive the bar


def test_a_released_pool_leaves_no_thread_and_restarts_when_needed():
    before = set(threading.enumerate())
    with Executor("local", 2) as ex:
        first = ex.map(_square, [(2,), (3,)])
        assert set(threading.enumerate()) > before          # the pool's own threads
        ex.release()
        assert set(threading.enumerate()) <= before
        again = ex.map(_square, [(4,), (5,)])
    assert [o.value[0] for o in first + again] == [4, 9, 16, 25]
    assert {o.value[1] for o in first + again} != {os.getpid()}   # in worker processes


def _parent(_item):
    return os.getppid()


def test_with_a_second_thread_page_workers_come_from_a_fork_server():
    """Not spawned (each importing matplotlib anew), not forked from a process with threads:
    forked by a server that has imported what they need."""
    from momsafe_cli.report.render import PagePool

    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        got: dict = {}
        with PagePool(2, eager=True) as pool:
            assert pool._context.get_start_method() == "forkserver"
            pool.map(_parent, {0: None, 1: None, 2: None}, got.__setitem__)
    finally:
        stop.set()
        other.join()
    assert len(got) == 3 and os.getpid() not in got.values()   # the server is their parent
