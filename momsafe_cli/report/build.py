"""Build the validation report: ``build_report(run_dir, output) -> summary``.

Writes three files atomically (temporary files beside the targets, renamed only once all three
are complete, so a failure never leaves a half-written PDF):

* ``NAME.pdf`` — the report (matplotlib, Agg backend, A4 portrait pages);
* ``NAME.summary.json`` beside ``NAME.pdf`` — every number the PDF shows (deterministic: the same inputs give a
  byte-identical file; no wall-clock date or timing in it);
* ``NAME.summary.csv`` — the same numbers as a tidy table (section, subject, case, quantity,
  value, unit, bound, passed).
"""

from __future__ import annotations

import contextlib
import csv
import datetime as _dt
import io
import json
import math
import platform
import subprocess
from pathlib import Path

from momsafe_cli import __version__
from momsafe_cli.errors import InputError

REPORT_FORMAT = "momsafe-report/1"
DEFAULT_TITLE = "momsafe validation report"
#: Full closed-loop (Fig. 7-style) and observer pages are drawn for this many subjects
#: (the first ones, sorted); every subject appears in the verdict, fit, overview and tables.
DETAILED_SUBJECTS = 1
#: Subjects per verdict page, rows per table page.
VERDICT_COLUMNS = 6
TABLE_ROWS = 28


def summary_paths(output) -> tuple[Path, Path]:
    """``NAME.summary.json`` and ``NAME.summary.csv`` beside ``NAME.pdf``."""
    from momsafe_cli.layout import report_summary_paths

    return report_summary_paths(output)


def git_commit() -> str:
    """``git rev-parse HEAD`` of the source checkout, or ``"unknown"``.

    Tried in the package's own folder (an editable install), then in the working directory if
    it is a momsafe checkout (a regular install run from the repository, as in CI)."""
    here = Path(__file__).resolve().parent
    places = [here]
    if (Path.cwd() / "momsafe_cli").is_dir() and (Path.cwd() / "pyproject.toml").is_file():
        places.append(Path.cwd())
    for cwd in places:
        try:
            out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True,
                                 text=True, timeout=5, check=False)
        except (OSError, subprocess.SubprocessError):
            continue
        sha = out.stdout.strip()
        if out.returncode == 0 and len(sha) == 40:
            return sha
    return "unknown"


def software_versions() -> dict:
    import importlib.metadata as md

    out = {"python": platform.python_version(), "momsafe": __version__}
    for name in ("numpy", "scipy", "pandas", "matplotlib", "h5py", "numba", "click"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _clean(v):
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


# --------------------------------------------------------------------------- summary pieces

def _fit_entry(sid, doc, trials) -> dict:
    from momsafe_cli.report.analysis import fit_model_force
    from momsafe_cli.report.checks import ci_half_widths
    from momsafe_cli.tissue.fit import validate_fit_dict
    from momsafe_cli.tissue.model import PARAM_NAMES, TABLE_I

    params, _ = validate_fit_dict(doc)
    truth = doc.get("truth")
    hw = ci_half_widths(doc)
    pe = {}
    for n in PARAM_NAMES:
        p = doc["params"][n]
        v, (lo, hi) = p["value"], p["ci95"]
        e = {"value": v, "unit": p["unit"], "ci95": [lo, hi], "ci_half_width_rel": hw[n],
             "table1": getattr(TABLE_I, n), "truth": None, "error_vs_truth_pct": None,
             "truth_in_ci": None}
        if truth:
            e["truth"] = truth[n]
            e["error_vs_truth_pct"] = 100.0 * (v - truth[n]) / truth[n]
            e["truth_in_ci"] = bool(lo <= truth[n] <= hi)
        pe[n] = e
    series, trial_rows = [], []
    import numpy as np
    for tr in trials:
        t, meas, model = fit_model_force(tr, params, doc["model"], doc.get("protocol", {}),
                                         doc.get("exponents", (2.0, 3.0, 3.0)))
        r = meas - model
        series.append((tr.name, t, meas, model))
        trial_rows.append({"trial": tr.name, "rmse_N": float(np.sqrt(np.mean(r * r))),
                           "max_abs_residual_N": float(np.max(np.abs(r))),
                           "peak_force_N": float(np.max(meas))})
    per_trial = [{"trial": r["trial"], "converged": r.get("converged", False),
                  "params": r.get("params"), "rmse_N": r.get("rmse_N"), "r2": r.get("r2")}
                 for r in doc.get("per_trial", [])]
    entry = {"model": doc["model"], "ci_method": doc.get("ci_method"),
             "body_region": doc.get("body_region"), "synthetic": doc.get("synthetic"),
             "truth_available": bool(truth), "r2": doc["r2"], "rmse_N": doc["rmse_N"],
             "n_trials": doc["n_trials"], "warnings": list(doc.get("warnings", [])),
             "params": pe, "trial_spread_cv": doc.get("trial_spread_cv", {}),
             "per_trial": per_trial, "trials": trial_rows,
             "sources": [{"trial": s.get("trial"), "sha256": s.get("sha256")}
                         for s in doc.get("sources", [])]}
    return entry, series


def _strategy_entry(sid, case, run) -> dict:
    from momsafe_cli.report.checks import ESCAPE_FORCE_N

    s, d = run.summary, run.diagnostics
    ff = s.get("final_force_N")
    return {"subject": sid, "case": case, "strategy": s["strategy"],
            "compensator": s["compensator"], "success": run.success, "message": run.message,
            "peak_force_N": s.get("peak_force_N"),
            "peak_contact_momentum_Ns": s.get("peak_contact_momentum_Ns"),
            "peak_estimated_momentum_Ns": s.get("peak_estimated_momentum_Ns"),
            "final_force_N": ff, "escaped": ff is not None and ff < ESCAPE_FORCE_N,
            "adjust_engaged_s": s.get("adjust_engaged_s"), "safe_stop_s": d.get("safe_stop_s"),
            "first_contact_s": d.get("first_contact_s"),
            "final_position_mm": s.get("final_position_mm"),
            "free_motion_rms_error_mm": s.get("free_motion_rms_error_mm"),
            "free_motion_max_error_mm": s.get("free_motion_max_error_mm"),
            "steady_contact_error_mm": s.get("steady_contact_error_mm"),
            "free_motion_peak_estimated_momentum_Ns":
                s.get("free_motion_peak_estimated_momentum_Ns")}


def _derivation(crit) -> list:
    from momsafe_cli.criteria import TRANSIENT_FACTOR, get_region

    inp = crit.get("inputs") or {}
    rows = []
    region = inp.get("body_region")
    if region:
        r = get_region(region)
        contact = inp.get("contact", "transient")
        ft = TRANSIENT_FACTOR.get(contact, float("nan"))
        rows += [("Body region", region), ("Contact type", f"{contact} (f_t = {fmt_(ft)})"),
                 ("F_max (ISO/TS 15066)", f"{fmt_(r.f_max)} N"),
                 ("k (ISO/TS 15066)", f"{fmt_(r.k)} N/mm"),
                 ("E_index = (f_t F_max)² / (2k)",
                  (f"({fmt_(ft)} × {fmt_(r.f_max)} N)² / (2 × {fmt_(r.k * 1000)} N/m) = "
                   f"{fmt_(crit['E_index_J'])} J"))]
    elif crit.get("E_index_J") is not None:
        rows.append(("E_index (given)", f"{fmt_(crit['E_index_J'])} J"))
    if crit.get("E_index_J") is not None:
        rows += [("v_c (contact velocity)", f"{fmt_(crit['v_c_m_s'])} m/s"),
                 ("L_index = 2 E_index / v_c",
                  (f"2 × {fmt_(crit['E_index_J'])} J / {fmt_(crit['v_c_m_s'])} m/s = "
                   f"{fmt_(crit['L_index_Ns'])} N·s"))]
    else:
        rows += [("E_index", "n/a (L_index given directly)"),
                 ("v_c (contact velocity)", f"{fmt_(crit.get('v_c_m_s'))} m/s"),
                 ("L_index (given)", f"{fmt_(crit['L_index_Ns'])} N·s")]
    rows.append(("Source", crit["source"]))
    if inp:
        rows.append(("Inputs", json.dumps(inp, sort_keys=True)))
    return rows


def fmt_(v):
    from momsafe_cli.report.checks import fmt

    return fmt(v)


def build_summary(data) -> tuple[dict, dict]:
    """The summary dict (every number the PDF shows) and the plotting extras."""
    from momsafe_cli.report.analysis import observer_metrics
    from momsafe_cli.report.checks import all_checks, verdict_counts

    checks = all_checks(data)
    counts = verdict_counts(checks, data.failures)
    fits, series = {}, {}
    for sid in data.subjects:
        fits[sid], series[sid] = _fit_entry(sid, data.fits[sid], data.trials[sid])
    strategies, observer, eq16 = {}, {}, {}
    for sid in data.subjects:
        strategies[sid], observer[sid], eq16[sid] = {}, {}, {}
        for case, run in data.runs[sid].items():
            strategies[sid][case] = _strategy_entry(sid, case, run)
            obs, pred = observer_metrics(run)
            observer[sid][case] = obs
            eq16[sid][case] = pred
    first = data.runs[data.subjects[0]]["adjust"]
    cfg = first.config
    l_used = sorted({tuple(data.runs[s]["adjust"].summary["L_index_Ns"]) for s in data.subjects})
    pipeline = data.pipeline
    summary = {
        "format": REPORT_FORMAT,
        "title": None,
        "run_dir": data.run_dir.name,
        "pipeline": pipeline,
        "pipeline_name": (pipeline or {}).get("name") or (pipeline or {}).get("pipeline")
        or "none (stages run one by one)",
        "momsafe_version": __version__,
        "git_commit": git_commit(),
        "input_sha256": data.input_hash(),
        "software": software_versions(),
        "subjects": list(data.subjects),
        "cases": data.cases,
        "criteria": data.criteria,
        "criteria_derivation": [list(r) for r in _derivation(data.criteria)],
        "l_index_used_Ns": [list(x) for x in l_used],
        "gains": cfg.get("gains"),
        "verdict": counts,
        "checks": checks,
        "pipeline_failures": data.failures,
        "fits": fits,
        "strategies": strategies,
        "observer": observer,
        "sweep": None,
        "config": {
            "simulation": {k: v for k, v in cfg.items() if k not in ("tissue", "strategy",
                                                                       "compensator")},
            "tissue_per_subject": {s: {"tissue": data.runs[s]["adjust"].config.get("tissue"),
                                       "tissue_source":
                                           data.runs[s]["adjust"].config.get("tissue_source")}
                                   for s in data.subjects},
            "cases": {c: {"strategy": data.runs[data.subjects[0]][c].config.get("strategy"),
                          "compensator": data.runs[data.subjects[0]][c].config.get("compensator")}
                      for c in data.runs[data.subjects[0]]},
            "store": {"format_version": data.store["format_version"]},
        },
    }
    if data.sweep is not None:
        df = data.sweep
        summary["sweep"] = {
            "runs": len(df),
            "peak_contact_momentum_Ns": {"min": float(df["peak_contact_momentum_Ns"].min()),
                                         "max": float(df["peak_contact_momentum_Ns"].max())}
            if "peak_contact_momentum_Ns" in df else None,
            "final_force_N": {"min": float(df["final_force_N"].min()),
                              "max": float(df["final_force_N"].max())}
            if "final_force_N" in df else None}
    return _clean(summary), {"series": series, "eq16": eq16}


def summary_csv(summary: dict) -> str:
    """Tidy CSV of the summary's numbers."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["section", "subject", "case", "quantity", "value", "unit", "bound", "passed"])
    for k in ("momsafe_version", "git_commit", "input_sha256", "pipeline_name"):
        w.writerow(["cover", "", "", k, summary[k], "", "", ""])
    for k, v in summary["criteria"].items():
        if k != "inputs":
            w.writerow(["criteria", "", "", k, v, {"E_index_J": "J", "v_c_m_s": "m/s",
                                                   "L_index_Ns": "N*s"}.get(k, ""), "", ""])
    for k, v in (summary["gains"] or {}).items():
        w.writerow(["gains", "", "", k, json.dumps(v), "", "", ""])
    for k in ("n_checks", "passed", "failed", "all_passed"):
        w.writerow(["verdict", "", "", k, summary["verdict"][k], "", "", ""])
    for c in summary["checks"]:
        w.writerow(["check", c["subject"], c["case"], c["id"], c["value"],
                    c["unit"].replace("·", "*"), f"{c['op']} {c['bound']}", c["passed"]])
    for sid, f in summary["fits"].items():
        for k in ("r2", "rmse_N", "n_trials"):
            w.writerow(["fit", sid, "fit", k, f[k], "N" if k == "rmse_N" else "", "", ""])
        for n, p in f["params"].items():
            for k in ("value", "table1", "truth", "error_vs_truth_pct", "truth_in_ci",
                      "ci_half_width_rel"):
                unit = p["unit"] if k in ("value", "table1", "truth") else \
                    ("%" if k == "error_vs_truth_pct" else "")
                w.writerow(["fit", sid, "fit", f"{n}.{k}", p[k], unit, "", ""])
            w.writerow(["fit", sid, "fit", f"{n}.ci95_low", p["ci95"][0], p["unit"], "", ""])
            w.writerow(["fit", sid, "fit", f"{n}.ci95_high", p["ci95"][1], p["unit"], "", ""])
            cv = f["trial_spread_cv"].get(n)
            w.writerow(["fit", sid, "fit", f"{n}.trial_cv", cv, "", "", ""])
        for tr in f["trials"]:
            w.writerow(["fit", sid, tr["trial"], "rmse_N", tr["rmse_N"], "N", "", ""])
    units = {"_N": "N", "_Ns": "N*s", "_mm": "mm", "_s": "s"}
    for sec in ("strategies", "observer"):
        for sid, cases in summary[sec].items():
            for case, e in cases.items():
                for k, v in e.items():
                    if k in ("subject", "case", "message"):
                        continue
                    unit = next((u for sfx, u in units.items() if k.endswith(sfx)), "")
                    w.writerow([sec, sid, case, k,
                                json.dumps(v) if isinstance(v, list) else v, unit, "", ""])
    return buf.getvalue()


# --------------------------------------------------------------------------------- the PDF

def _pages(data, summary, extras):
    """(title, builder) for every page, in order."""
    from momsafe_cli.report import figures as F

    subjects = data.subjects
    l_plot = min(min(x) for x in summary["l_index_used_Ns"])
    pages = []
    chunks = [subjects[i:i + VERDICT_COLUMNS] for i in range(0, len(subjects),
                                                             VERDICT_COLUMNS)]
    for i, ch in enumerate(chunks):
        part = f"{i + 1} of {len(chunks)}" if len(chunks) > 1 else ""
        pages.append(("Verdict" + (f" ({part})" if part else ""),
                      lambda ch=ch, part=part, first=(i == 0): F.verdict_page(
                          summary["checks"], ch, summary["verdict"], part,
                          summary["pipeline_failures"] if first else ())))
    for sid in subjects:
        pages.append((f"Tissue identification — {sid}",
                      lambda sid=sid: F.tissue_page(sid, summary["fits"][sid],
                                                    extras["series"][sid])))
    pages.append(("Injury criterion", lambda: F.criteria_page(
        data.criteria, summary["criteria_derivation"], summary["l_index_used_Ns"][0])))
    surface = data.runs[subjects[0]]["adjust"].config.get("scenario", {}).get("surface_x_m",
                                                                              0.25)
    for sid in subjects[:DETAILED_SUBJECTS]:
        pages.append((f"Closed loop: tracking — {sid}",
                      lambda sid=sid: F.closed_loop_tracking_page(sid, data.runs[sid], surface)))
        pages.append((f"Closed loop: momentum and force — {sid}",
                      lambda sid=sid: F.closed_loop_momentum_page(sid, data.runs[sid], l_plot)))
    pages.append(("Closed loop: every subject (adjust)",
                  lambda: F.overview_page(subjects, data.runs, l_plot)))
    for sid in subjects[:DETAILED_SUBJECTS]:
        pages.append((f"Observer validation — {sid}",
                      lambda sid=sid: F.observer_page(sid, data.runs[sid],
                                                      extras["eq16"][sid])))
    obs_rows = [dict(subject=s, case=c, **summary["observer"][s][c])
                for s in subjects for c in summary["observer"][s]]
    for i in range(0, len(obs_rows), TABLE_ROWS):
        n = math.ceil(len(obs_rows) / TABLE_ROWS)
        part = f"{i // TABLE_ROWS + 1} of {n}" if n > 1 else ""
        title = "Observer validation: error, eq. 16 and lag" + (f" ({part})" if part else "")
        pages.append((title,
                      lambda rows=obs_rows[i:i + TABLE_ROWS], part=part:
                      F.observer_table_page(rows, part)))
    st_rows = [summary["strategies"][s][c] for s in subjects for c in summary["strategies"][s]]
    per = 24                       # the first page also holds the chart
    starts, i = [], 0
    while i < len(st_rows):
        n = per if not starts else TABLE_ROWS
        starts.append((i, min(i + n, len(st_rows))))
        i += n
    for k, (a, b) in enumerate(starts):
        part = f"{k + 1} of {len(starts)}" if len(starts) > 1 else ""
        pages.append(("Strategy comparison" + (f" ({part})" if part else ""),
                      lambda rows=st_rows[a:b], part=part, chart=(k == 0):
                      F.strategy_page(rows, data.cases, l_plot, part,
                                      chart=chart)))
    if data.sweep is not None and "peak_contact_momentum_Ns" in data.sweep:
        pages.append(("Parameter sweep", lambda: F.sweep_page(data.sweep)))
    pipeline_file = (summary["pipeline"] or {}).get("pipeline_file") or "<pipeline file>"
    sections = [
        ("Software", F.json_block(summary["software"])),
        ("Provenance", F.json_block({k: summary[k] for k in ("momsafe_version", "git_commit",
                                                             "input_sha256", "run_dir")})),
        ("Pipeline (pipeline.json)", F.json_block(summary["pipeline"])),
        ("Criteria (criteria.json)", F.json_block(summary["criteria"])),
        ("Simulation configuration (shared by all subjects and cases)",
         F.json_block(summary["config"]["simulation"])),
        ("Cases", F.json_block(summary["config"]["cases"])),
        ("Tissue per subject (the fitted parameters used in the simulations)",
         F.json_block(summary["config"]["tissue_per_subject"], depth=2)),
        ("Fit settings", F.json_block({s: {"model": f["model"], "ci_method": f["ci_method"],
                                           "sources": {x["trial"]: x["sha256"]
                                                       for x in f["sources"]}}
                                       for s, f in summary["fits"].items()})),
        ("Repeat this run", (f"momsafe run {pipeline_file}   (or the stages one by one:)\n"
         "momsafe ingest RAW -o RUN_DIR/store.h5\nmomsafe fit RUN_DIR/store.h5 -o RUN_DIR/fits\n"
         "momsafe criteria ... -o RUN_DIR/criteria.json\n"
         "momsafe simulate --tissue RUN_DIR/fits/<subject>/fit.json --strategy <s> "
         "[--no-compensator] -o RUN_DIR/sims/<subject>/<case>.h5\n"
         "momsafe report RUN_DIR -o reports/NAME.pdf")),
    ]
    app = F.appendix_pages(sections)
    for i, fig in enumerate(app):
        pages.append(("Appendix: configuration and software" + (f" ({i + 1})" if i else ""),
                      lambda fig=fig: fig))
    return pages


def build_report(run_dir, output, *, title: str | None = None) -> dict:
    """Build the validation report of a run directory.

    Parameters
    ----------
    run_dir : path-like
        Outputs of ingest, fit, criteria and simulate (``momsafe_cli.layout``).
    output : path-like
        The PDF to write (``reports/NAME.pdf``); ``NAME.summary.json`` and ``NAME.summary.csv`` are
        written beside it.
    title : str, optional
        Cover title (default "momsafe validation report").

    Returns
    -------
    dict
        The summary (the content of ``summary.json``) plus ``"outputs"`` (the three
        paths written) and ``"render_s"`` (neither is in the JSON file).

    Raises
    ------
    StageMissingError
        A stage's output is missing (names the command to run).
    InputError
        An older/foreign file format, or an output path that cannot be written.
    """
    import time

    t0 = time.perf_counter()
    out = Path(output)
    if out.exists() and out.is_dir():
        raise InputError("output is a directory; give a file name such as reports/NAME.pdf",
                         path=output)
    if out.suffix.lower() != ".pdf":
        raise InputError("the report is a PDF: give a file name ending in .pdf", path=output)
    from momsafe_cli.atomic import atomic_path, guard_not_raw
    from momsafe_cli.report.collect import collect

    guard_not_raw(out)
    data = collect(run_dir)
    summary, extras = build_summary(data)
    summary["title"] = title or DEFAULT_TITLE
    js_path, csv_path = summary_paths(out)

    import sys

    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:   # never switch a caller's interactive backend
        matplotlib.use("Agg")
    from matplotlib.backends.backend_pdf import PdfPages

    from momsafe_cli.report import figures as F

    date = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    with F.style():
        pages = _pages(data, summary, extras)
    total = len(pages) + 1
    contents = [(1, "Cover")] + [(i + 2, t) for i, (t, _) in enumerate(pages)]
    summary["pages"] = [t for _, t in contents]
    js_text = json.dumps(summary, indent=2, ensure_ascii=False, allow_nan=False) + "\n"
    csv_text = summary_csv(summary)
    meta = dict(summary, date=date)
    meta["dt_s"] = summary["config"]["simulation"].get("dt_s")
    footer = (f"{summary['title']} · run {summary['run_dir']} · data sha256 "
              f"{summary['input_sha256'][:12]} · momsafe {__version__}")
    with contextlib.ExitStack() as stack:
        tmp_pdf = stack.enter_context(atomic_path(out, suffix=".pdf.tmp"))
        tmp_js = stack.enter_context(atomic_path(js_path))
        tmp_csv = stack.enter_context(atomic_path(csv_path))
        with F.style(), PdfPages(tmp_pdf, metadata={
                "Title": summary["title"], "Author": "momsafe", "Subject":
                f"run {summary['run_dir']}, data sha256 {summary['input_sha256']}",
                "Creator": f"momsafe {__version__}", "CreationDate": None}) as pdf:
            fig = F.cover_page(meta, contents)
            F.footer(fig, footer, 1, total)
            pdf.savefig(fig)
            for i, (_title, make) in enumerate(pages):
                fig = make()
                F.footer(fig, footer, i + 2, total)
                pdf.savefig(fig)
                fig.clear()
        tmp_js.write_text(js_text, encoding="utf-8")
        tmp_csv.write_text(csv_text, encoding="utf-8")
    result = dict(summary)
    result["outputs"] = {"pdf": str(out), "summary_json": str(js_path),
                         "summary_csv": str(csv_path)}
    result["render_s"] = time.perf_counter() - t0
    return result
