"""momsafe run end to end on a small study: caching, reasons, isolation, resume, executors."""

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from study_helpers import copy_project, copy_study, small_project

from momsafe_cli.cli import cli
from momsafe_cli.layout import report_summary_paths
from momsafe_cli.pipeline import runner
from momsafe_cli.pipeline.executor import Executor
from momsafe_cli.pipeline.spec import load_spec

REPO = Path(__file__).resolve().parents[1]
VOLATILE = {"elapsed_s", "wall_time_s"}  # timings: the only fields allowed to differ


def _project(tmp_path, subjects=("S01", "S02"), extra="", report=False):
    return small_project(tmp_path, subjects, extra=extra, report=report)


def _run(spec, out, workers=1, kind="local", force=False):
    with Executor(kind, workers) as ex:
        return runner.run(load_spec(spec), out, ex, force=force)


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _results(out: Path) -> dict:
    """Every JSON and CSV result under ``out`` (not stamps), timings removed."""
    found = {}
    for p in sorted(out.rglob("*")):
        rel = str(p.relative_to(out))
        if rel.startswith(".momsafe") or p.name == "pipeline.json":
            continue
        if p.suffix == ".json":
            found[rel] = _strip(json.loads(p.read_text()))
        elif p.suffix == ".csv":
            found[rel] = p.read_text()
    return found


def _statuses(report):
    return {it.id: it.status for it in report.items}


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A two-subject, two-case study with L_index given directly and no report: the serial
    reference the executors are compared with (the report item always runs in the main
    process and writes outside OUT, so it was never part of that comparison)."""
    tmp = tmp_path_factory.mktemp("small")
    root, spec = _project(tmp)
    out = root / "out"
    first = _run(spec, out)
    return root, spec, out, first


def test_cold_run_runs_every_item(study, small):
    """The shared study (conftest.py) ran cold with its report; ``small`` gave L_index directly."""
    first = study.first
    assert set(_statuses(first).values()) == {"ran"}
    assert first.report_path.is_file()
    summary = json.loads(report_summary_paths(first.report_path)[0].read_text())
    halving = [c for c in summary["checks"] if c["id"] == "convergence"]
    assert [c["subject"] for c in halving] == ["S01", "S02"]
    assert all(c["passed"] and 0 <= c["value"] < 0.01 for c in halving)
    assert not first.failures
    assert (study.out / "fits" / "S01" / "fit.json").is_file()
    _root, _spec, out, first = small
    assert set(_statuses(first).values()) == {"ran"} and not first.failures
    summary = json.loads((out / "sims" / "S02" / "adjust.json").read_text())
    assert summary["strategy"] == "adjust" and summary["L_index_Ns"] == [10.0, 10.0]
    crit = json.loads((out / "criteria.json").read_text())
    assert crit["L_index_Ns"] == [10.0, 10.0] and crit["source"] == "L_index given directly"


def test_warm_rerun_recomputes_nothing(study):
    """Run the shared study again in place: everything, the report too, is reused and only
    pipeline.json is rewritten (same content), so the study stays as it was."""
    spec, out = study.spec, study.out
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    again = _run(spec, out)
    assert set(_statuses(again).values()) == {"reused"}, \
        {it.id: it.decision.reason for it in again.items if it.status != "reused"}
    after = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    bookkeeping = {"pipeline.json", "lock"}  # the run's record and its lock (.momsafe/lock)
    changed = [p for p in after if before.get(p) != after[p] and p.name not in bookkeeping]
    assert changed == []


def test_changed_raw_file_reruns_only_that_subject_and_says_why(small, tmp_path):
    root, spec = copy_project(small[0], small[1], tmp_path / "proj")  # a finished run of it
    out = root / "out"
    csv = sorted((root / "data/raw/S02").glob("*.csv"))[0]
    lines = csv.read_text().splitlines()
    i = len(lines) // 2
    t, pos, force = lines[i].split(",")
    lines[i] = f"{t},{pos},{float(force) + 0.01:.4f}"
    csv.write_text("\n".join(lines) + "\n")

    plan = runner.status(load_spec(spec), out)
    why = {it.id: it.decision.reason for it in plan.items}
    assert why["ingest/store"] == f"input S02/{csv.name} changed"
    assert why["fit/S02"] == f"input S02/{csv.name} changed"
    assert why["fit/S01"] == "up to date"
    assert why["simulate/S02/adjust"] == "input fit/S02 changed"
    assert why["simulate/S01/none"] == "up to date"

    again = _statuses(_run(spec, out))
    assert again["fit/S02"] == "ran" and again["simulate/S02/none"] == "ran"
    assert again["fit/S01"] == "reused" and again["simulate/S01/adjust"] == "reused"

    forced = _run(spec, out, force=True)
    assert set(_statuses(forced).values()) == {"ran"}


@pytest.mark.slow
def test_bad_subject_is_isolated(tmp_path):
    root, spec = _project(tmp_path, report=True)
    bad = root / "data/raw/S09"
    shutil.copytree(root / "data/raw/S01", bad)
    toml = bad / "subject.toml"
    toml.write_text(toml.read_text().replace('subject_id = "S01"', 'subject_id = "S09"'))
    csv = sorted(bad.glob("*.csv"))[1]
    lines = csv.read_text().splitlines()
    lines[5] = lines[5].split(",")[0] + ",abc," + lines[5].split(",")[2]
    csv.write_text("\n".join(lines) + "\n")

    out = root / "out"
    result = CliRunner().invoke(cli, ["run", str(spec), "--out-dir", str(out)])
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    assert f"{csv.name}:6" in result.output  # the file and line of the bad cell
    assert "skipped fit/S09" in result.output.replace("  ", " ") or "fit/S09" in result.output
    assert (out / "sims/S01/adjust.json").is_file() and (out / "sims/S02/none.json").is_file()
    assert not (out / "fits/S09").exists()
    # The report covers the good subjects and lists the failed one: never hidden.
    summary = json.loads(report_summary_paths(out / "small.pdf")[0].read_text())
    assert summary["subjects"] == ["S01", "S02"]
    assert summary["verdict"]["all_passed"] is False
    assert summary["verdict"]["pipeline_failures"] >= 1
    assert any(f["id"] == "fit/S09" and csv.name in f["message"]
               for f in summary["pipeline_failures"])
    from pypdf import PdfReader

    verdict = PdfReader(out / "small.pdf").pages[1].extract_text()
    assert "Pipeline failures: not in this report" in verdict and "fit/S09" in verdict


def test_malformed_pipeline_file_is_named(tmp_path):
    root, spec = _project(tmp_path)
    spec.write_text("[fit]\nmodel = 'ode'\nbootstrap = -3\n")
    result = CliRunner().invoke(cli, ["run", str(spec)])
    assert result.exit_code == 2
    assert str(spec) in result.output and "[fit] bootstrap" in result.output
    assert "Traceback" not in result.output


def test_output_under_raw_data_is_refused(tmp_path):
    root, spec = _project(tmp_path)
    result = CliRunner().invoke(cli, ["run", str(spec), "-o", str(root / "data/raw/out")])
    assert result.exit_code == 2
    assert "refusing to write under data/raw" in result.output
    assert not (root / "data/raw/out").exists()


def test_dry_run_and_status_write_nothing(tmp_path):
    root, spec = _project(tmp_path)
    out = root / "out"
    result = CliRunner().invoke(cli, ["run", str(spec), "-o", str(out), "--dry-run"])
    assert result.exit_code == 0, result.output
    assert "fit/S01" in result.output and "no previous run" in result.output
    assert not out.exists()
    result = CliRunner().invoke(cli, ["status", str(spec), "-o", str(out), "--json"])
    doc = json.loads(result.stdout)
    assert {i["status"] for i in doc["items"]} == {"would run"}


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_results(small, tmp_path):
    """SIGKILL a `momsafe run` process once its first fit is stamped: the resumed run keeps
    that fit, leaves no temporary file and ends with the results of an uninterrupted run
    (``small``'s, same pipeline file: fit.json records the raw files' paths)."""
    _root, spec, reference_out, _ = small
    out = tmp_path / "out"  # same folder name as the reference: the results record it
    cmd = [sys.executable, "-m", "momsafe_cli", "run", str(spec), "-o", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    stamp = out / ".momsafe/stamps/fit/S01.json"
    while time.time() < deadline and not stamp.exists():
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "sims/S02/none.json").exists(), "the run finished before it was killed"
    resumed = _run(spec, out)
    statuses = _statuses(resumed)
    assert statuses["fit/S01"] == "reused"  # finished work is kept
    assert "ran" in statuses.values()        # and the rest was done now
    assert not list(out.rglob(".*.tmp"))
    assert _results(out) == _results(reference_out)


def test_sweep_chunks_and_monte_carlo_are_deterministic(tmp_path):
    sweep = """
[sweep]
l_index_Ns = [8.0, 12.0]
v_c_m_s = [0.2, 0.25]
monte_carlo = { samples = 2, seed = 3 }
chunk = 3
"""
    root, spec = _project(tmp_path, subjects=("S01",), extra=sweep)
    first = _run(spec, root / "a")
    assert not first.failures
    assert sum(1 for it in first.items if it.stage == "sweep") == 3  # 8 points in chunks of 3
    import pandas as pd

    frame = pd.read_csv(root / "a/sweep/summary.csv")
    assert len(frame) == 8
    assert set(frame["l_index_Ns"]) == {8.0, 12.0} and set(frame["mc"]) == {0, 1}
    # Larger limits let more momentum through before the adjustment engages.
    assert (frame.groupby("l_index_Ns")["peak_estimated_momentum_Ns"].max().diff().iloc[-1]
            > 0)
    _run(spec, root / "b", workers=2)
    assert (root / "b/sweep/summary.csv").read_text() == \
        (root / "a/sweep/summary.csv").read_text()


def test_monte_carlo_draws_follow_the_fit_uncertainty(study):
    import numpy as np

    from momsafe_cli.sim.inputs import draw_tissue

    # The shared study's fit of S01 (fit_subject's document, as the sweep reads it).
    fit = json.loads((study.out / "fits" / "S01" / "fit.json").read_text())
    names = ("gamma1", "gamma2", "gamma3", "c2", "c3")
    logs = np.log([draw_tissue(fit, seed).as_array() for seed in range(3000)])
    centre = np.log([fit["params"][n]["value"] for n in names])
    sigma = np.array([(np.log(fit["params"][n]["ci95"][1]) - np.log(fit["params"][n]["ci95"][0]))
                      / (2 * 1.96) for n in names])
    assert np.allclose(np.median(logs, axis=0), centre, atol=0.1 * sigma.max())
    assert np.allclose(logs.std(axis=0), sigma, rtol=0.1)
    assert np.allclose(np.corrcoef(logs.T), fit["correlation"], atol=0.06)
    assert draw_tissue(fit, 5) == draw_tissue(fit, 5)  # seeded


def test_subject_going_bad_after_a_good_run_keeps_the_report(study, tmp_path):
    """A subject that worked, then gets a bad file: its old outputs go, the report covers the
    others and lists it; nothing else is recomputed."""
    proj = copy_study(study, tmp_path / "proj")  # the good run
    spec, out = proj.spec, proj.out
    csv = sorted((proj.root / "data/raw/S02").glob("*.csv"))[0]
    csv.write_text(csv.read_text() + "not,a,number\n")
    report = _run(spec, out)
    status = _statuses(report)
    assert status[f"report/{proj.name}"] == "ran" and status["fit/S01"] == "reused"
    assert status["fit/S02"] == "skipped"
    assert not (out / "fits/S02").exists() and not (out / "sims/S02").exists()
    summary = json.loads(report_summary_paths(report.report_path)[0].read_text())
    assert summary["subjects"] == ["S01"]
    assert {f["id"] for f in summary["pipeline_failures"]} >= {"fit/S02", "simulate/S02/adjust"}


def test_unusable_output_locations_fail_cleanly(tmp_path):
    root, spec = _project(tmp_path)
    blocked = root / "out_file"
    blocked.write_text("a file, not a folder")
    result = CliRunner().invoke(cli, ["run", str(spec), "-o", str(blocked / "sub")])
    assert result.exit_code == 2 and "cannot create the output directory" in result.output
    # a file where a stage's folder should be: that item fails, the run reports it
    out = root / "out"
    out.mkdir()
    (out / "fits").write_text("in the way")
    result = CliRunner().invoke(cli, ["run", str(spec), "--out-dir", str(out)])
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output and "failed  fit/S01" in result.output
    # a stamp that is valid JSON but not a stamp is treated as no previous run
    stamp = out / ".momsafe/stamps/criteria/L_index.json"
    stamp.write_text("[]")
    why = {it.id: it.decision.reason for it in runner.status(load_spec(spec), out).items}
    assert why["criteria/L_index"] == "no previous run"


@pytest.mark.slow
def test_ctrl_c_exits_130_with_a_resume_hint(tmp_path):
    root, spec = _project(tmp_path, subjects=("S01", "S02"))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "momsafe_cli", "run", str(spec), "-o",
                             str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    stamp = out / ".momsafe/stamps/fit/S01.json"
    deadline = time.time() + 120
    while time.time() < deadline and not stamp.exists():
        time.sleep(0.01)
    # A SIGINT that lands inside an interpreter callback is ignored by Python itself
    # ("Exception ignored in ..."): press Ctrl-C again until the process stops, as a user would.
    while proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=3)
        except subprocess.TimeoutExpired:
            continue
    _, err = proc.communicate(timeout=60)
    # 130 from momsafe; -SIGINT only if a repeated Ctrl-C hit the interpreter's own shutdown
    assert proc.returncode in (130, -signal.SIGINT), err
    assert "interrupted" in err and "run the same command again to resume" in err
    assert "Traceback" not in err
    resumed = _statuses(_run(spec, out))
    assert resumed["fit/S01"] == "reused" and "failed" not in resumed.values()


# ------------------------------------------------------------------------------- Dask, last
# The module's Dask cluster runs from its first test to the end of the module, and its
# client's threads make every later report in this process start its page workers by spawn
# (a fresh interpreter each) instead of fork: its tests come last.

@pytest.fixture(scope="module")
def dask_executor():
    """`--executor dask --workers 2`: the local cluster momsafe starts itself, started once for
    the module (spawning Dask workers takes seconds) and shut down after it."""
    with Executor("dask", 2) as ex:
        yield ex


@pytest.mark.slow
def test_parallel_and_dask_give_identical_results(small, dask_executor, tmp_path):
    _root, spec, reference_out, _ = small
    _run(spec, tmp_path / "two", workers=2)
    assert _results(tmp_path / "two") == _results(reference_out)
    runner.run(load_spec(spec), tmp_path / "dask", dask_executor)
    assert _results(tmp_path / "dask") == _results(reference_out)


def test_dask_workers_start_with_the_modules_a_pool_worker_inherits(dask_executor):
    """A forked pool worker has the runner's modules imported; Dask workers get them imported
    when the executor starts, not inside their first task."""
    from momsafe_cli.pipeline.executor import _momsafe_modules

    per_worker = dask_executor._client.run(_momsafe_modules)
    assert len(per_worker) == 2
    for names in per_worker.values():
        assert {"momsafe_cli.pipeline.runner", "momsafe_cli.stages.map",
                "momsafe_cli.stages.simulate", "momsafe_cli.sim.kernel"} <= set(names)


@pytest.mark.slow
def test_dask_scheduler_address(small, dask_executor, tmp_path):
    """--scheduler: connect to a running cluster (here the local one the module's Dask
    executor started; its client is the default one)."""
    from dask.distributed import default_client

    _root, spec, reference_out, _ = small
    address = default_client().scheduler_info()["address"]
    with Executor("dask", 1, scheduler=address) as ex:
        runner.run(load_spec(spec), tmp_path / "remote", ex)
    assert _results(tmp_path / "remote") == _results(reference_out)


@pytest.mark.slow
def test_a_second_local_cluster_on_the_machine_starts_without_a_warning(dask_executor):
    """Two momsafe runs with `--executor dask` at once (here the module's cluster and this
    one): the second's scheduler does not ask for the port the first one holds (Dask's
    8787, and a "Port 8787 is already in use" warning)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with Executor("dask", 1) as ex:
            assert ex.map(abs, [(-3,)])[0].value == 3
