"""Build the validation report: ``build_report(run_dir, output) -> summary``.

Writes three files atomically (temporary files beside the targets, renamed only once all three
are complete, so a failure never leaves a half-written PDF):

* ``NAME.pdf`` — the report (matplotlib, Agg backend, A4 portrait pages);
* ``NAME.summary.json`` beside ``NAME.pdf`` — every number the PDF shows (deterministic: the
  same inputs give a byte-identical file; no wall-clock date or timing in it);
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

import numpy as np

from momsafe_cli import __version__
from momsafe_cli.errors import InputError
from momsafe_cli.jsonsafe import json_ready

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


# --------------------------------------------------------------------------- summary pieces

def _fit_entry(sid, doc, trials, measured: bool = True) -> tuple[dict, list]:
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
    series: list = []
    trial_rows: list = []
    for tr in trials if measured else ():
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
             "per_trial": per_trial, "trials": trial_rows if measured else None,
             "sources": [{"trial": s.get("trial"), "sha256": s.get("sha256")}
                         for s in doc.get("sources", [])]}
    return entry, series


def _strategy_entry(sid, case, run) -> dict:
    from momsafe_cli.report.analysis import peak_estimated_force
    from momsafe_cli.report.checks import ESCAPE_FORCE_N

    s, d = run.summary, run.diagnostics
    ff = s.get("final_force_N")
    return {"subject": sid, "case": case, "strategy": s["strategy"],
            "compensator": s["compensator"], "success": run.success, "message": run.message,
            "peak_force_N": s.get("peak_force_N"),
            "peak_contact_momentum_Ns": s.get("peak_contact_momentum_Ns"),
            "peak_estimated_momentum_Ns": s.get("peak_estimated_momentum_Ns"),
            "final_force_N": ff,
            # the run's outcome (docs/model.md §5.6); run files without one: the force alone
            "escaped": (s["outcome"] == "escaped" if "outcome" in s
                        else ff is not None and ff < ESCAPE_FORCE_N),
            "adjust_engaged_s": s.get("adjust_engaged_s"), "safe_stop_s": d.get("safe_stop_s"),
            "engaged_s": s.get("engaged_s"),
            "first_contact_s": d.get("first_contact_s"),
            "final_position_mm": s.get("final_position_mm"),
            "free_motion_rms_error_mm": s.get("free_motion_rms_error_mm"),
            "free_motion_max_error_mm": s.get("free_motion_max_error_mm"),
            "steady_contact_error_mm": s.get("steady_contact_error_mm"),
            "free_motion_peak_estimated_momentum_Ns":
                s.get("free_motion_peak_estimated_momentum_Ns"),
            "peak_estimated_force_N": peak_estimated_force(run)}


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


#: The pages drawn from what ``build_summary(data, measured=False)`` leaves out (the fit curves
#: and the observer figures), and the cover, which shows the whole summary.
MEASURED_PAGES = frozenset({"cover_page", "tissue_page", "observer_page", "observer_table_page"})


def build_summary(data, measured: bool = True) -> tuple[dict, dict]:
    """The summary dict (every number the PDF shows) and the plotting extras.

    ``measured=False`` leaves out what takes time to compute: the fit curves (the tissue model
    run over every trial: ``fits.*.trials`` None, no ``series``) and the observer figures (eq. 16
    over every run: ``observer`` None, no ``eq16``); every page but :data:`MEASURED_PAGES` can be
    drawn from the rest, while they are computed (:func:`build_report`)."""
    from momsafe_cli.report.analysis import observer_metrics
    from momsafe_cli.report.checks import all_checks, verdict_counts

    checks = all_checks(data)
    counts = verdict_counts(checks, data.failures)
    fits, series = {}, {}
    for sid in data.subjects:
        fits[sid], series[sid] = _fit_entry(sid, data.fits[sid], data.trials[sid], measured)
    strategies: dict = {}
    observer: dict | None = {} if measured else None
    eq16: dict = {}
    for sid in data.subjects:
        strategies[sid] = {}
        if observer is not None:
            observer[sid], eq16[sid] = {}, {}
        for case, run in data.runs[sid].items():
            strategies[sid][case] = _strategy_entry(sid, case, run)
            if observer is not None:
                observer[sid][case], eq16[sid][case] = observer_metrics(run)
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
            "simulation": {k: v for k, v in cfg.items()     # per subject or case: below
                           if k not in ("tissue", "tissue_source", "strategy", "compensator")},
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
    return json_ready(summary), ({"series": series, "eq16": eq16} if measured else {})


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

def _chunks(items: list, first: int, rest: int) -> list:
    """``items`` cut into pages of ``first`` then ``rest`` items (at least one page)."""
    out: list = []
    i = 0
    while i < len(items) or not out:
        n = first if not out else rest
        out.append(items[i:i + n])
        i += n
    return out


def _part(i: int, n: int) -> str:
    return f"{i + 1} of {n}" if n > 1 else ""


def _only(runs: dict, *names) -> dict:
    """The runs with only the signals a page draws (less to hash and to send to a worker)."""
    import dataclasses

    return {k: dataclasses.replace(r, signals={n: r.signals[n] for n in names},
                                   units={n: r.units[n] for n in names})
            for k, r in runs.items()}


def _pages(data, summary, extras) -> list:
    """Every page after the cover, in order: a :class:`~momsafe_cli.report.render.PageSpec`
    (page function and the data it draws) each; the :data:`MEASURED_PAGES` without their data
    (``args`` empty) if the summary was built without (``measured=False``)."""
    from momsafe_cli.report.render import PageSpec

    measured = summary["observer"] is not None

    def page(title, fn, args=(), kwargs=None):
        """The page; ``args`` may be a function giving them (called only if measured)."""
        if fn in MEASURED_PAGES and not measured:
            return PageSpec(title, fn)
        return PageSpec(title, fn, args() if callable(args) else args, kwargs or {})

    subjects = data.subjects
    l_plot = min(min(x) for x in summary["l_index_used_Ns"])
    pages = []
    chunks = _chunks(subjects, VERDICT_COLUMNS, VERDICT_COLUMNS)
    for i, ch in enumerate(chunks):
        part = _part(i, len(chunks))
        pages.append(page("Verdict" + (f" ({part})" if part else ""), "verdict_page",
                              (summary["checks"], ch, summary["verdict"], part,
                               summary["pipeline_failures"] if i == 0 else ())))
    for sid in subjects:
        pages.append(page(f"Tissue identification — {sid}", "tissue_page",
                              lambda sid=sid: (sid, summary["fits"][sid],
                                               extras["series"][sid])))
    pages.append(page("Injury criterion", "criteria_page",
                          (data.criteria, summary["criteria_derivation"],
                           summary["l_index_used_Ns"][0])))
    surface = data.runs[subjects[0]]["adjust"].config.get("scenario", {}).get("surface_x_m",
                                                                              0.25)
    for sid in subjects[:DETAILED_SUBJECTS]:
        runs = data.runs[sid]
        pages.append(page(f"Closed loop: tracking — {sid}", "closed_loop_tracking_page",
                              (sid, _only(runs, "x", "x_d"), surface)))
        pages.append(page(f"Closed loop: momentum and force — {sid}",
                              "closed_loop_momentum_page",
                              (sid, _only(runs, "L_ext", "L_hat", "F_ext"), l_plot)))
    pages.append(page("Closed loop: every subject (adjust)", "overview_page",
                          (subjects, _only({s: data.runs[s]["adjust"] for s in subjects},
                                           "L_ext", "L_hat", "F_ext"), l_plot)))
    for sid in subjects[:DETAILED_SUBJECTS]:
        shown = [c for c in ("adjust", "none") if c in data.runs[sid]]
        pages.append(page(f"Observer validation — {sid}", "observer_page",
                              lambda sid=sid, shown=shown: (
                                  sid, _only({c: data.runs[sid][c] for c in shown}, "L_ext",
                                             "L_hat"),
                                  {c: extras["eq16"][sid][c] for c in shown},
                                  {c: summary["observer"][sid][c] for c in shown})))
    obs_rows = [dict(subject=s, case=c, **(summary["observer"][s][c] if measured else {}))
                for s in subjects for c in data.runs[s]]
    chunks = _chunks(obs_rows, TABLE_ROWS, TABLE_ROWS)
    for i, rows in enumerate(chunks):
        part = _part(i, len(chunks))
        pages.append(page("Observer validation: error, eq. 16 and lag"
                              + (f" ({part})" if part else ""), "observer_table_page",
                              (rows, part)))
    st_rows = [summary["strategies"][s][c] for s in subjects for c in summary["strategies"][s]]
    chunks = _chunks(st_rows, 24, TABLE_ROWS)        # the first page also holds the charts
    for i, rows in enumerate(chunks):
        part = _part(i, len(chunks))
        pages.append(page("Strategy comparison" + (f" ({part})" if part else ""),
                              "strategy_page", (rows, data.cases, l_plot, part),
                              {"chart": i == 0,
                               "safe_stop_force_N": (summary["gains"] or {}).get(
                                   "safe_stop_force")}))
    if data.sweep is not None and "peak_contact_momentum_Ns" in data.sweep:
        cols = ("L_index_x_Ns", "l_index_Ns", "v_c_m_s", "peak_contact_momentum_Ns",
                "final_force_N")
        sweep = {c: np.asarray(data.sweep[c], float) for c in cols if c in data.sweep}
        pages.append(page("Parameter sweep", "sweep_page", (sweep,)))
    scenario = _scenario_of(data)
    if scenario is not None and scenario.get("name") != "paper-clamp":
        rows = [{"subject": sid, "case": case,
                 **{k: run.summary.get(k) for k in (
                     "outcome", "peak_contact_momentum_Ns", "peak_force_N", "force_limit_N",
                     "criterion_met", "force_criterion_met")}}
                for sid in data.subjects for case, run in data.runs[sid].items()]
        pages.append(page(f"Scenario: {scenario['name']}", "scenario_page",
                              (scenario, rows)))
    if data.map is not None:
        pages += _map_pages(data.map)
    for i, blocks in enumerate(_paginate(_appendix_blocks(data, summary))):
        part = str(i + 1) if i else ""
        pages.append(page("Appendix: configuration and software"
                              + (f" ({part})" if part else ""), "appendix_page", (blocks, part)))
    return pages


def _scenario_of(data) -> dict | None:
    """The scenario of the run's simulations (the configuration of the first run file)."""
    for sid in data.subjects:
        for run in data.runs[sid].values():
            return run.config.get("scenario")
    return None


def _map_pages(m: dict) -> list:
    """The robustness map's pages (momsafe_cli.maps.figures), one per strategy and metric."""
    from momsafe_cli.report.render import PageSpec

    strategies = m["spec"]["strategies"]
    pages = [("Robustness map", ("summary", ""))]
    for s in strategies:
        pages += [(f"Robustness map: delivered momentum — {s}", ("delivered_over_L_index", s)),
                  (f"Robustness map: peak force — {s}", ("force_over_limit", s)),
                  (f"Robustness map: outcome — {s}", ("outcome", s))]
    pages += [(f"Robustness map: {s} − {strategies[0]}", ("difference", s))
              for s in strategies[1:]]
    return [PageSpec(title, "map_page", (m, kind, s), {"title": title})
            for title, (kind, s) in pages]


# ----------------------------------------------------------------------------- the appendix

def repository_path(pipeline_file: str) -> str:
    """The pipeline file as ``momsafe run`` is given it from the repository root
    (``pipelines/NAME.toml``), when it is one of the repository's; otherwise as recorded."""
    repo = Path(__file__).resolve().parents[2]
    p = Path(pipeline_file)
    for cand in (p, repo / p, repo / "pipelines" / p.name):
        if cand.is_file():
            try:
                return cand.resolve().relative_to(repo).as_posix()
            except ValueError:
                return str(cand)
    return pipeline_file


def _flat(doc: dict, prefix: str = "") -> list:
    """(dotted key, value) of every leaf of a nested dict."""
    out = []
    for k, v in doc.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and v:
            out += _flat(v, key)
        else:
            out.append((key, v))
    return out


def _appendix_blocks(data, summary) -> list:
    """The appendix as tables: [{"heading", "header", "rows", "widths"}, ...]."""
    from momsafe_cli.report.checks import fmt
    from momsafe_cli.report.figures import PARAMS, param_label, param_unit, value_text
    from momsafe_cli.units import unit

    def kv(doc, special=None):
        special = special or {}
        return [(param_label(k), special[k] if k in special else value_text(v, k))
                for k, v in _flat(doc)]

    def pairs(heading, name, items):
        """Name/value items two to a row."""
        half = math.ceil(len(items) / 2)
        left, right = items[:half], items[half:] + [("", "")] * (2 * half - len(items))
        return {"heading": heading, "header": [name, "Value", name, "Value"],
                "rows": [a + b for a, b in zip(left, right)], "widths": [0.8, 1.2, 0.8, 1.2]}

    blocks = []
    prov = [("software", ", ".join(f"{k} {v}" for k, v in summary["software"].items())),
            ("git commit", summary["git_commit"]), ("input data sha256", summary["input_sha256"]),
            ("run directory", summary["run_dir"])]
    blocks.append({"heading": "Software and provenance", "header": ["Item", "Value"],
                   "rows": prov, "widths": [0.25, 0.75]})
    pipeline = summary["pipeline"]
    sim = summary["config"]["simulation"]
    dt = sim.get("dt_s")
    pipeline_file = repository_path((pipeline or {}).get("pipeline_file") or "") or None
    if pipeline:
        special = {"dt_s": f"default (the simulation's step, {fmt_(dt)} s)"
                   if pipeline.get("dt_s") is None else value_text(pipeline["dt_s"], "dt_s")}
        if pipeline_file:
            special["pipeline_file"] = pipeline_file
        rows = kv(pipeline, special)
    else:
        rows = [("pipeline", "none (the stages were run one by one)")]
    blocks.append(pairs("Pipeline (pipeline.json)", "Option", rows))
    blocks.append(pairs("Criterion (criteria.json)", "Field", kv(summary["criteria"])))
    scen = dict(sim.get("scenario") or {})
    segments = scen.pop("segments", [])
    blocks.append(pairs("Scenario (shared by all subjects and cases)", "Parameter", kv(scen)))
    if segments:
        seg_rows = [(g.get("name", ""), fmt_(g.get("t0_s")), fmt_(g.get("t1_s")),
                     value_text(g.get("start_m")), value_text(g.get("end_m")),
                     g.get("profile", "")) for g in segments]
        blocks.append({"heading": "Scenario path segments",
                       "header": ["Segment", "t0 [s]", "t1 [s]", "start (x, y) [m]",
                                  "end (x, y) [m]", "profile"],
                       "rows": seg_rows, "widths": [0.8, 0.7, 0.7, 1.6, 1.6, 0.9]})
    rows = []
    for group in ("arm", "gains"):
        for k, v in (sim.get(group) or {}).items():
            meaning = PARAMS.get(k, ("", ""))[1]
            rows.append((f"{group}.{k}", value_text(v), unit(param_unit(k)) or "—", meaning))
    meanings = {"dt_s": "control and integration step", "record_dt_s": "record spacing",
                "exponents": PARAMS["exponents"][1], "L_index_Ns": "momentum limit per axis"}
    for k, v in sim.items():
        if k in ("scenario", "arm", "gains", "criteria"):
            continue
        rows.append((param_label(k), value_text(v), param_unit(k) or "—", meanings.get(k, "")))
    if "criteria" in sim:
        rows.append(("criteria", "the record above (criteria.json)", "", ""))
    blocks.append({"heading": "Arm, gains and step (shared by all subjects and cases)",
                   "header": ["Parameter", "Value", "Unit", "Meaning"], "rows": rows,
                   "widths": [0.9, 1.1, 0.6, 1.8]})
    blocks.append({"heading": "Cases", "header": ["Case", "Strategy", "Compensator"],
                   "rows": [(c, v.get("strategy"), value_text(v.get("compensator")))
                            for c, v in summary["config"]["cases"].items()],
                   "widths": [1, 1, 1]})
    tissue = summary["config"]["tissue_per_subject"]
    names = list(next(iter(summary["fits"].values()))["params"])
    units = {n: next(iter(summary["fits"].values()))["params"][n]["unit"] for n in names}
    rows = [(s, e.get("tissue_source") or "—",
             *[fmt((e.get("tissue") or {}).get(n), fixed=True) for n in names])
            for s, e in tissue.items()]
    blocks.append({"heading": "Tissue per subject (the fitted parameters its simulations used)",
                   "header": ["Subject", "Source"] + [f"{n} [{unit(units[n])}]" for n in names],
                   "rows": rows, "widths": [0.7, 0.8] + [1.0] * len(names)})
    rows = []
    for s, f in summary["fits"].items():
        for i, src in enumerate(f["sources"] or [{"trial": "—", "sha256": "—"}]):
            first = i == 0
            rows.append((s if first else "", f["model"] if first else "",
                         f["ci_method"] if first else "", src["trial"], src["sha256"]))
    blocks.append({"heading": "Fit settings and source files",
                   "header": ["Subject", "Model", "CI method", "Trial", "sha256"],
                   "rows": rows, "widths": [0.6, 0.8, 0.9, 0.5, 4.2]})
    from momsafe_cli.report.collect import criteria_command, simulate_flags

    crit = summary["criteria"]
    criteria_cmd = criteria_command(crit, "RUN_DIR/criteria.json")
    cmds = [(f"momsafe run {pipeline_file}" if pipeline_file else
             "momsafe run pipelines/NAME.toml", "the whole run (from the repository root)"),
            ("momsafe ingest RAW -o RUN_DIR/store.h5", "or the stages one by one:"),
            ("momsafe fit RUN_DIR/store.h5 --out-dir RUN_DIR/fits", ""),
            (criteria_cmd, ""),
            (("momsafe simulate --tissue RUN_DIR/fits/<subject>/fit.json --strategy <s> "
              f"[--no-compensator] {simulate_flags(sim, crit)} "
              "-o RUN_DIR/sims/<subject>/<case>.h5"), "every case (Cases above)"),
            ("momsafe report RUN_DIR -o reports/NAME.pdf", "")]
    blocks.append({"heading": "Repeat this run", "header": ["Command", "Note"], "rows": cmds,
                   "widths": [3.2, 1.0]})
    return blocks


#: Fewest rows of a table left on a page when it continues on the next one.
MIN_SPLIT_ROWS = 4


def _paginate(blocks: list) -> list:
    """Blocks in pages; a block taller than what is left of a page continues on the next
    (with at least :data:`MIN_SPLIT_ROWS` rows on each side), a short one moves whole."""
    from momsafe_cli.report.figures import BOTTOM, TOP, appendix_block_height

    room = TOP - BOTTOM - 0.02
    pages: list = []
    current: list = []
    left = room
    for b in blocks:
        rows, head = list(b["rows"]), b["heading"]
        while rows:
            n = len(rows)
            while n > 0 and appendix_block_height(dict(b, rows=rows[:n])) > left:
                n -= 1
            if n < len(rows) and (n < MIN_SPLIT_ROWS or len(rows) - n < MIN_SPLIT_ROWS):
                n = 0 if current else max(n, 1)      # move it whole to a fresh page
            if n == 0:
                pages.append(current)
                current, left = [], room
                continue
            current.append(dict(b, heading=head, rows=rows[:n]))
            left -= appendix_block_height(current[-1])
            rows, head = rows[n:], b["heading"] + " (continued)"
    if current:
        pages.append(current)
    return pages


# ------------------------------------------------------------------------------ the report

def page_footer(summary: dict) -> str:
    """The footer of every page.  No title: a page does not change with the title (the cover
    shows it), so `momsafe report` reuses the pages `momsafe run` drew under the pipeline's."""
    return (f"run {summary['run_dir']} · data sha256 {summary['input_sha256'][:12]} · "
            f"momsafe {__version__}")


def build_report(run_dir, output, *, title: str | None = None, progress=None,
                 workers: int | None = None, cache: bool = True) -> dict:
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
    progress : callable, optional
        ``progress(done, total)``, called once per page as it is drawn or reused.
    workers : int, optional
        Processes that draw the pages (default: the CPUs available, at most 4; 1 draws in
        this process).  The PDF is the same whatever the number.
    cache : bool
        Reuse the pages whose content did not change since the last build from this run
        directory (kept in ``RUN_DIR/.momsafe/report-pages``).

    Returns
    -------
    dict
        The summary (the content of ``summary.json``) plus ``"outputs"`` (the three paths
        written and ``"page_cache"``: its folder and how many pages were drawn / reused, with
        how many worker processes) and ``"render_s"`` (neither is in the JSON file).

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
    from momsafe_cli.atomic import atomic_path, check_writable
    from momsafe_cli.report.collect import collect, map_paths
    from momsafe_cli.report.pdfjoin import join_pdfs
    from momsafe_cli.report.render import (
        CACHE_DIR,
        PageJob,
        PagePool,
        PageSpec,
        render_pages,
    )

    check_writable(out)             # before drawing: an unusable path fails in no time
    cache_dir = Path(run_dir) / CACHE_DIR if cache else None
    cold = cache_dir is None or not any(cache_dir.glob("*.pdf"))    # every page to draw
    # The workers import matplotlib (the first one the map pages' modules too) while this reads.
    first = ("map_page",) if cold and map_paths(run_dir)[0].is_file() else ()
    with PagePool(workers, eager=cold, first_pages=first) as pool:
        data = collect(run_dir)
        # First every page but the MEASURED_PAGES, drawn while this process computes those.
        summary, extras = build_summary(data, measured=False)
        date = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
        specs = _pages(data, summary, extras)
        total = len(specs) + 1
        contents = [(1, "Cover")] + [(i + 2, p.title) for i, p in enumerate(specs)]
        footer = page_footer(summary)
        jobs = [None] + [None if p.fn in MEASURED_PAGES else PageJob(p, i + 2, total, footer)
                         for i, p in enumerate(specs)]

        def measured_pages() -> dict:
            nonlocal summary
            summary, extras = build_summary(data)
            summary["title"] = title or DEFAULT_TITLE
            summary["pages"] = [t for _, t in contents]
            full = _pages(data, summary, extras)
            if [p.title for p in full] != [p.title for p in specs]:
                raise RuntimeError("the report's pages changed with its measured figures")
            meta = dict(summary, date=date)
            meta["dt_s"] = summary["config"]["simulation"].get("dt_s")
            cover = PageSpec("Cover", "cover_page", (meta, contents))
            return {i: PageJob(p, i + 1, total, footer)
                    for i, p in enumerate([cover] + full) if jobs[i] is None}

        pages, stats = render_pages(jobs, pool=pool, progress=progress, cache_dir=cache_dir,
                                    rest=measured_pages)
    js_path, csv_path = summary_paths(out)
    js_text = json.dumps(summary, indent=2, ensure_ascii=False, allow_nan=False) + "\n"
    csv_text = summary_csv(summary)
    pdf = join_pdfs(pages, {
        "Title": summary["title"], "Author": "momsafe",
        "Subject": f"run {summary['run_dir']}, data sha256 {summary['input_sha256']}",
        "Creator": f"momsafe {__version__}"})
    with contextlib.ExitStack() as stack:
        tmp_pdf = stack.enter_context(atomic_path(out, suffix=".pdf.tmp"))
        tmp_js = stack.enter_context(atomic_path(js_path))
        tmp_csv = stack.enter_context(atomic_path(csv_path))
        tmp_pdf.write_bytes(pdf)
        tmp_js.write_text(js_text, encoding="utf-8")
        tmp_csv.write_text(csv_text, encoding="utf-8")
    result = dict(summary)
    result["outputs"] = {"pdf": str(out), "summary_json": str(js_path),
                         "summary_csv": str(csv_path),
                         "page_cache": {"dir": None if cache_dir is None else str(cache_dir),
                                        "drawn": stats["drawn"], "reused": stats["reused"],
                                        "workers": stats["workers"]}}
    result["render_s"] = time.perf_counter() - t0
    return result
