"""The verdict: every check as data (name, measured value, bound, unit, pass/fail).

Each subject is checked on its ``adjust`` run (the controller under test) and its fit.  The
bounds are named constants here and explained in docs/report.md; a failed check is always
listed as failed.

=========================  ====================================================  =============
check                      measured                                              bound
=========================  ====================================================  =============
simulations completed      runs that finished without diverging                  all
observer accuracy          RMS over the run of |L̂_ext − L_ext| (adjust)          ≤ 0.10 L_index
peak estimated momentum    max |L̂_c| after contact (adjust)                      ≤ 1.02 L_index
peak true momentum         max |L_c| = max |∫F_ext dt| (adjust)                  ≤ L_index
escape                     final contact force (adjust)                          < 0.5 N
free-motion tracking       RMS of |e| before contact (adjust)                    < 1 mm
false-alarm margin         peak |L̂| before contact / L_index (adjust)            < 1
fit quality: R²            R² of the global tissue fit                           ≥ 0.95
fit quality: CI extent     largest distance of a 95 % CI end from its value      ≤ 0.5
numerical convergence      change of peak |L_c| when dt is halved (adjust)       ≤ 1 %
=========================  ====================================================  =============
"""

from __future__ import annotations

import math

#: Observer RMS error |L̂_ext − L_ext| allowed, as a fraction of L_index [-].
OBSERVER_RMS_FRACTION = 0.10
#: Peak estimated contact momentum allowed under adjust, as a multiple of L_index [-]
#: (eq. 18 engages at L_index; 2 % covers the discrete step's overshoot).
PEAK_ESTIMATED_FACTOR = 1.02
#: Peak true contact momentum allowed under adjust, as a multiple of L_index [-].
PEAK_TRUE_FACTOR = 1.0
#: Final contact force below which the subject has escaped the clamp [N].
ESCAPE_FORCE_N = 0.5
#: Free-motion RMS tracking error allowed [mm].
FREE_MOTION_RMS_MM = 1.0
#: Peak phantom |L̂| before contact allowed, as a fraction of L_index [-].
FALSE_ALARM_FRACTION = 1.0
#: Minimum R² of a tissue fit [-].
FIT_R2_MIN = 0.95
#: Largest relative distance of a 95 % CI end from the fitted value [-]: the fit's own
#: "poorly identified" rule (``tissue.fit.WIDE_CI`` with ``tissue.fit.ci_extent``).
FIT_CI_EXTENT_MAX = 0.5

#: Allowed relative change of the peak contact momentum when the step is halved [-]
#: (docs/model.md §6).
STEP_HALVING_MAX = 0.01

#: Check id -> (title, unit), in table order.
CHECKS = {
    "sims_completed": ("Simulations completed", "runs"),
    "observer_rms": ("Observer accuracy: RMS |L̂−L_ext|", "N·s"),
    "peak_estimated": ("Peak estimated |L̂_c| (adjust)", "N·s"),
    "peak_true": ("Peak true |L_c| (adjust)", "N·s"),
    "escape": ("Escape: final force (adjust)", "N"),
    "free_motion": ("Free-motion tracking RMS", "mm"),
    "false_alarm": ("False-alarm margin: peak |L̂| before contact / L_index", "—"),
    "fit_r2": ("Fit quality: R²", "—"),
    "fit_ci": ("Fit quality: max CI extent / value", "—"),
    "convergence": ("Numerical convergence: Δ peak |L_c| at dt/2", "—"),
    "outcome": ("Outcome escaped (adjust): 1 = yes", "—"),
    "force_criterion": ("Peak contact force (adjust) vs F_max", "N"),
    "bounded_peak_true": ("Peak true |L_c| (bounded)", "N·s"),
    "bounded_outcome": ("Outcome escaped (bounded): 1 = yes", "—"),
}

#: Why each bound: one line per check (shown under the verdict table, docs/report.md).
RATIONALE = {
    "sims_completed": "every case of the subject ran to the end without diverging; a diverged "
                      "run's numbers are meaningless",
    "observer_rms": "RMS over the whole run of |L̂_ext − L_ext| (every control step, phantom of "
                    "the singular start included) within 10 % of L_index: the estimate the "
                    "adjustment relies on is close to the truth",
    "peak_estimated": "the adjustment loop (eq. 18) engages when |L̂_c| exceeds L_index; 2 % "
                      "allows for the discrete step's overshoot",
    "peak_true": "the momentum really delivered, ∫F dt, must not exceed L_index; it lags the "
                 "estimate by about K2/K1 · F (eq. 17), so it can fail while the estimate passes",
    "escape": "final contact force below 0.5 N: the subject is no longer clamped",
    "free_motion": "RMS tracking error before contact below 1 mm: the controller follows the "
                   "path in free motion",
    "false_alarm": "peak phantom |L̂| before contact (leaving the singular start, docs/model.md §4) "
                   "below L_index: it must not trigger the adjustment",
    "fit_r2": "the tissue model explains at least 95 % of the force variance",
    "fit_ci": "both ends of every fitted parameter's 95 % CI within ±50 % of its value "
              "(the rule by which the fit flags a parameter poorly identified)",
    "convergence": "halving the control step changes the peak true contact momentum by less "
                   "than 1 % (docs/model.md §6): the numbers are not an artefact of the step",
    "outcome": "the run ends escaped (the arm at rest, and the contact ended or the arm "
               "withdrawn at least half-way out of the commanded compression), not pinned "
               "(at rest under 0.5 N but still held), clamped, moving or diverged "
               "(docs/model.md §5.6)",
    "force_criterion": "the peak contact force stays within the body region's F_max (ISO/TS "
                       "15066; 2 F_max for a free limb)",
    "bounded_peak_true": "the strategy built to bound the delivered momentum (docs/model.md §9) "
                         "keeps ∫F dt within L_index",
    "bounded_outcome": "and lets the subject escape",
}

OP_SYMBOLS = {"<=": "≤", "<": "<", ">=": "≥"}

_OPS = {"<=": lambda v, b: v <= b, "<": lambda v, b: v < b, ">=": lambda v, b: v >= b}


def fmt(v, digits: int = 4, fixed: bool = False) -> str:
    """The one number format of the report (PDF text, summary notes and tests).

    ``digits`` significant figures; by default trailing zeros are dropped (12, 0.25: how given
    values such as gains and bounds read), with ``fixed=True`` they are kept (12.00, 0.2500),
    so that every measured value in a table shows the same precision and 12.004 never reads
    as a round 12.
    """
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (list, tuple)):
        return "(" + ", ".join(fmt(x, digits, fixed) for x in v) + ")"
    if isinstance(v, int):
        return str(v)
    v = float(v)
    if not math.isfinite(v):
        return "n/a"
    if v == 0:
        return "0"
    s = f"{v:#.{digits}g}" if fixed else f"{v:.{digits}g}"
    if fixed and "e" not in s:
        s = s.rstrip(".")
    return s.replace("e-0", "e-").replace("e+0", "e")


def margin(check: dict) -> float | None:
    """How far a check's value lies inside its bound, in the check's unit: bound − value for
    an upper bound (≤, <), value − bound for a lower bound (≥); negative when it fails."""
    if check["value"] is None or not math.isfinite(check["value"]):
        return None
    if check["op"] == ">=":
        return check["value"] - check["bound"]
    return check["bound"] - check["value"]


def _check(cid, subject, value, bound, op, note="", case="adjust"):
    title, unit = CHECKS[cid]
    ok = value is not None and math.isfinite(float(value)) and _OPS[op](float(value), bound)
    out = {"id": cid, "name": title, "subject": subject, "case": case,
           "value": None if value is None else float(value), "bound": float(bound), "op": op,
           "unit": unit, "passed": bool(ok), "note": note}
    out["margin"] = margin(out)
    return out


def ci_half_widths(fit_doc) -> dict:
    """Relative 95 % CI half-width (hi − lo) / (2 value) per parameter [-]."""
    out = {}
    for name, p in fit_doc["params"].items():
        lo, hi = p["ci95"]
        out[name] = (hi - lo) / (2.0 * p["value"])
    return out


def subject_checks(subject: str, fit_doc: dict, runs: dict) -> list:
    """The checks of one subject (``runs``: case -> CaseRun, must hold ``adjust``)."""
    adj = runs["adjust"]
    s, d = adj.summary, adj.diagnostics
    li = min(s["L_index_Ns"])
    n_ok = sum(1 for r in runs.values() if r.success)
    failed = [c for c, r in runs.items() if not r.success]
    out = [_check("sims_completed", subject, n_ok, len(runs), ">=",
                  note=("diverged: " + ", ".join(f"{c} ({runs[c].message})" for c in failed))
                  if failed else f"{n_ok} of {len(runs)} cases", case="all")]
    out.append(_check("observer_rms", subject, s["observer_rms_error_Ns"],
                      OBSERVER_RMS_FRACTION * li, "<=",
                      note=f"bound {OBSERVER_RMS_FRACTION:g} L_index; includes the phantom of "
                           "the singular start"))
    out.append(_check("peak_estimated", subject, s["peak_estimated_momentum_Ns"],
                      PEAK_ESTIMATED_FACTOR * li, "<=",
                      note=f"bound {PEAK_ESTIMATED_FACTOR:g} L_index (eq. 18 engages at "
                           "L_index)"))
    gains = adj.config.get("gains", {})
    k1 = gains.get("k1", [400.0])[0]
    k2 = gains.get("k2", [40.0])[0]
    lag_excess = k2 / k1 * (s["peak_force_N"] or 0.0)
    out.append(_check("peak_true", subject, s["peak_contact_momentum_Ns"],
                      PEAK_TRUE_FACTOR * li, "<=",
                      note=f"eq. 17 lag allows ≈ K2/K1·F_peak = {fmt(lag_excess)} N·s above "
                           "the estimate"))
    out.append(_check("escape", subject, s["final_force_N"], ESCAPE_FORCE_N, "<",
                      note="force at the end of the run"))
    out.append(_check("free_motion", subject, s["free_motion_rms_error_mm"],
                      FREE_MOTION_RMS_MM, "<", note="0 s to the nominal contact time"))
    out.append(_check("false_alarm", subject, d.get("free_motion_false_alarm_fraction"),
                      FALSE_ALARM_FRACTION, "<",
                      note=f"phantom {fmt(s['free_motion_peak_estimated_momentum_Ns'])} N·s "
                           "while leaving the singular start (docs/model.md §4)"))
    out.append(_check("fit_r2", subject, fit_doc["r2"], FIT_R2_MIN, ">=",
                      note=f"RMSE {fmt(fit_doc['rmse_N'])} N", case="fit"))
    from momsafe_cli.tissue.fit import ci_extent

    ext = {n: ci_extent(p["value"], *p["ci95"]) for n, p in fit_doc["params"].items()}
    worst = max(ext, key=lambda n: ext[n])
    out.append(_check("fit_ci", subject, ext[worst], FIT_CI_EXTENT_MAX, "<=",
                      note=f"widest: {worst}", case="fit"))
    if "outcome" in s:  # run files of this version (docs/model.md §5.6)
        out.append(_check("outcome", subject, 1.0 if s["outcome"] == "escaped" else 0.0, 1.0,
                          ">=", note=s["outcome"]))
        out.append(_check("force_criterion", subject, s["peak_force_N"], s["force_limit_N"],
                          "<=", note=f"{s['body_region']} ({s['scenario']})"))
    if "bounded" in runs:
        b = runs["bounded"].summary
        out.append(_check("bounded_peak_true", subject, b["peak_contact_momentum_Ns"],
                          PEAK_TRUE_FACTOR * li, "<=", note="docs/model.md §9",
                          case="bounded"))
        out.append(_check("bounded_outcome", subject,
                          1.0 if b.get("outcome") == "escaped" else 0.0, 1.0, ">=",
                          note=str(b.get("outcome")), case="bounded"))
    sh = d.get("step_halving")
    if sh is not None:  # recorded by `momsafe run` / `simulate --check-step`
        out.append(_check("convergence", subject, sh["relative_change"], STEP_HALVING_MAX,
                          "<=", note=f"dt = {fmt(sh['dt_s'])} s vs dt/2"))
    return out


def all_checks(data) -> list:
    """Every check of every subject of a :class:`~momsafe_cli.report.collect.ReportData`."""
    out = []
    for sid in data.subjects:
        out.extend(subject_checks(sid, data.fits[sid], data.runs[sid]))
    return out


def verdict_counts(checks, pipeline_failures=()) -> dict:
    """Pass/fail counts; any failed pipeline item (a subject missing from the report) also
    makes the verdict not all-passed."""
    passed = sum(1 for c in checks if c["passed"])
    return {"n_checks": len(checks), "passed": passed, "failed": len(checks) - passed,
            "all_passed": passed == len(checks) and not pipeline_failures,
            "pipeline_failures": len(pipeline_failures),
            "failed_checks": [f"{c['subject']}: {c['id']}" for c in checks if not c["passed"]]}
