"""Faults that used to crash momsafe or lose finished work, simulated in this process: a full
disk, unreadable inputs, a dying worker, a damaged store, outputs around the raw tree, devices
and FIFOs as outputs, temporary files of killed runs, the output folder's lock.

The same faults for real (a full tmpfs, an unprivileged reader, a killed main process, two
runs at once, the BLAS thread count) are in ``test_faults_processes.py``.
"""

from __future__ import annotations

import builtins
import errno
import io
import json
import os
import shutil
import signal
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from study_helpers import copy_project, small_project

from momsafe_cli.atomic import atomic_path, is_temp_name, remove_temp_files, write_text_atomic
from momsafe_cli.cli import cli
from momsafe_cli.errors import DiskFullError, InputError, RunLockedError
from momsafe_cli.pipeline import lock as lock_module
from momsafe_cli.pipeline import runner
from momsafe_cli.pipeline.executor import WORKER_DIED, Executor
from momsafe_cli.pipeline.lock import LOCK_FILE, read_holder, run_lock
from momsafe_cli.pipeline.spec import load_spec

REPO = Path(__file__).resolve().parents[1]


def _project(tmp_path, subjects=("S01", "S02"), cases=("adjust",), report=False, raw="data/raw",
             name="small", report_output=None):
    return small_project(tmp_path, subjects, cases, report=report, raw=raw, name=name,
                         report_output=report_output)


def _run(spec, out, force=False):
    with Executor("local", 1) as ex:
        return runner.run(load_spec(spec), out, ex, force=force)


def _statuses(report):
    return {it.id: it.status for it in report.items}


def _files(out: Path) -> dict:
    """Every file under ``out`` but the run's bookkeeping -> its bytes."""
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and p.name not in ("pipeline.json", "lock", "failures.json")}


def _one_error_line(output: str) -> str:
    assert "Traceback" not in output, output
    lines = [x for x in output.splitlines() if x.startswith("Error:")]
    assert len(lines) == 1, output
    return lines[0]


# ----------------------------------------------------------------------------- full disk

def _full_disk_for(monkeypatch, marker: str):
    """Writes of temporary files whose path contains ``marker`` fail with ENOSPC."""
    real = Path.write_text

    def write_text(self, *args, **kwargs):
        if marker in str(self) and is_temp_name(self.name):
            raise OSError(errno.ENOSPC, "No space left on device", str(self))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", write_text)


def test_full_disk_stops_the_run_in_one_line_and_it_resumes(tmp_path, monkeypatch):
    root, spec = _project(tmp_path)
    out = (root / "out").resolve()
    with monkeypatch.context() as m:
        _full_disk_for(m, "S02/.fit.json.")
        result = CliRunner().invoke(cli, ["run", str(spec), "--out-dir", str(out)])
    assert result.exit_code == 1, result.output
    line = _one_error_line(result.output)
    assert f"{out / 'fits/S02/fit.json'}: no space left on device" in line
    assert "run again" in line
    # The run stopped there: nothing after it ran, nothing finished was lost or left half done.
    assert (out / ".momsafe/stamps/fit/S01.json").is_file()
    assert (out / "fits/S01/fit.json").is_file()
    assert not (out / "sims").exists()
    assert not [p for p in out.rglob("*") if is_temp_name(p.name)]
    resumed = _statuses(_run(spec, out))
    assert resumed["fit/S01"] == "reused" and resumed["ingest/store"] == "reused"
    assert resumed["fit/S02"] == "ran" and resumed["simulate/S02/adjust"] == "ran"
    assert "failed" not in resumed.values() and "skipped" not in resumed.values()


@pytest.fixture(scope="module")
def finished_pair(tmp_path_factory):
    """A finished run of S01 and S02 (adjust, no report): where the tests that fault a later
    run start from, each on a :func:`_copy_finished` of it."""
    root, spec = _project(tmp_path_factory.mktemp("pair"))
    assert not _run(spec, root / "out").failures
    return root, spec


def _copy_finished(finished, tmp_path):
    """A writable copy at ``tmp_path/proj`` (where ``_project`` puts a project)."""
    root, spec = finished
    return copy_project(root, spec, tmp_path / root.name)


def test_full_disk_during_a_forced_rerun_loses_nothing(finished_pair, tmp_path, monkeypatch):
    root, spec = _copy_finished(finished_pair, tmp_path)
    out = root / "out"
    before = _files(out)
    with monkeypatch.context() as m:
        _full_disk_for(m, "S01/.fit.json.")
        with pytest.raises(DiskFullError, match="fits/S01/fit.json: no space left"):
            _run(spec, out, force=True)
    assert _files(out) == before  # every output (and stamp) as it was
    assert set(_statuses(_run(spec, out)).values()) == {"reused"}


def test_atomic_write_on_a_full_disk_leaves_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "a.json"
    target.write_text("old")
    real = io.open

    def full(file, mode="r", *args, **kwargs):
        fh = real(file, mode, *args, **kwargs)
        if "w" in mode and is_temp_name(Path(file).name):
            fh.close()
            raise OSError(errno.ENOSPC, "No space left on device")
        return fh

    monkeypatch.setattr(io, "open", full)
    with pytest.raises(DiskFullError) as info:
        write_text_atomic(target, "new")
    assert isinstance(info.value, OSError) and info.value.errno == errno.ENOSPC
    assert str(info.value) == f"{target}: no space left on device"
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["a.json"]


# ----------------------------------------------------------------------------- dying worker

def _kill_self_if(flag: bool) -> int:
    if flag:
        os.kill(os.getpid(), signal.SIGKILL)
    return 7


def test_a_worker_that_dies_fails_its_items_and_the_pool_recovers():
    with Executor("local", 2) as ex:
        first = ex.map(_kill_self_if, [(False,), (True,), (False,)])
        assert any(not o.ok and o.error == WORKER_DIED for o in first)
        assert all(o.ok and o.value == 7 for o in first if o.ok)
        again = ex.map(_kill_self_if, [(False,), (False,)])
    assert [o.value for o in again] == [7, 7]


# ----------------------------------------------------------------------------- damaged store

@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished run of one subject with its report."""
    tmp = tmp_path_factory.mktemp("finished")
    root, spec = _project(tmp, subjects=("S01",), report=True)
    out = root / "out"
    _run(spec, out)
    return root, spec, out


def test_a_damaged_store_momsafe_wrote_is_rebuilt_and_nothing_else_reruns(finished, tmp_path):
    _, spec, reference = finished
    out = tmp_path / "out"
    shutil.copytree(reference, out, copy_function=shutil.copy2)  # times kept: up to date
    out.joinpath("small.pdf").unlink()  # this copy's report: built once, then reused
    _run(spec, out)
    before = _files(out)
    (out / "store.h5").write_bytes(os.urandom(4096))
    result = CliRunner().invoke(cli, ["run", str(spec), "--out-dir", str(out)])
    assert result.exit_code == 0, result.output
    assert set(_statuses(_run(spec, out)).values()) == {"reused"}  # rebuilt: up to date
    after = _files(out)
    assert after.keys() == before.keys()
    changed = {k for k in after if after[k] != before[k]}
    assert changed <= {"store.h5", ".momsafe/stamps/ingest/store.json"}  # the store alone
    from momsafe_cli.store import read_store

    assert [s.subject_id for s in read_store(out / "store.h5")] == ["S01"]


def test_a_store_momsafe_did_not_write_is_refused_and_good_outputs_stay(finished, tmp_path):
    _, spec, reference = finished
    out = tmp_path / "out"
    shutil.copytree(reference, out, copy_function=shutil.copy2)
    out.joinpath("small.pdf").unlink()
    _run(spec, out)
    before = _files(out)
    (out / ".momsafe/stamps/ingest/store.json").unlink()  # no record that momsafe wrote it
    (out / "store.h5").write_text("my own notes")
    with pytest.raises(InputError, match="store.h5: exists and momsafe did not write it .*"
                                         "--force to take it over"):
        _run(spec, out)      # refused before anything runs (tests/test_foreign_outputs.py)
    assert (out / "store.h5").read_text() == "my own notes"
    after = _files(out)
    for name, data in before.items():
        if name not in ("store.h5", ".momsafe/stamps/ingest/store.json"):
            assert after.get(name) == data, name  # fits, simulations, the report: kept
    report = _run(spec, out, force=True)            # taken over
    assert _statuses(report)["ingest/store"] == "ran"
    assert (out / "store.h5").read_bytes()[:4] == b"\x89HDF"


# ----------------------------------------------------------------------------- unreadable inputs

def _unreadable(monkeypatch, *paths: Path):
    """Opening (or listing) any of ``paths`` fails with EACCES, as for chmod 000 (the tests
    run as root, where chmod does not deny)."""
    denied = {str(p.resolve()) for p in paths}
    real_open, real_listdir = builtins.open, os.listdir

    def check(file):
        if isinstance(file, (str, os.PathLike)) and str(Path(file).resolve()) in denied:
            raise PermissionError(errno.EACCES, "Permission denied", os.fspath(file))

    def opener(file, *args, **kwargs):
        check(file)
        return real_open(file, *args, **kwargs)

    def listdir(path="."):
        check(path)
        return real_listdir(path)

    monkeypatch.setattr(builtins, "open", opener)
    monkeypatch.setattr(io, "open", opener)
    monkeypatch.setattr(os, "listdir", listdir)


@pytest.mark.parametrize("what", ["file", "folder"])
def test_an_unreadable_subject_is_rejected_and_keeps_its_outputs(finished_pair, tmp_path,
                                                                monkeypatch, what):
    root, spec = _copy_finished(finished_pair, tmp_path)
    out = root / "out"
    kept = {k: v for k, v in _files(out).items() if "S02" in k}
    csv = sorted((root / "data/raw/S02").glob("*.csv"))[0]
    with monkeypatch.context() as m:
        _unreadable(m, csv if what == "file" else csv.parent)
        plan = {it.id: it.decision.reason for it in runner.status(load_spec(spec), out).items}
        report = _run(spec, out)
    name = f"S02/{csv.name}" if what == "file" else "S02/"
    assert plan["fit/S02"] == f"input {name} cannot be read"
    assert plan["fit/S01"] == "up to date"
    statuses = _statuses(report)
    assert statuses["fit/S02"] == "skipped" and statuses["fit/S01"] == "reused"
    message = next(it.message for it in report.items if it.id == "fit/S02")
    assert "cannot read: permission denied" in message
    assert str(csv if what == "file" else csv.parent) in message
    assert {k: v for k, v in _files(out).items() if "S02" in k} == kept  # nothing lost
    again = _statuses(_run(spec, out))  # readable again: reused, not recomputed
    assert again["fit/S02"] == "reused" and again["simulate/S02/adjust"] == "reused"


def test_unreadable_files_are_one_line_in_ingest_and_fit(tmp_path, monkeypatch):
    root, _ = _project(tmp_path)
    raw = root / "data/raw"
    csv = sorted((raw / "S02").glob("*.csv"))[0]
    _unreadable(monkeypatch, csv)
    result = CliRunner().invoke(cli, ["ingest", str(raw), "-o", str(tmp_path / "store.h5")])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert f"{csv}: cannot read: permission denied" in result.output
    assert (tmp_path / "store.h5").is_file()  # the readable subject is written
    result = CliRunner().invoke(cli, ["fit", str(raw), "--out-dir", str(tmp_path / "fits")])
    assert result.exit_code == 2 and "Traceback" not in result.output, result.output
    assert f"{csv}: cannot read: permission denied" in result.output
    assert (tmp_path / "fits/S01/fit.json").is_file()
    # An unreadable store (an input the library does not name): one line, exit 2.
    _unreadable(monkeypatch, csv, tmp_path / "store.h5")
    result = CliRunner().invoke(cli, ["fit", str(tmp_path / "store.h5")])
    assert result.exit_code == 2, result.output
    assert _one_error_line(result.output).endswith("store.h5: permission denied")


# ----------------------------------------------------------------------------- outputs and raw

def test_an_output_folder_around_the_raw_tree_is_refused(tmp_path):
    root, spec = _project(tmp_path)
    raw = root / "data/raw"
    # What the old start-up cleanup deleted: a file of momsafe's temporary pattern in raw data.
    decoy = raw / "S01" / ".notes.txt.0a1b2c3d.tmp"
    decoy.write_text("a lab note")
    for out in (root / "data", raw, root):
        result = CliRunner().invoke(cli, ["run", str(spec), "--out-dir", str(out)])
        assert result.exit_code == 2, (out, result.output)
        assert "raw data" in _one_error_line(result.output)
    spec.write_text(spec.read_text().replace('name = "small"', 'name = ".."'))
    result = CliRunner().invoke(cli, ["run", str(spec)])
    assert result.exit_code == 2, result.output
    assert "[pipeline] name must be a file name" in _one_error_line(result.output)
    assert decoy.read_text() == "a lab note"
    assert not (root / "data/store.h5").exists() and not (root / "store.h5").exists()
    assert not (root / ".momsafe").exists() and not (root / "data/.momsafe").exists()


def test_raw_data_under_another_name_is_protected_too(tmp_path):
    root, spec = _project(tmp_path, raw="lab/exports")
    result = CliRunner().invoke(cli, ["run", str(spec), "--out-dir",
                                      str(root / "lab/exports/out")])
    assert result.exit_code == 2 and "inside the raw data" in result.output, result.output
    result = CliRunner().invoke(cli, ["run", str(spec), "--out-dir", str(root / "lab")])
    assert result.exit_code == 2 and "contains the raw data" in result.output, result.output
    result = CliRunner().invoke(cli, ["run", str(spec), "--out-dir", str(root / "out"),
                                      "--report", str(root / "lab/exports/r.pdf")])
    assert result.exit_code == 2 and "report would be written inside" in result.output
    assert not list((root / "lab").rglob("*.pdf")) and not (root / "out").exists()


def test_only_momsafe_temporary_files_of_its_own_outputs_are_cleaned(tmp_path):
    root, spec = _project(tmp_path, subjects=("S01",), report=True,
                          report_output="reports/small.pdf")
    out = root / "out"
    reports = root / "reports"
    stale = [reports / ".small.pdf.0a1b2c3d.pdf.tmp",       # killed runs of this report
             reports / ".small.summary.json.ab12cd34.tmp",
             reports / ".small.summary.csv.x_9yz8w7.tmp",   # an older momsafe's names
             out / ".store.h5.0a1b2c3d.h5.tmp",
             out / "fits/S01/.fit.json.0a1b2c3d.tmp",
             out / "sims/S01/.none.h5.deadbeef.h5.tmp",     # a case no longer in the study
             out / ".momsafe/stamps/fit/.S01.json.0a1b2c3d.tmp"]
    kept = [reports / ".other.pdf.0a1b2c3d.pdf.tmp",        # another report's
            reports / ".small.pdf.tmp",                     # not the pattern
            reports / "notes.tmp",
            out / ".notes.md.0a1b2c3d.tmp",                 # not an output of this run
            out / "mine/.draft.txt.0a1b2c3d.tmp"]           # a folder momsafe does not own
    for p in stale + kept:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("x")
    report = _run(spec, out)
    assert not report.failures
    assert [p for p in stale if p.exists()] == []
    assert [p for p in kept if not p.exists()] == []
    assert (reports / "small.pdf").is_file()


def test_temp_names_are_recognised_exactly(tmp_path):
    with atomic_path(tmp_path / "map.pdf", suffix=".pdf") as tmp:
        assert is_temp_name(tmp.name, "map.pdf") and tmp.name.endswith(".pdf.tmp")
        assert tmp.parent == tmp_path.resolve()
        tmp.write_text("x")
    assert is_temp_name(".store.h5.0a1b2c3d.h5.tmp") and is_temp_name(".a.json.0a1b2c3d.tmp")
    assert not is_temp_name(".a.json.tmp") and not is_temp_name("a.json.0a1b2c3d.tmp")
    assert not is_temp_name(".a.json.0a1b2c3d.tmp", "b.json")
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere/.x.json.0a1b2c3d.tmp").write_text("x")
    (tmp_path / "walked/sub").mkdir(parents=True)
    (tmp_path / "walked/sub/.y.json.0a1b2c3d.tmp").write_text("x")
    (tmp_path / "walked/link").symlink_to(tmp_path / "elsewhere")
    assert remove_temp_files(tmp_path / "walked", recursive=True) == 1  # links not followed
    assert (tmp_path / "elsewhere/.x.json.0a1b2c3d.tmp").exists()


# ----------------------------------------------------------------------------- devices, FIFOs

def test_outputs_refuse_what_is_not_a_regular_file(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    folder = tmp_path / "folder"
    folder.mkdir()
    targets = {fifo: "a FIFO", folder: "a folder"}
    device = tmp_path / "null"
    try:
        os.mknod(device, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        targets[device] = "a device"
    except (PermissionError, OSError):
        pass  # no CAP_MKNOD here: the FIFO and the folder still show the check
    for target, kind in targets.items():
        before = os.stat(target)
        for suffix in (None, ".h5.tmp"):
            with pytest.raises(InputError, match=f"is {kind}, not a regular file"):
                with atomic_path(target, suffix=suffix) as tmp:
                    tmp.write_text("data")
        after = os.stat(target)
        assert (after.st_ino, after.st_mode) == (before.st_ino, before.st_mode)
    assert sorted(os.listdir(tmp_path)) == sorted(p.name for p in targets)  # no temp left
    result = CliRunner().invoke(cli, ["criteria", "--energy", "1.25", "--velocity", "0.25",
                                      "-o", str(fifo)])
    assert result.exit_code == 2, result.output
    assert _one_error_line(result.output).endswith(
        "fifo: is a FIFO, not a regular file; refusing to replace it (give a file name)")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


# ----------------------------------------------------------------------------- the lock

def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_lock_left_by_a_dead_run_is_taken_over(tmp_path):
    path = tmp_path / LOCK_FILE
    path.parent.mkdir(parents=True)
    dead = {"pid": _dead_pid(), "host": socket.gethostname(), "started": "2026-01-01T00:00:00"}
    path.write_text(json.dumps(dead))
    with run_lock(tmp_path, wait=False):
        assert read_holder(path)["pid"] == os.getpid()
    assert read_holder(path) is None  # released: nobody named


def test_without_fcntl_a_live_holder_blocks_and_a_dead_one_is_taken_over(tmp_path,
                                                                          monkeypatch):
    monkeypatch.setattr(lock_module, "fcntl", None)
    path = tmp_path / LOCK_FILE
    path.parent.mkdir(parents=True)
    me = {"pid": os.getpid(), "host": socket.gethostname(), "started": "now"}
    path.write_text(json.dumps(me))  # a live holder (this process, as another run)
    with pytest.raises(RunLockedError, match=f"in use by momsafe run PID {os.getpid()}"):
        with run_lock(tmp_path, wait=False):
            pass
    path.write_text(json.dumps({**me, "pid": _dead_pid()}))
    with run_lock(tmp_path, wait=False):
        assert read_holder(path)["pid"] == os.getpid()
        with pytest.raises(RunLockedError):
            with run_lock(tmp_path, wait=False):
                pass
    assert not path.exists()


def test_a_file_system_without_flock_falls_back_to_the_exclusive_file(tmp_path,
                                                                      monkeypatch):
    def no_flock(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(lock_module.fcntl, "flock", no_flock)
    with run_lock(tmp_path, wait=False):
        assert read_holder(tmp_path / LOCK_FILE)["pid"] == os.getpid()
        with pytest.raises(RunLockedError):
            with run_lock(tmp_path, wait=False):
                pass
    assert not (tmp_path / LOCK_FILE).exists()


def test_a_held_output_folder_is_refused_with_no_wait(tmp_path):
    root, spec = _project(tmp_path, subjects=("S01",))
    out = root / "out"
    with run_lock(out):
        result = CliRunner().invoke(cli, ["run", str(spec), "--out-dir", str(out),
                                          "--no-wait"])
        assert result.exit_code == 1, result.output
        assert f"in use by momsafe run PID {os.getpid()}" in _one_error_line(result.output)
        # Reading what a run would do needs no lock.
        result = CliRunner().invoke(cli, ["status", str(spec), "--out-dir", str(out)])
        assert result.exit_code == 0 and "no previous run" in result.output
    assert not (out / "fits").exists()
