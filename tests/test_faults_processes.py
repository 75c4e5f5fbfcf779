"""The faults of ``test_faults.py`` for real, with separate processes: a full tmpfs, an
unprivileged reader, a killed main process with live pool workers, two runs on one output
folder, and results that must not depend on the BLAS thread count.

Each test skips (saying why) where the machine cannot stage the fault: mounting a tmpfs needs
root; dropping the right to read any file needs ``setpriv`` as root (or a non-root user).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from study_helpers import small_project

from momsafe_cli.cli import cli

#: Every test here runs momsafe as real processes (a tmpfs, signals, another user, Dask).
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _env(**extra) -> dict:
    """The environment of a momsafe process: this checkout first, no BLAS thread settings (the
    library must set them itself)."""
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARS}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.update(extra)
    return env


def _momsafe(*args, prefix=(), **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([*prefix, sys.executable, "-m", "momsafe_cli", *map(str, args)],
                          env=_env(), capture_output=True, text=True, timeout=600, **kwargs)


def _start(*args, output=subprocess.PIPE) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "momsafe_cli", *map(str, args)], env=_env(),
                            stdout=output, stderr=output, text=True)


def _project(tmp_path, subjects=("S01", "S02"), cases=("adjust",)):
    return small_project(tmp_path, subjects, cases)


def _statuses(stdout: str) -> dict:
    return {it["id"]: it["status"] for it in json.loads(stdout)["items"]}


def _one_error_line(err: str) -> str:
    for bad in ("Traceback", "Segmentation", "BrokenProcessPool", "Exception ignored"):
        assert bad not in err, err
    lines = [x for x in err.splitlines() if x.startswith("Error:")]
    assert len(lines) == 1, err
    return lines[0]


# ----------------------------------------------------------------------------- full disk

@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs: room for the store and the fits, not for the first simulation's file."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(disk)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def test_a_full_disk_is_one_line_and_the_run_resumes_once_space_is_freed(tmp_path, small_disk):
    root, spec = _project(tmp_path)
    out = small_disk / "out"
    for workers in (1, 2):
        done = _momsafe("run", spec, "--out-dir", out, "--workers", workers)
        assert done.returncode == 1, (workers, done.returncode, done.stderr)
        line = _one_error_line(done.stderr)
        assert "no space left on device" in line and str(out / "sims") in line, line
    assert (out / ".momsafe/stamps/fit/S02.json").is_file()  # the fits finished: kept
    assert not [p for p in out.rglob("*.tmp")]
    grown = subprocess.run(["mount", "-o", "remount,size=20m", str(small_disk)],
                           capture_output=True, text=True)
    assert grown.returncode == 0, grown.stderr
    done = _momsafe("run", spec, "--out-dir", out, "--json")
    assert done.returncode == 0, done.stderr
    statuses = _statuses(done.stdout)
    assert statuses["fit/S01"] == statuses["fit/S02"] == "reused"
    assert statuses["simulate/S01/adjust"] == statuses["simulate/S02/adjust"] == "ran"


# ----------------------------------------------------------------------------- unreadable files

def _unprivileged() -> tuple:
    """A command prefix under which chmod 000 denies reading, or skip."""
    if os.geteuid() != 0:
        return ()
    setpriv = shutil.which("setpriv")
    prefix = (setpriv, "--bounding-set=-dac_override,-dac_read_search") if setpriv else ()
    if not prefix or subprocess.run([*prefix, "true"], capture_output=True).returncode != 0:
        pytest.skip("as root, chmod 000 denies nothing without setpriv to drop the capability")
    return prefix


def test_unreadable_files_and_folders_are_one_line_for_real(tmp_path):
    prefix = _unprivileged()
    root, spec = _project(tmp_path)
    raw = root / "data/raw"
    csv = sorted((raw / "S02").glob("*.csv"))[0]
    csv.chmod(0)
    try:
        done = _momsafe("ingest", raw, "-o", tmp_path / "store.h5", prefix=prefix)
        assert done.returncode == 2, done.stderr
        assert f"{csv}: cannot read: permission denied" in done.stderr
        _one_error_line(done.stderr)
        done = _momsafe("fit", raw, "--out-dir", tmp_path / "fits", prefix=prefix)
        assert done.returncode == 2, done.stderr
        _one_error_line(done.stderr)
        assert (tmp_path / "fits/S01/fit.json").is_file()
        out = tmp_path / "out"
        done = _momsafe("run", spec, "--out-dir", out, "--json", prefix=prefix)
        assert done.returncode == 1, done.stderr
        _one_error_line(done.stderr)
        statuses = _statuses(done.stdout)
        assert statuses["fit/S01"] == "ran" and statuses["fit/S02"] == "skipped"
        csv.chmod(0o644)
        (raw / "S02").chmod(0)  # now the whole folder
        done = _momsafe("status", spec, "--out-dir", out, prefix=prefix)
        assert done.returncode == 0 and "input S02/ cannot be read" in done.stdout, done.stderr
        done = _momsafe("run", spec, "--out-dir", out, "--json", prefix=prefix)
        assert done.returncode == 1, done.stderr
        _one_error_line(done.stderr)
        assert _statuses(done.stdout)["fit/S02"] == "skipped"
        assert f"{raw / 'S02'}: cannot read: permission denied" in done.stdout
    finally:
        (raw / "S02").chmod(0o755)
        csv.chmod(0o644)


# ----------------------------------------------------------------------------- orphaned workers

def _children(pid: int) -> list[int]:
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat[stat.rindex(")") + 2:].split()[1]) == pid:
                found.append(int(entry))
    return found


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2:].split()[0] != "Z"  # a zombie is dead (not reaped yet)


def _kill_leaves_no_worker(proc, find, want: int, grace: float, what: str,
                           exact: bool = False) -> None:
    """Wait until ``find(proc.pid)`` lists ``want`` workers (``exact``: exactly so many),
    SIGKILL ``proc`` and assert that none of them outlives it by ``grace`` seconds (any left
    are killed after)."""
    workers: list[int] = []
    try:
        deadline = time.time() + 120
        while time.time() < deadline and len(workers) < want and proc.poll() is None:
            workers = find(proc.pid)
            time.sleep(0.02)
        assert (len(workers) == want if exact else len(workers) >= want), \
            f"{what} did not start ({proc.poll()})"
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.time() + grace
        while time.time() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.1)
        assert [w for w in workers if _alive(w)] == []
    finally:
        proc.kill()
        proc.wait()
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_pool_workers_exit_when_the_main_process_is_killed(tmp_path):
    root, spec = _project(tmp_path)
    # No pipes: a surviving worker would hold them open.
    proc = _start("run", spec, "--out-dir", tmp_path / "out", "--workers", "2",
                  output=subprocess.DEVNULL)
    _kill_leaves_no_worker(proc, _children, 2, 5, "the pool", exact=True)


_PARENT = """
import subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", sys.argv[1], str(__import__("os").getpid())])
print(child.pid, flush=True)
time.sleep(120)
"""
_WORKER = """
import sys, time
from momsafe_cli.pipeline import executor
executor._die_with_parent = lambda: False  # as where prctl is missing: the watchdog must do
executor._worker_init(int(sys.argv[1]))
time.sleep(120)
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_without_prctl_the_watchdog_ends_a_worker_whose_parent_died():
    parent = subprocess.Popen([sys.executable, "-c", _PARENT, _WORKER], env=_env(),
                              stdout=subprocess.PIPE, text=True)
    worker = int(parent.stdout.readline())
    try:
        time.sleep(0.5)  # the worker is up, watching
        assert _alive(worker)
        parent.kill()
        parent.wait()
        deadline = time.time() + 5
        while time.time() < deadline and _alive(worker):
            time.sleep(0.1)
        assert not _alive(worker)
    finally:
        parent.kill()
        parent.communicate()
        if _alive(worker):
            os.kill(worker, signal.SIGKILL)


# ----------------------------------------------------------------------------- two runs at once

def test_a_second_run_waits_for_the_first_and_reuses_its_work(tmp_path):
    root, spec = _project(tmp_path)
    out = tmp_path / "out"
    first = _start("run", spec, "--out-dir", out, "--json")
    lock = out / ".momsafe/lock"
    err2 = tmp_path / "second.err"
    try:
        deadline = time.time() + 60
        while time.time() < deadline and first.poll() is None and \
                f'"pid": {first.pid}' not in (lock.read_text() if lock.exists() else ""):
            time.sleep(0.01)
        os.kill(first.pid, signal.SIGSTOP)  # holding the lock, for as long as the test needs
        # Refused by a lock another process holds: asked from this one (the CLI in process).
        refused = CliRunner().invoke(cli, ["run", str(spec), "--out-dir", str(out),
                                           "--no-wait"])
        with open(err2, "w") as fh:
            second = subprocess.Popen([sys.executable, "-m", "momsafe_cli", "run", str(spec),
                                       "--out-dir", str(out), "--json"], env=_env(),
                                      stdout=subprocess.PIPE, stderr=fh, text=True)
        deadline = time.time() + 60
        while time.time() < deadline and "waiting" not in err2.read_text():
            time.sleep(0.05)
    finally:
        if first.poll() is None:
            os.kill(first.pid, signal.SIGCONT)
    out1, err1 = first.communicate(timeout=600)
    out2, _ = second.communicate(timeout=600)
    assert refused.exit_code == 1, refused.output
    assert f"in use by momsafe run PID {first.pid} on " in _one_error_line(refused.stderr)
    assert first.returncode == 0 and second.returncode == 0, (err1, err2.read_text())
    waited = err2.read_text()
    assert f"in use by momsafe run PID {first.pid}" in waited and "waiting" in waited
    assert set(_statuses(out1).values()) == {"ran"}
    assert set(_statuses(out2).values()) == {"reused"}  # it planned after the first finished
    assert lock.read_text() == ""  # released


# ----------------------------------------------------------------------------- BLAS threads

_FITS = """
import numpy  # first: this process's BLAS pool is sized before momsafe runs
import sys
from pathlib import Path

from momsafe_cli.pipeline.executor import Executor
from momsafe_cli.stages.fit import fit_task
from momsafe_cli.stages.ingest import ingest

if __name__ == "__main__":  # Dask's workers import this file again
    raw, out = Path(sys.argv[1]), Path(sys.argv[2])
    dirs = sorted(raw.iterdir())
    store = out / "store.h5"
    ingest([str(d) for d in dirs], str(store))
    for kind, workers in (("local", 1), ("local", 2), ("dask", 2)):
        with Executor(kind, workers) as ex:
            done = ex.map(fit_task, [(str(store), d.name, str(out / f"{kind}{workers}"), "ode",
                                      0, 0) for d in dirs])
        assert all(o.ok for o in done), [o.error for o in done]
"""


def test_fits_are_byte_identical_in_process_on_the_pool_and_on_dask(tmp_path):
    pytest.importorskip("dask.distributed")
    raw = tmp_path / "raw"
    for s in ("S03", "S04", "S05"):  # subjects whose fits move with the BLAS thread count
        shutil.copytree(REPO / "data" / "raw" / s, raw / s)
    script = tmp_path / "fits.py"
    script.write_text(_FITS)
    done = subprocess.run([sys.executable, str(script), str(raw), str(tmp_path)], env=_env(),
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr

    def fits(folder):
        docs = {}
        for p in sorted((tmp_path / folder).glob("*/fit.json")):
            doc = json.loads(p.read_text())
            doc.pop("elapsed_s", None)  # a timing
            docs[p.parent.name] = json.dumps(doc, sort_keys=True)
        return docs

    in_process = fits("local1")
    assert sorted(in_process) == ["S03", "S04", "S05"]
    assert fits("local2") == in_process
    assert fits("dask2") == in_process


# ----------------------------------------------------------------------------- page workers

def _descendants(pid: int) -> list[int]:
    found, todo = [], [pid]
    while todo:
        kids = _children(todo.pop())
        found += kids
        todo += kids
    return found


@pytest.fixture(scope="module")
def report_run(tmp_path_factory):
    """A finished small run with its report (built in this process): (its folder, its PDF)."""
    root, spec = small_project(tmp_path_factory.mktemp("pages"), report=True)
    out = root / "out"
    done = CliRunner().invoke(cli, ["run", str(spec), "--out-dir", str(out)])
    assert done.exit_code == 0, done.output
    return out, out / "small.pdf"


#: ``momsafe report RUN`` from a process with a second thread: its page workers come from a
#: fork server (momsafe_cli/report/render.py), children of the server, not of this process.
_WITH_A_THREAD = """
import sys, threading
threading.Thread(target=threading.Event().wait, daemon=True).start()
from momsafe_cli.cli import cli
cli(["report", *sys.argv[1:]])
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
@pytest.mark.parametrize("start", ["fork", "forkserver"])
def test_page_workers_exit_when_the_report_is_killed(report_run, tmp_path, monkeypatch, start):
    from conftest import PAGE_WORKERS

    from momsafe_cli.report import render

    monkeypatch.setattr(render, "MAX_WORKERS", PAGE_WORKERS)   # the library's default
    n = render.worker_count(None)
    if n < 2:
        pytest.skip("one CPU: the pages are drawn in the main process")
    run = tmp_path / report_run[0].name
    shutil.copytree(report_run[0], run, copy_function=shutil.copy2)
    shutil.rmtree(run / render.CACHE_DIR)          # every page to draw, by the workers
    (run / report_run[1].name).unlink()
    head = ([sys.executable, "-m", "momsafe_cli", "report"] if start == "fork"
            else [sys.executable, "-c", _WITH_A_THREAD])
    proc = subprocess.Popen([*head, str(run)], env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)   # no pipes: a survivor holds them
    # every worker started (fork server: the server and its workers), pages being drawn
    _kill_leaves_no_worker(proc, _descendants, n + (start == "forkserver"), 10,
                           "the page workers")
