"""The validation report: PDF pages and text, verdict values, determinism, figures, bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from report_helpers import make_run_dir

from momsafe_cli.layout import report_summary_paths

pypdf = pytest.importorskip("pypdf")

SECTIONS = ("Verdict", "Tissue identification", "Injury criterion", "Closed loop: tracking",
            "Closed loop: momentum and force", "Observer validation", "Strategy comparison",
            "Appendix: configuration and software")


@pytest.fixture(scope="module")
def run_dir(study):
    """Two subjects of the bundled data, all four cases, the upper-arm criterion: the shared
    study's run (read-only; tests that change it work on a copy)."""
    return study.out


@pytest.fixture(scope="module")
def built(run_dir, tmp_path_factory):
    from momsafe_cli.report import build_report

    out = tmp_path_factory.mktemp("reports") / "study.pdf"
    summary = build_report(run_dir, out, title="Test study")
    return out, summary


@pytest.fixture(scope="module")
def built_texts(built):
    """The text of each page of the built report (extracted once: pypdf takes ~1 s a pass)."""
    return _pages_text(built[0])


@pytest.fixture(scope="module")
def failing_run(tmp_path_factory):
    """A tiny L_index (3 N*s) and only the adjust case: the phantom momentum of the singular
    start exceeds L_index, so the false-alarm check (and the observer check) must fail."""
    return make_run_dir(tmp_path_factory.mktemp("fail") / "tiny", ("S03",), l_index=3.0,
                        cases=("adjust",))


@pytest.fixture(scope="module")
def failing_report(failing_run, tmp_path_factory):
    """`momsafe report` of the failing run (the CLI's plain invocation): the PDF and the
    result, shared by the tests of what a failed check looks like and of the CLI's output."""
    from click.testing import CliRunner

    from momsafe_cli.cli import cli

    pdf = tmp_path_factory.mktemp("cli") / "a" / "r.pdf"
    return pdf, CliRunner().invoke(cli, ["report", str(failing_run), "-o", str(pdf)])


def _pages_text(pdf, first=None):
    """The text of each page, or of the ``first`` pages only (extraction is the slow part)."""
    reader = pypdf.PdfReader(str(pdf))
    return [p.extract_text() for p in reader.pages[:first]]


def _norm(text):
    return " ".join(text.split())


# ------------------------------------------------------------------------------- contents

def test_pdf_opens_with_expected_pages(built, built_texts):
    pdf, summary = built
    texts = built_texts
    assert len(texts) == len(summary["pages"])
    assert summary["pages"][0] == "Cover"
    assert json.loads(report_summary_paths(pdf)[0].read_text())["pages"] == summary["pages"]
    assert "Test study" in texts[0]
    for s in SECTIONS:
        assert any(s in t for t in texts[1:]), s
    for sid in ("S01", "S02"):
        assert any(f"Tissue identification — {sid}" in t for t in texts), sid
    # every page carries its number
    for i, t in enumerate(texts, 1):
        assert f"page {i} of {len(texts)}" in t


def test_verify_report(built, tmp_path):
    from momsafe_cli.report.verify import main, verify_report

    pdf, _summary = built
    assert verify_report(pdf) == []
    assert main([str(pdf)]) == 0
    # a summary that disagrees with the PDF is caught
    doc = json.loads(report_summary_paths(pdf)[0].read_text())
    doc["checks"][0]["value"] = 123456.0
    doc["verdict"]["failed"] += 1
    doc["pages"].append("Extra page")
    bad = tmp_path / "summary.json"
    bad.write_text(json.dumps(doc))
    problems = verify_report(pdf, bad)
    assert any("123456" in p or "1.235e5" in p for p in problems)
    assert any("FAIL" in p for p in problems)
    assert any("pages" in p for p in problems)
    (tmp_path / "broken.pdf").write_bytes(b"%PDF-1.4 truncated")
    assert main([str(tmp_path / "broken.pdf"), str(report_summary_paths(pdf)[0])]) == 1


def test_cover_has_provenance(built, built_texts):
    _pdf, summary = built
    cover = _norm(built_texts[0])
    assert summary["input_sha256"] in cover
    assert summary["git_commit"] in cover
    assert summary["momsafe_version"] in cover
    assert "ISO/TS 15066 body model: upper_arm_elbow" in cover
    assert "12 N·s per axis" in cover
    assert "1600" in cover and "K1" in cover


def test_verdict_page_shows_every_check_value(built, built_texts):
    from momsafe_cli.report.checks import fmt

    _pdf, summary = built
    texts = built_texts
    verdict = texts[summary["pages"].index("Verdict")]
    cells = verdict.split()
    for c in summary["checks"]:
        assert fmt(c["value"]) in verdict, c
    n_pass = sum(1 for w in cells if w == "PASS")
    n_fail = sum(1 for w in cells if w == "FAIL")
    assert n_pass == summary["verdict"]["passed"]
    assert n_fail == summary["verdict"]["failed"]


def test_summary_files_hold_the_numbers(built, built_texts):
    pdf, summary = built
    js = json.loads(report_summary_paths(pdf)[0].read_text())
    assert js["verdict"] == summary["verdict"]
    assert js["checks"] == summary["checks"]
    assert set(js["fits"]) == {"S01", "S02"}
    assert set(js["strategies"]["S01"]) == {"adjust", "none", "no-compensator", "safe-stop"}
    for key in ("rms_error_Ns", "contact_eq16_rms_Ns", "lag_measured_s", "lag_eq16_s"):
        assert key in js["observer"]["S01"]["adjust"]
    assert "outputs" not in js and "render_s" not in js
    assert "elapsed_s" not in json.dumps(js) and "wall_time_s" not in json.dumps(js)
    csv = report_summary_paths(pdf)[1].read_text().splitlines()
    assert csv[0] == "section,subject,case,quantity,value,unit,bound,passed"
    assert sum(1 for ln in csv if ln.startswith("check,")) == len(summary["checks"])
    # the strategy table's numbers are in the PDF too
    from momsafe_cli.report.checks import fmt

    text = " ".join(built_texts)
    for case, e in js["strategies"]["S02"].items():
        assert fmt(e["peak_contact_momentum_Ns"]) in text, case
        assert fmt(e["final_force_N"]) in text, case


def test_fit_numbers_against_truth(built):
    _pdf, summary = built
    f = summary["fits"]["S01"]
    assert f["truth_available"]
    for p in f["params"].values():
        assert p["ci95"][0] < p["value"] < p["ci95"][1]
        assert p["error_vs_truth_pct"] == pytest.approx(
            100 * (p["value"] - p["truth"]) / p["truth"])
    assert len(f["trials"]) == f["n_trials"] == 3
    assert all(r["rmse_N"] < 0.3 for r in f["trials"])


def test_bundled_style_verdict(built):
    """The paper case: the estimate is bounded, the subject escapes, free motion is tracked;
    the true momentum overshoots L_index by the observer lag and is reported as failed."""
    _pdf, summary = built
    by = {(c["subject"], c["id"]): c for c in summary["checks"]}
    for sid in ("S01", "S02"):
        for cid in ("sims_completed", "peak_estimated", "escape", "free_motion", "false_alarm",
                    "observer_rms", "fit_r2", "fit_ci"):
            assert by[(sid, cid)]["passed"], (sid, cid, by[(sid, cid)])
        c = by[(sid, "peak_true")]
        assert not c["passed"] and c["value"] > c["bound"]
    assert summary["verdict"]["failed"] == 2


def test_failing_check_is_shown_failed(failing_report):
    pdf, result = failing_report
    assert result.exit_code == 0, result.output
    s = json.loads(report_summary_paths(pdf)[0].read_text())
    by = {c["id"]: c for c in s["checks"]}
    assert not by["false_alarm"]["passed"]
    assert by["false_alarm"]["value"] > 1
    texts = _pages_text(pdf, first=2)  # the cover and the verdict
    cover = _norm(texts[0])
    assert f"{s['verdict']['failed']} of {s['verdict']['n_checks']} checks FAILED" in cover
    verdict = texts[1]
    assert "FAIL" in verdict.split()
    assert "Failed checks" in verdict
    assert "False-alarm margin" in verdict
    # the baselines were not run: the report still builds and lists only adjust
    assert set(s["strategies"]["S03"]) == {"adjust"}


def test_same_inputs_same_summary(study, built):
    """`built` and the report the pipeline itself built of the same run directory (the study
    is named "Test study", the pipeline's report title): byte-identical summaries."""
    pdf, _ = built
    again = study.report
    assert report_summary_paths(again)[0].read_bytes() == report_summary_paths(pdf)[0].read_bytes()
    assert report_summary_paths(again)[1].read_bytes() == report_summary_paths(pdf)[1].read_bytes()


# ------------------------------------------------------------------------------- figures

def _axes_have_units(fig):
    for ax in fig.axes:
        if not ax.axison:
            continue
        for label in (ax.get_xlabel(), ax.get_ylabel()):
            if label:
                assert "[" in label and "]" in label, label
        assert ax.get_ylabel(), ax.get_title()


def test_each_figure_function(run_dir):
    from matplotlib.figure import Figure

    from momsafe_cli.report import figures as F
    from momsafe_cli.report.build import _derivation, build_summary
    from momsafe_cli.report.checks import verdict_counts
    from momsafe_cli.report.collect import collect

    data = collect(run_dir)
    summary, extras = build_summary(data)
    runs = data.runs["S01"]
    li = 12.0
    meta = dict(summary, title="T", date="2026-01-01 00:00 UTC", dt_s=1e-4)
    with F.style():
        figs = {
            "cover": F.cover_page(meta, [(1, "Cover"), (2, "Verdict")]),
            "verdict": F.verdict_page(summary["checks"], data.subjects,
                                      verdict_counts(summary["checks"])),
            "tissue": F.tissue_page("S01", summary["fits"]["S01"], extras["series"]["S01"]),
            "criteria": F.criteria_page(data.criteria, _derivation(data.criteria), [li, li]),
            "tracking": F.closed_loop_tracking_page("S01", runs, 0.25),
            "momentum": F.closed_loop_momentum_page("S01", runs, li),
            "overview": F.overview_page(data.subjects, data.runs, li),
            "observer": F.observer_page("S01", runs, extras["eq16"]["S01"]),
            "observer_table": F.observer_table_page(
                [dict(subject="S01", case=c, **o) for c, o in summary["observer"]["S01"].items()]),
            "strategy": F.strategy_page([summary["strategies"]["S01"][c] for c in runs],
                                        list(runs), li),
            "appendix": F.appendix_pages([("Config", F.json_block(summary["config"]))])[0],
        }
    for name, fig in figs.items():
        assert isinstance(fig, Figure), name
        assert tuple(fig.get_size_inches()) == pytest.approx(F.A4)
        _axes_have_units(fig)
        texts = " ".join(t.get_text() for t in fig.texts)
        assert texts.strip(), name
    # a measured (non-synthetic) subject: no truth columns
    measured = dict(summary["fits"]["S01"], truth_available=False, trial_spread_cv={},
                    warnings=["hold shorter than 5 s"])
    with F.style():
        fig = F.tissue_page("M1", measured, extras["series"]["S01"])
    from matplotlib.text import Text

    text = " ".join(c.get_text() for ax in fig.axes for c in ax.findobj(Text))
    assert "Truth" not in text and "hold shorter than 5 s" in " ".join(
        t.get_text() for t in fig.texts)
    # the closed-loop page plots every case present
    labels = {ln.get_label() for ax in figs["momentum"].axes for ln in ax.get_lines()}
    for case in ("adjust", "none", "no-compensator", "safe-stop"):
        assert any(F.CASE_LABELS[case] in lab for lab in labels), case


@pytest.fixture(scope="module")
def sweep_report(failing_run, tmp_path_factory):
    """The failing run with a sweep summary and a pipeline record, and `momsafe report` of it
    with --json and --title (the PDF and the result), shared by the sweep page test and the
    CLI test."""
    import pandas as pd
    from click.testing import CliRunner

    from momsafe_cli.cli import cli

    tmp = tmp_path_factory.mktemp("sweep")
    rd = tmp / "with_sweep"
    shutil.copytree(failing_run, rd)
    (rd / "sweep").mkdir()
    pd.DataFrame({"L_index_x_Ns": [8.0, 10.0, 12.0], "v_c_m_s": [0.25, 0.25, 0.3],
                  "peak_contact_momentum_Ns": [9.1, 11.1, 13.2],
                  "final_force_N": [0.0, 0.0, 0.1]}).to_csv(rd / "sweep" / "summary.csv",
                                                           index=False)
    (rd / "pipeline.json").write_text(json.dumps({"name": "sweep_study"}))
    pdf = tmp / "b" / "r.pdf"
    return pdf, CliRunner().invoke(cli, ["report", str(rd), "-o", str(pdf), "--json",
                                         "--title", "Tiny"])


def test_sweep_page_when_present(sweep_report):
    pdf, r = sweep_report
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    assert "Parameter sweep" in s["pages"]
    assert s["sweep"]["runs"] == 3
    assert s["pipeline_name"] == "sweep_study"
    assert "sweep_study" in _pages_text(pdf, first=1)[0]


# ------------------------------------------------------------------------------- analysis

def test_eq16_prediction_matches_lsim():
    from scipy import signal

    from momsafe_cli.report.analysis import eq16_prediction, least_squares_lag

    t = np.arange(4001) * 1e-3
    u = np.stack([np.clip(t - 1.0, 0, None) * 11.0, np.sin(3 * t)], axis=1)
    got = eq16_prediction(t, u, (400.0, 300.0), (40.0, 30.0))
    for i, (k1, k2) in enumerate(((400.0, 40.0), (300.0, 30.0))):
        _, y, _ = signal.lsim(([k1], [1.0, k2, k1]), u[:, i], t)
        np.testing.assert_allclose(got[:, i], y, atol=1e-8)
    # a ramp through eq. 16 lags by K2/K1 = 0.1 s (eq. 17)
    m = t > 2.0
    assert least_squares_lag(t[m], got[m, 0], u[m, 0]) == pytest.approx(0.1, abs=2e-3)
    assert least_squares_lag(t, np.zeros_like(t), np.zeros_like(t)) is None


# ------------------------------------------------------------------------------- bad input

def _copy(run_dir, tmp_path, name="rd"):
    rd = tmp_path / name
    shutil.copytree(run_dir, rd)
    return rd


def _build(rd, tmp_path):
    from momsafe_cli.report import build_report

    return build_report(rd, tmp_path / "out" / "r.pdf")


def test_empty_and_missing_directory(tmp_path):
    from momsafe_cli.errors import InputError, StageMissingError

    (tmp_path / "empty").mkdir()
    with pytest.raises(StageMissingError, match="empty run directory.*momsafe run"):
        _build(tmp_path / "empty", tmp_path)
    with pytest.raises(InputError, match="no such run directory"):
        _build(tmp_path / "nope", tmp_path)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("remove, stage", [
    ("store.h5", "momsafe ingest"),
    ("fits", "momsafe fit"),
    ("criteria.json", "momsafe criteria"),
    ("sims", "momsafe simulate"),
    ("sims/S02/adjust.h5", "momsafe simulate --tissue .*S02.* --strategy adjust"),
])
def test_missing_stage_names_the_command(run_dir, tmp_path, remove, stage):
    from momsafe_cli.errors import StageMissingError

    rd = _copy(run_dir, tmp_path)
    p = rd / remove
    shutil.rmtree(p) if p.is_dir() else p.unlink()
    with pytest.raises(StageMissingError, match=stage):
        _build(rd, tmp_path)
    assert not (tmp_path / "out" / "r.pdf").exists()


def test_older_formats_name_the_stage(run_dir, tmp_path):
    import h5py

    from momsafe_cli.errors import InputError

    rd = _copy(run_dir, tmp_path, "old_fit")
    fp = rd / "fits" / "S01" / "fit.json"
    doc = json.loads(fp.read_text())
    del doc["format"], doc["format_version"]
    fp.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="older or unknown format.*momsafe fit"):
        _build(rd, tmp_path)

    rd = _copy(run_dir, tmp_path, "old_run")
    with h5py.File(rd / "sims" / "S01" / "none.h5", "r+") as f:
        f.attrs["format"] = "momsafe-run/0"
    with pytest.raises(InputError, match="older format.*momsafe simulate"):
        _build(rd, tmp_path)

    rd = _copy(run_dir, tmp_path, "old_crit")
    (rd / "criteria.json").write_text(json.dumps({"L_index": 10}))
    with pytest.raises(InputError, match="older format.*momsafe criteria"):
        _build(rd, tmp_path)

    rd = _copy(run_dir, tmp_path, "old_store")
    with h5py.File(rd / "store.h5", "r+") as f:
        f.attrs["format_version"] = 0
    with pytest.raises(InputError, match="older or unknown format.*momsafe ingest"):
        _build(rd, tmp_path)


def test_unwritable_output_is_a_clear_error(run_dir, tmp_path):
    from momsafe_cli.errors import InputError
    from momsafe_cli.report import build_report

    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    with pytest.raises(InputError, match="cannot write output"):
        build_report(run_dir, blocker / "r.pdf")
    (tmp_path / "adir.pdf").mkdir()
    with pytest.raises(InputError, match="is a directory"):
        build_report(run_dir, tmp_path / "adir.pdf")


def test_never_a_half_written_pdf(failing_run, tmp_path, monkeypatch):
    from momsafe_cli.report import build_report
    from momsafe_cli.report import figures as F

    out = tmp_path / "r.pdf"
    out.write_bytes(b"%PDF-old")

    def boom(*a, **k):
        raise RuntimeError("disk full while drawing")

    monkeypatch.setattr(F, "observer_page", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        build_report(failing_run, out)
    assert out.read_bytes() == b"%PDF-old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.pdf"]


# ------------------------------------------------------------------------------- CLI

@pytest.mark.slow
def test_cli_report(failing_run, failing_report, sweep_report, tmp_path):
    from click.testing import CliRunner

    from momsafe_cli.cli import cli

    pdf, r = failing_report  # momsafe report FAILING_RUN -o .../a/r.pdf
    assert r.exit_code == 0, r.output
    doc = json.loads((pdf.parent / "r.summary.json").read_text())
    v = doc["verdict"]
    assert f"report written to {pdf}" in r.output
    assert (f"verdict: {v['passed']} of {v['n_checks']} checks passed, {v['failed']} failed"
            in r.output)
    pdf, r = sweep_report  # momsafe report SWEEP_RUN -o .../b/r.pdf --json --title Tiny
    assert r.exit_code == 0
    doc = json.loads(r.output)
    assert doc == json.loads((pdf.parent / "r.summary.json").read_text())
    assert doc["title"] == "Tiny"
    # the title reaches the cover (the study's report tests cannot tell: its pipeline, shown
    # on the cover too, has their title as its name)
    assert "Tiny" in _pages_text(pdf, first=1)[0]
    r = CliRunner().invoke(cli, ["report", str(failing_run), "-o",
                                 str(tmp_path / "c" / "r.pdf"), "--strict"])
    assert r.exit_code == 1
    r = CliRunner().invoke(cli, ["report", str(tmp_path / "missing"), "-o",
                                 str(tmp_path / "d" / "r.pdf")])
    assert r.exit_code == 2
    assert r.output.count("\n") == 1 and "no such run directory" in r.output
    r = CliRunner().invoke(cli, ["report", "--help"])
    assert r.exit_code == 0 and "momsafe report out/upper_arm_validation" in r.output


def test_docs_explain_every_check():
    from momsafe_cli.report.checks import CHECKS

    root = Path(__file__).resolve().parents[1] / "docs"
    doc = (root / "report.md").read_text()
    for cid in CHECKS:
        assert f"`{cid}`" in doc, cid
    cli = (root / "cli.md").read_text()
    assert "## report" in cli and "momsafe report " in cli


def test_git_commit_unknown_outside_a_checkout(monkeypatch, tmp_path):
    import subprocess

    from momsafe_cli.report import build

    def no_git(*a, **k):
        raise FileNotFoundError("git")

    monkeypatch.setattr(subprocess, "run", no_git)
    assert build.git_commit() == "unknown"
