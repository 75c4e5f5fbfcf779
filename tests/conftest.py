"""Fixtures shared by several test modules, and the suite's BLAS threads."""

from __future__ import annotations

import fcntl
import os
import pickle
from pathlib import Path

# One BLAS thread, set before numpy loads (no test module has imported it yet).  The tissue
# fits' least squares are small (5 parameters), where OpenBLAS's thread pool costs more than it
# gains, the more so on a loaded machine.  The subprocesses and Dask workers the tests start
# inherit it, so results compared across processes come from one setting.  An explicit
# setting is kept.
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import pytest  # noqa: E402 (after the BLAS setting above)
from study_helpers import make_study, run_study  # noqa: E402

from momsafe_cli.report import render  # noqa: E402

STUDY_TITLE = "Test study"


#: The library's default cap on a report's page workers (momsafe_cli.report.render), read
#: before ``_report_pages_in_process`` lowers it.
PAGE_WORKERS = render.MAX_WORKERS


@pytest.fixture(scope="session", autouse=True)
def _report_pages_in_process():
    """Reports built without naming their page workers (a pipeline's report item, `momsafe
    report`) draw their pages in the test process: each such build would fork two workers
    (spawn them, once the process has a thread, as after a Dask client) that import matplotlib
    and the report's modules again for a few pages, 1-3 s of CPU a build.

    The page pool is what is tested in the shared study's run (``study``, built with the
    library's default: its pages drawn by two forked workers, compared byte for byte with a
    fresh build in one process by test_report.py::test_same_inputs_same_summary); a test that
    names ``workers`` gets them.
    """
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(render, "MAX_WORKERS", 1)
        yield


@pytest.fixture(scope="session", autouse=True)
def _compile_notice_said():
    """In-process commands do not print the first-compile notice (on a fresh machine the
    compiled core's cache is cold for whichever test of a worker runs first, and click's test
    runner mixes stderr into the output a test parses as JSON): the notice is tested on its
    own, in fresh processes, by test_cli_ux.py."""
    from momsafe_cli.sim import closed_loop

    closed_loop._compile_checked.set()
    closed_loop._chain_compile_checked.set()
    yield


def _build_study(root: Path):
    # Named as the report tests title their own build of it: the two summaries must match.
    # Its report is drawn by the page pool, as `momsafe run` does (see above).
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(render, "MAX_WORKERS", PAGE_WORKERS)
        study = run_study(make_study(root / "proj", name=STUDY_TITLE))
    assert study.name == STUDY_TITLE
    assert not study.first.failures, [(it.id, it.message) for it in study.first.failures]
    return study


@pytest.fixture(scope="session")
def study(tmp_path_factory):
    """The bundled study (pipelines/upper_arm_validation.toml) on S01 and S02 — ingest, fit,
    the upper-arm criterion, the five cases, a 4 x 4 map and the report — run cold once for
    the whole test run: when the suite runs on several worker processes (pytest-xdist), the
    first that needs it builds it under a lock file in their common temporary folder and the
    others wait for it and read the same one.

    Shared by every test that only reads a finished run: do not change it (work on a
    ``study_helpers.copy_study`` of it, which waits for a run in progress on it).
    """
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return _build_study(tmp_path_factory.mktemp("study"))
    shared = tmp_path_factory.getbasetemp().parent / "shared-study"
    shared.mkdir(exist_ok=True)
    done = shared / "study.pickle"      # written last: the study is complete when it exists
    with open(shared / "build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)   # released when the file closes (or the worker dies)
        if not done.exists():
            built = _build_study(shared)
            tmp = done.with_suffix(".tmp")
            tmp.write_bytes(pickle.dumps(built))
            tmp.replace(done)
    return pickle.loads(done.read_bytes())


#: The test files that take longest (a finished study, subprocesses or many simulations each),
#: about longest first.  They run first, so that the workers of a parallel run (pytest-xdist,
#: one file per worker at a time, in this order: ``--no-loadscope-reorder`` in pyproject.toml)
#: end together instead of one finishing a long file alone; the order of the tests within a
#: file is kept.  The second worker starts on a file that does
#: not need the study, which the first builds meanwhile (test_pipeline_run.py would wait).
LONGEST_FIRST = ("test_report.py", "test_faults_processes.py", "test_pipeline_run.py",
                 "test_map.py", "test_ingest_exports.py", "test_subjects.py", "test_faults.py",
                 "test_pipeline_sources.py", "test_sim_closed_loop.py")


#: Fixtures that make a test slow (the finished study: ~10 s a process; a Dask cluster): a test
#: that uses one, directly or through another fixture, is marked ``slow``, so that
#: ``-m "not slow"`` is a quick loop without anyone keeping a list.
SLOW_FIXTURES = frozenset({"study", "dask_executor"})


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: order kept
    for item in items:
        if SLOW_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)
