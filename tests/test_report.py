"""The validation report: PDF pages and text, verdict values, determinism, figures, bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from report_helpers import layout_problems, make_run_dir
from study_helpers import copy_run

from momsafe_cli.layout import report_summary_paths

pypdf = pytest.importorskip("pypdf")

SECTIONS = ("Verdict", "Tissue identification", "Injury criterion", "Closed loop: tracking",
            "Closed loop: momentum and force", "Observer validation", "Strategy comparison",
            "Appendix: configuration and software")


@pytest.fixture(scope="module")
def run_dir(study, tmp_path_factory):
    """Two subjects of the bundled data, all four cases, the upper-arm criterion: a copy of the
    shared study's run (under its folder name, page cache and all), so that the reports built
    here write their pages into this module's copy, not into the study another test module
    reads (read-only; tests that change it work on a copy of this)."""
    return copy_run(study, tmp_path_factory.mktemp("study_run") / study.out.name)


@pytest.fixture(scope="module")
def built(run_dir, tmp_path_factory):
    from momsafe_cli.report import build_report

    out = tmp_path_factory.mktemp("reports") / "study.pdf"
    # Every page drawn afresh in this process (the page cache, the pipeline's, neither read nor
    # written): test_same_inputs_same_summary compares the cached pages with these.
    summary = build_report(run_dir, out, title="Test study", workers=1, cache=False)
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


def _page_text(pdf, index):
    """The text of one page (extracting every page's takes a second on the study's report)."""
    return pypdf.PdfReader(str(pdf)).pages[index].extract_text()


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
    verdict = _norm(built_texts[summary["pages"].index("Verdict")])
    cells = verdict.split()
    for c in summary["checks"]:
        if c["unit"] == "runs":
            assert f"{fmt(c['value'])} of {fmt(c['bound'])}" in verdict, c
            continue
        # 4 significant figures, trailing zeros kept, with the unit; then the margin
        unit = "" if c["unit"] == "—" else " " + c["unit"]
        assert f"{fmt(c['value'], fixed=True)}{unit}" in verdict, c
        sign = "+" if c["margin"] >= 0 else "−"
        status = "PASS" if c["passed"] else "FAIL"
        assert f"{status} {sign}{fmt(abs(c['margin']), fixed=True)}" in verdict, c
        expected = c["bound"] - c["value"] if c["op"] != ">=" else c["value"] - c["bound"]
        assert c["margin"] == pytest.approx(expected)
    peak = next(c for c in summary["checks"] if c["id"] == "peak_true")
    assert peak["margin"] < 0 and "FAIL −" in verdict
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
    assert set(js["strategies"]["S01"]) == {"adjust", "none", "no-compensator", "safe-stop",
                                            "bounded"}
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
        assert fmt(e["peak_contact_momentum_Ns"], fixed=True) in text, case
        assert fmt(e["final_force_N"], fixed=True) in text, case
        assert fmt(e["peak_estimated_force_N"], fixed=True) in text, case
    # tissue_source differs per subject: not under the shared simulation configuration
    assert "tissue_source" not in js["config"]["simulation"]
    assert js["config"]["tissue_per_subject"]["S02"]["tissue_source"] == "fit:S02"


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


def test_same_inputs_same_summary(study, run_dir, built, tmp_path):
    """`built` (a fresh build in this process), the report the pipeline itself built of the
    same run directory (the study is named "Test study", the pipeline's report title) and a
    rebuild: byte-identical summaries, the rebuild from the page cache (the pipeline's pages,
    drawn by its page workers), the same pages as the fresh build."""
    from momsafe_cli.report import build_report

    pdf, _ = built
    again_pdf = study.report
    for i in (0, 1):
        assert report_summary_paths(again_pdf)[i].read_bytes() == \
            report_summary_paths(pdf)[i].read_bytes()
    again = build_report(run_dir, tmp_path / "again.pdf", title="Test study", workers=1)
    for i in (0, 1):
        assert report_summary_paths(tmp_path / "again.pdf")[i].read_bytes() == \
            report_summary_paths(pdf)[i].read_bytes()
    # every page but the cover (which shows the date) came from the page cache ...
    assert again["outputs"]["page_cache"]["reused"] >= len(again["pages"]) - 1
    # ... and is the page a fresh build in this process draws (`built`), to the byte
    for a, b in zip(_page_streams(tmp_path / "again.pdf")[1:], _page_streams(pdf)[1:]):
        assert a == b


def _page_streams(pdf):
    return [p.get_contents().get_data() for p in pypdf.PdfReader(str(pdf)).pages]


def test_a_changed_input_redraws_its_pages_only(run_dir, built, tmp_path):
    """The page cache never serves a stale page: a changed fit redraws the pages that show it
    (its tissue page, the verdict) and reuses the others."""
    from momsafe_cli.report import build_report

    pdf, _summary = built
    rd = _copy(run_dir, tmp_path, run_dir.name)      # the same run name: the same footers
    title = "Another title"                          # on the cover only: pages are reused
    fp = rd / "fits" / "S02" / "fit.json"
    doc = json.loads(fp.read_text())
    doc["r2"] = 0.97531
    fp.write_text(json.dumps(doc))
    seen = []
    s = build_report(rd, tmp_path / "changed.pdf", title=title, workers=1,
                     progress=lambda done, total: seen.append((done, total)))
    assert seen == [(i, len(s["pages"])) for i in range(1, len(s["pages"]) + 1)]
    assert 2 <= s["outputs"]["page_cache"]["drawn"] <= 5 < len(s["pages"])
    for page in ("Tissue identification — S02", "Verdict"):
        assert "0.9753" in _page_text(tmp_path / "changed.pdf", s["pages"].index(page)), page
    old, new = _page_streams(pdf), _page_streams(tmp_path / "changed.pdf")
    same = s["pages"].index("Tissue identification — S01")
    assert old[same] == new[same]


# ------------------------------------------------------------------------------- figures

def _report_pages(rd, title="T", only=None):
    """(title, Figure) of every page of the report of ``rd`` (or of the page titled ``only``),
    built through the same functions the report uses (page specs, page_figure with its
    footer), before saving."""
    from momsafe_cli.report import figures as F
    from momsafe_cli.report.build import _pages, build_summary, page_footer
    from momsafe_cli.report.collect import collect
    from momsafe_cli.report.render import PageJob, PageSpec, page_figure

    data = collect(rd)
    summary, extras = build_summary(data)
    summary["title"] = title
    specs = _pages(data, summary, extras)
    meta = dict(summary, date="2026-01-01 00:00 UTC", dt_s=1e-4)
    contents = [(1, "Cover")] + [(i + 2, p.title) for i, p in enumerate(specs)]
    specs = [PageSpec("Cover", "cover_page", (meta, contents))] + specs
    with F.style():
        for i, spec in enumerate(specs):
            if only is not None and spec.title != only:
                continue
            yield spec.title, page_figure(PageJob(spec, i + 1, len(specs), page_footer(summary)))


def test_every_page_reads_cleanly(run_dir, failing_run):
    """At 100 dpi no text overlaps another or leaves its cell, axes or page, no legend or note
    lies on the data, and every axis that shows numbers has a label with a unit in brackets
    (and no other unit style appears): on the two-subject study with every case and on a
    single-case run."""
    from momsafe_cli.report import figures as F

    for rd in (run_dir, failing_run):
        for title, fig in _report_pages(rd):
            assert tuple(fig.get_size_inches()) == pytest.approx(F.A4)
            assert layout_problems(fig) == [], title


def test_layout_checker_finds_problems():
    """The checker is not vacuous: each kind of problem it looks for is reported."""
    from matplotlib.figure import Figure

    from momsafe_cli.report import figures as F

    with F.style():
        fig = Figure(figsize=F.A4)
        fig.text(0.1, 0.5, "a caption that runs on", size=12)
        fig.text(0.15, 0.5, "and another on top of it", size=12)
        fig.text(0.9, 0.9, "off the page to the right edge and beyond", size=12)
        ax = fig.add_axes([0.1, 0.1, 0.8, 0.3])
        ax.plot([0, 1], [0, 1], label="data line")
        ax.legend(loc="center")
        ax.set_xlabel("time")
        ax.set_ylabel("force (N*s)")
        ax.text(0.5, 5.0, "outside its axes")
        fig.text(0.5, 0.3, "a caption on a plot")
        problems = layout_problems(fig)
    kinds = " | ".join(problems)
    for what in ("texts overlap", "text leaves the page", "legend covers the line",
                 "x label 'time' has no [unit]", "unit not in the report's style",
                 "text leaves its axes", "text lies on another plot"):
        assert what in kinds, (what, problems)


def test_page_details(run_dir, failing_run, tmp_path):
    """Closed-form caveat, a measured subject, the cases drawn, the untriggered safe stop, the
    appendix as tables with units and the repeat command from the repository root."""
    from matplotlib.text import Text

    from momsafe_cli.report import figures as F
    from momsafe_cli.report.build import build_summary
    from momsafe_cli.report.collect import collect

    data = collect(run_dir)
    summary, extras = build_summary(data)
    fit = summary["fits"]["S01"]

    def texts(fig):
        return " ".join(t.get_text() for t in fig.findobj(Text))

    with F.style():
        plain = texts(F.tissue_page("S01", fit, extras["series"]["S01"]))
        figs = [F.tissue_page("S01", dict(fit, model="closed-form"), extras["series"]["S01"]),
                F.tissue_page("M1", dict(fit, truth_available=False, trial_spread_cv={},
                                         warnings=["hold shorter than 5 s"]),
                              extras["series"]["S01"])]
        closed, measured = (texts(f) for f in figs)
        for f in figs:                       # the variants read as cleanly as the rest
            assert layout_problems(f) == []
        momentum = F.closed_loop_momentum_page("S01", data.runs["S01"], 12.0)
    assert "rate form" in closed and "not expected to match" in closed
    assert "rate form" not in plain
    assert "Truth" not in measured and "hold shorter than 5 s" in measured
    assert "N/mm³" in plain and "N·s/mm" in plain and "N/mm^3" not in plain
    labels = {ln.get_label() for ax in momentum.axes for ln in ax.get_lines()}
    for case in ("adjust", "none", "no-compensator", "safe-stop"):
        assert any(F.CASE_LABELS[case] in lab for lab in labels), case
    key = momentum.axes[0]
    assert key.get_title(loc="left") == "Delivered momentum under the adjustment loop"
    peak = data.runs["S01"]["adjust"].summary["peak_contact_momentum_Ns"]
    assert F.num(peak) in texts(momentum)

    rd = _copy(run_dir, tmp_path, run_dir.name)     # the same footers: unchanged pages reused
    (rd / "pipeline.json").write_text(json.dumps({
        "name": "study", "pipeline_file": "upper_arm_validation.toml", "dt_s": None,
        "cases": ["adjust", "none"], "criteria": {"velocity_m_s": 0.25}}))
    from momsafe_cli.report import build_report

    s = build_report(rd, tmp_path / "r.pdf", workers=1)
    page_texts = _pages_text(tmp_path / "r.pdf")
    text = _norm(" ".join(page_texts))
    by = {(r["subject"], r["case"]): r for r in
          (x for cases in s["strategies"].values() for x in cases.values())}
    stop = by[("S02", "safe-stop")]
    if stop["safe_stop_s"] is None:        # the bundled S02: the estimate stays under 10 N
        assert stop["peak_estimated_force_N"] < s["gains"]["safe_stop_force"]
        assert "S02: the safe stop never triggered" in text and "not triggered" in text
    appendix = _norm(" ".join(t for t, title in zip(page_texts, s["pages"])
                              if title.startswith("Appendix")))
    assert "momsafe run pipelines/upper_arm_validation.toml" in appendix
    # the stages one by one, with the criterion's options (tests/test_repeat_commands.py)
    crit_flags = "--body-region upper_arm_elbow --contact transient --velocity 0.25"
    assert f"momsafe criteria {crit_flags}" in appendix
    assert f"[--no-compensator] {crit_flags} -o RUN_DIR/sims" in appendix
    assert "default (the simulation's step, 0.0001 s)" in appendix
    assert "kg·m²" in appendix and "link 1 length" in appendix and "velocity 0.25 m/s" in appendix
    assert "dt_s = null" not in appendix and "tissue_source" not in appendix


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
                                         "--title", "Tiny"]), rd


def test_sweep_page_when_present(sweep_report):
    pdf, r, rd = sweep_report
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert "Parameter sweep" in s["pages"]
    sweep = dict(_report_pages(rd))["Parameter sweep"]
    assert layout_problems(sweep) == []        # legends beside the titles, not on the data
    assert s["sweep"]["runs"] == 3
    assert s["pipeline_name"] == "sweep_study"
    assert "sweep_study" in _pages_text(pdf, first=1)[0]


# ------------------------------------------------------------------------------- analysis

def test_eq16_prediction_matches_lsim():
    from scipy import signal

    from momsafe_cli.report.analysis import (
        eq16_coefficients,
        eq16_prediction,
        least_squares_lag,
    )

    t = np.arange(4001) * 1e-3
    u = np.stack([np.clip(t - 1.0, 0, None) * 11.0, np.sin(3 * t)], axis=1)
    got = eq16_prediction(t, u, (400.0, 300.0), (40.0, 30.0))
    for i, (k1, k2) in enumerate(((400.0, 40.0), (300.0, 30.0))):
        _, y, _ = signal.lsim(([k1], [1.0, k2, k1]), u[:, i], t)
        np.testing.assert_allclose(got[:, i], y, atol=1e-8)
        # without scipy.signal, yet its numbers to the bit (summary.json stays the same)
        num, den, _ = signal.cont2discrete(([k1], [1.0, k2, k1]), 1e-3, method="foh")
        b, a = eq16_coefficients(k1, k2, 1e-3)
        np.testing.assert_array_equal(b, np.ravel(num))
        np.testing.assert_array_equal(a, den)
        np.testing.assert_array_equal(got[:, i], signal.lfilter(np.ravel(num), den, u[:, i]))
    # a ramp through eq. 16 lags by K2/K1 = 0.1 s (eq. 17)
    m = t > 2.0
    assert least_squares_lag(t[m], got[m, 0], u[m, 0]) == pytest.approx(0.1, abs=2e-3)
    assert least_squares_lag(t, np.zeros_like(t), np.zeros_like(t)) is None


def test_decimate_keeps_extremes():
    from momsafe_cli.report.analysis import decimate

    t = np.arange(20001) * 1e-3
    y = np.sin(t)
    y[12345] = 50.0                      # a one-sample spike (the phantom momentum's kind)
    z = np.cos(t)
    z[777] = np.nan
    td, yd, zd = decimate(t, y, z, max_points=1000)
    assert len(td) <= 1000 and np.all(np.diff(td) > 0)
    assert td[0] == t[0] and td[-1] == t[-1]
    assert yd.max() == 50.0 and np.nanmin(zd) == pytest.approx(np.nanmin(z), abs=1e-6)
    short = np.arange(10.0)
    assert all(np.array_equal(a, short) for a in decimate(short, short, max_points=100))


def test_pages_join_into_one_pdf(tmp_path):
    """One-page PDFs from matplotlib join into one that readers open, text and all; anything
    else is refused rather than joined into a broken file."""
    import io

    from matplotlib.backends.backend_pdf import PdfPages
    from matplotlib.figure import Figure

    from momsafe_cli.report import figures as F
    from momsafe_cli.report.pdfjoin import PdfJoinError, join_pdfs

    pages = []
    with F.style():
        for i in range(3):
            fig = Figure(figsize=F.A4)
            ax = fig.add_axes([0.1, 0.1, 0.8, 0.8])
            ax.plot([0, 1], [i, 2], "o-", alpha=0.5)
            ax.fill_between([0, 1], [0, 1], alpha=0.3, hatch="//")
            fig.text(0.1, 0.95, f"page {i} — ≤ 12 N·s")
            buf = io.BytesIO()
            with PdfPages(buf, metadata={"CreationDate": None}) as pdf:
                pdf.savefig(fig)
            pages.append(buf.getvalue())
    out = join_pdfs(pages, {"Title": "Joined — study", "Author": "momsafe"})
    assert out == join_pdfs(pages, {"Title": "Joined — study", "Author": "momsafe"})
    (tmp_path / "j.pdf").write_bytes(out)
    reader = pypdf.PdfReader(str(tmp_path / "j.pdf"), strict=True)
    assert [p.extract_text().count(f"page {i} — ≤ 12 N·s") for i, p in
            enumerate(reader.pages)] == [1, 1, 1]
    assert reader.metadata["/Title"] == "Joined — study"
    with pytest.raises(PdfJoinError):
        join_pdfs([pages[0], b"%PDF-1.4 not really"], {})
    with pytest.raises(PdfJoinError):
        join_pdfs([out], {})                                   # three pages, not one


def test_page_keys_and_workers():
    from momsafe_cli.report.render import (
        PageJob,
        PageSpec,
        code_salt,
        page_key,
        worker_count,
    )

    a = np.arange(5.0)
    job = PageJob(PageSpec("T", "criteria_page", ({"x": a, "y": [1, "s", None]},)), 2, 9, "f")
    salt = code_salt()
    same = PageJob(PageSpec("T", "criteria_page", ({"x": a.copy(), "y": [1, "s", None]},)), 2,
                   9, "f")
    assert page_key(job, salt) == page_key(same, salt)
    changed = a.copy()
    changed[3] += 1e-12
    for other in (PageJob(PageSpec("T", "criteria_page", ({"x": changed, "y": [1, "s", None]},)),
                          2, 9, "f"),
                  PageJob(job.spec, 3, 9, "f"), PageJob(job.spec, 2, 9, "g")):
        assert page_key(other, salt) != page_key(job, salt)
    assert worker_count(1, 10) == 1 and worker_count(None, 1) == 1
    assert 1 <= worker_count(None, 10) <= 4 and worker_count(3, 2) == 2



@pytest.mark.parametrize("module, redraws", [
    ("maps/figures.py", True), ("maps/grid.py", True), ("maps/output.py", True),
    ("units.py", True), ("report/figures.py", True), ("report/render.py", True),
    ("stages/ingest.py", False), ("tissue/synth.py", False), ("cli/report.py", False)])
def test_the_page_salt_covers_the_code_the_pages_reach(monkeypatch, module, redraws):
    """An edit to a module the page code reaches (the map pages' maps/*, units.py) changes the
    salt of every page; an edit to one it does not reach leaves the cached pages valid."""
    import momsafe_cli
    from momsafe_cli.report.render import code_salt

    before = code_salt()
    edited = (Path(momsafe_cli.__file__).parent / module).resolve()
    assert edited.is_file()
    read = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda p: read(p) + (
        b"\n# edited\n" if p.resolve() == edited else b""))
    assert (code_salt() != before) is redraws


# ------------------------------------------------------------------------------- bad input

def _copy(run_dir, tmp_path, name="rd"):
    rd = tmp_path / name
    shutil.copytree(run_dir, rd)
    return rd


def _build(rd, tmp_path):
    from momsafe_cli.report import build_report

    # One process: these fail reading the run, before any page (no page workers to start).
    return build_report(rd, tmp_path / "out" / "r.pdf", workers=1)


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


def test_unwritable_output_is_a_clear_error(run_dir, tmp_path, monkeypatch):
    """Refused before the run is read and any page drawn (not after seconds of drawing)."""
    from momsafe_cli.errors import InputError
    from momsafe_cli.report import build_report, collect

    def too_late(*a, **k):
        raise AssertionError("the run was read before the output was checked")

    monkeypatch.setattr(collect, "collect", too_late)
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
        # drawn (not reused from the cache) in this process, where the patch applies
        build_report(failing_run, out, cache=False, workers=1)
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
    pdf, r, _rd = sweep_report  # momsafe report SWEEP_RUN -o .../b/r.pdf --json --title Tiny
    assert r.exit_code == 0
    doc = json.loads(r.stdout)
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


def test_a_scenario_beyond_the_paper_gets_its_page(tmp_path):
    """A run on another scenario (here the rigid obstacle) has a page naming it, with the
    outcome of every case (the paper's adjust diverges there) and the two criteria."""
    from momsafe_cli.report import build_report

    rd = make_run_dir(tmp_path / "rigid", ("S01",), l_index=10.0, cases=("adjust", "bounded"),
                      scenario="rigid-clamp")
    s = build_report(rd, tmp_path / "r.pdf", workers=1)
    assert "Scenario: rigid-clamp" in s["pages"]
    text = _norm(_page_text(tmp_path / "r.pdf", s["pages"].index("Scenario: rigid-clamp")))
    assert "rigid" in text and "diverged" in text and "escaped" in text
    [(_, page)] = _report_pages(rd, only="Scenario: rigid-clamp")
    assert layout_problems(page) == []


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty"])
def test_a_damaged_run_file_is_one_clean_error(run_dir, tmp_path, damage):
    """A run file cut short (a killed copy), overwritten or emptied: `momsafe report` says
    which file and how to rebuild it, exit 2, no traceback (it used to raise TypeError)."""
    from click.testing import CliRunner

    from momsafe_cli.cli import cli

    rd = _copy(run_dir, tmp_path)
    h5 = rd / "sims" / "S01" / "adjust.h5"
    data = h5.read_bytes()
    h5.write_bytes({"truncate": data[: len(data) // 3], "garbage": b"\x89HDF junk" * 100,
                    "empty": b""}[damage])
    res = CliRunner().invoke(cli, ["report", str(rd), "-o", str(tmp_path / "r.pdf")])
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output and "adjust.h5" in res.output
    assert "momsafe simulate" in res.output or "re-run" in res.output
    assert not (tmp_path / "r.pdf").exists()


def test_runs_of_another_criterion_are_refused(tmp_path):
    """Runs simulated under L_index 10 N*s with a criteria.json of the upper arm (12 N*s): the
    report refuses to judge them against 12, naming the run file; its repair hint carries
    every option of the criterion."""
    from click.testing import CliRunner

    from momsafe_cli.cli import cli
    from momsafe_cli.criteria import criteria

    rd = make_run_dir(tmp_path / "mixed", ("S01",), l_index=10.0, cases=("adjust",))
    crit = criteria(region="upper_arm_elbow", contact="transient", velocity=0.25)
    crit["inputs"] = {"body_region": "upper_arm_elbow", "contact": "transient",
                      "velocity_m_s": 0.25}
    (rd / "criteria.json").write_text(json.dumps(crit))
    res = CliRunner().invoke(cli, ["report", str(rd), "-o", str(tmp_path / "r.pdf")])
    assert res.exit_code == 2, res.output
    assert "adjust.h5" in res.output and "L_index 10 N*s" in res.output and "12" in res.output
    assert "--body-region upper_arm_elbow --contact transient --velocity 0.25" in res.output
    assert not (tmp_path / "r.pdf").exists()
