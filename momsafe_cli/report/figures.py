"""The report's pages: one function per page, each taking plain data and returning a
:class:`matplotlib.figure.Figure` of A4 portrait size.

House style in one place (:data:`STYLE`, :func:`style`, :func:`page`, :func:`caption`,
:func:`table`): DejaVu Sans, 8 pt text, a bold page title with its section, units in brackets on
every axis, and under each figure a caption that says what to look at.  Figures are built with
:class:`~matplotlib.figure.Figure` directly (no pyplot state), so they can be rendered by any
backend; signals are decimated to at most :data:`MAX_POINTS` points per line.
"""

from __future__ import annotations

import contextlib
import json
import textwrap
from typing import TYPE_CHECKING

import numpy as np

from momsafe_cli.report.analysis import decimate
from momsafe_cli.report.checks import CHECKS, OP_SYMBOLS, RATIONALE, fmt

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: A4 portrait [in].
A4 = (8.27, 11.69)
#: Most points drawn per line.
MAX_POINTS = 4000
#: Text and figure style (matplotlib rcParams), applied while pages are built and saved.
STYLE = {
    "font.family": "DejaVu Sans", "font.size": 8, "axes.titlesize": 9, "axes.labelsize": 8,
    "xtick.labelsize": 7, "ytick.labelsize": 7, "legend.fontsize": 7, "legend.frameon": False,
    "lines.linewidth": 1.0, "axes.grid": True, "grid.alpha": 0.3, "grid.linewidth": 0.5,
    "axes.spines.top": False, "axes.spines.right": False, "pdf.fonttype": 42,
    "svg.fonttype": "none", "axes.titleweight": "bold", "axes.titlelocation": "left",
}
#: Height of one table row on the strategy pages (figure fraction).
ROW_H = 0.0205
#: One colour per strategy case, everywhere.
CASE_COLORS = {"adjust": "#1b7837", "none": "#b2182b", "no-compensator": "#e08214",
               "safe-stop": "#2166ac"}
CASE_LABELS = {"adjust": "adjust (eq. 18)", "none": "none", "no-compensator": "no compensator",
               "safe-stop": "safe stop"}
PASS_BG, FAIL_BG, HEAD_BG, NA_BG = "#d9f0d3", "#f4a6a6", "#e0e0e0", "#f5f5f5"
LEFT, RIGHT = 0.09, 0.95
SUBJECT_COLORS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02",
                  "#a6761d", "#666666")


@contextlib.contextmanager
def style():
    """The house style as an rcParams context."""
    import matplotlib

    with matplotlib.rc_context(STYLE):
        yield


def page(title: str, section: str = "") -> Figure:
    """An empty A4 page with its title and section header."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=A4)
    if section:
        fig.text(LEFT, 0.972, section.upper(), size=7, color="#666666")
    fig.text(LEFT, 0.952, title, size=13, weight="bold", va="center")
    fig.add_artist(_hline(fig, 0.938))
    return fig


def _hline(fig, y):
    from matplotlib.lines import Line2D

    return Line2D([LEFT, RIGHT], [y, y], transform=fig.transFigure, color="#999999", lw=0.6)


def footer(fig, text: str, number: int, total: int) -> None:
    """Page footer: run description and page number."""
    fig.text(LEFT, 0.02, text, size=6.5, color="#666666")
    fig.text(RIGHT, 0.02, f"page {number} of {total}", size=6.5, color="#666666", ha="right")


def caption(fig, y: float, text: str, width: int = 118) -> float:
    """Wrapped caption starting at figure height ``y`` (top); returns the y below it."""
    lines = textwrap.wrap(text, width)
    fig.text(LEFT, y, "\n".join(lines), size=7.5, va="top", style="italic", color="#222222",
             linespacing=1.35)
    return y - 0.0145 * len(lines) - 0.006


def paragraph(fig, y, text, width=110, size=8.0, **kw) -> float:
    lines = []
    for para in text.split("\n"):
        lines.extend(textwrap.wrap(para, width) or [""])
    fig.text(LEFT, y, "\n".join(lines), size=size, va="top", linespacing=1.3, **kw)
    return y - 0.0155 * len(lines) * size / 8.0 - 0.006


def table(fig, rect, header, rows, col_widths=None, fontsize=7.0, colours=None,
          align=None, header_lines=1):
    """A grid table filling ``rect`` = [left, bottom, width, height] (figure fraction)."""
    ax = fig.add_axes(rect)
    ax.axis("off")
    n = len(header)
    col_widths = col_widths or [1.0 / n] * n
    tot = sum(col_widths)
    col_widths = [w / tot for w in col_widths]
    cells = [[str(c) for c in r] for r in rows]
    tab = ax.table(cellText=cells or [[""] * n], colLabels=header, colWidths=col_widths,
                   bbox=[0, 0, 1, 1], cellLoc="center")
    tab.auto_set_font_size(False)
    tab.set_fontsize(fontsize)
    for (r, c), cell in tab.get_celld().items():
        cell.set_linewidth(0.4)
        cell.set_edgecolor("#888888")
        if r == 0:
            cell.set_facecolor(HEAD_BG)
            cell.get_text().set_weight("bold")
        elif colours is not None:
            cell.set_facecolor(colours[r - 1][c] or "white")
        if align and align[c] == "left":
            cell.get_text().set_ha("left")
            cell.PAD = 0.02
    return ax


def _ax(fig, rect, xlabel, ylabel, title=""):
    ax = fig.add_axes(rect)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    return ax


# ----------------------------------------------------------------------------------- cover

def cover_page(meta: dict, contents: list) -> Figure:
    """Title, provenance, gains, criterion and the verdict headline; ``contents``: page titles."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=A4)
    fig.text(LEFT, 0.90, meta["title"], size=20, weight="bold")
    sub = "Observer, tissue fits and safety strategies against ground truth"
    if meta["title"] != "momsafe validation report":
        sub = "momsafe validation report — " + sub[0].lower() + sub[1:]
    fig.text(LEFT, 0.875, sub, size=10, color="#444444")
    fig.add_artist(_hline(fig, 0.862))
    v = meta["verdict"]
    colour = "#1b7837" if v["all_passed"] else "#b2182b"
    head = (f"VERDICT: all {v['n_checks']} checks passed" if v["all_passed"] else
            f"VERDICT: {v['failed']} of {v['n_checks']} checks FAILED ({v['passed']} passed)")
    fig.text(LEFT, 0.835, head, size=12, weight="bold", color=colour, va="center")
    crit = meta["criteria"]
    li = crit["L_index_Ns"]
    rows = [
        ("Pipeline", meta["pipeline_name"]),
        ("Run directory", meta["run_dir"]),
        ("Report date", meta["date"]),
        ("momsafe version", meta["momsafe_version"]),
        ("Git commit", meta["git_commit"]),
        ("Input data sha256", meta["input_sha256"]),
        ("Subjects", f"{len(meta['subjects'])}: {', '.join(meta['subjects'])}"),
        ("Cases", ", ".join(meta["cases"])),
        ("Criterion source", crit["source"]),
        ("L_index", f"{fmt(li)} N·s per axis"
                    + ("" if crit.get("E_index_J") is None else
                       f"  (E_index {fmt(crit['E_index_J'])} J, v_c {fmt(crit['v_c_m_s'])} m/s)")),
    ]
    table(fig, [LEFT, 0.56, RIGHT - LEFT, 0.25], ["Item", "Value"], rows,
          col_widths=[0.25, 0.75], fontsize=7.5, align=["left", "left"])
    g = meta["gains"]
    grows = [("K_p", fmt(g["kp"][0]), fmt(g["kp"][1]), "1/s²", "integral gain on ∫e (eq. 19)"),
             ("K_d", fmt(g["kd"][0]), fmt(g["kd"][1]), "1/s", "proportional gain on e"),
             ("K1", fmt(g["k1"][0]), fmt(g["k1"][1]), "1/s²", "observer integral gain (eq. 13)"),
             ("K2", fmt(g["k2"][0]), fmt(g["k2"][1]), "1/s", "observer proportional gain"),
             ("g_c", fmt(g["gc"]), "", "rad/s", "pseudo-derivative cut-off (eq. 26)"),
             ("α", fmt(g["alpha"]), "", "1/kg²", "regularisation threshold (eq. 27)"),
             ("safe-stop force", fmt(g["safe_stop_force"]), "", "N", "|F̂| threshold of safe stop"),
             ("dt", fmt(meta["dt_s"]), "", "s", "control and integration step")]
    fig.text(LEFT, 0.535, "Controller gains (x, y)", size=9, weight="bold")
    table(fig, [LEFT, 0.37, RIGHT - LEFT, 0.155], ["Gain", "x", "y", "Unit", "Meaning"], grows,
          col_widths=[0.16, 0.12, 0.12, 0.1, 0.5], fontsize=7.5,
          align=["left", "center", "center", "center", "left"])
    fig.text(LEFT, 0.345, "Contents", size=9, weight="bold")
    y = 0.33
    per_col = 14
    for i, (num, title) in enumerate(contents):
        col, row = divmod(i, per_col)
        fig.text(LEFT + col * 0.44, y - row * 0.0155, f"{num:>3}  {title}", size=7.5,
                 family="DejaVu Sans Mono", va="top")
    return fig


# --------------------------------------------------------------------------------- verdict

def _unit(check) -> str:
    return "" if check["unit"] in ("—", "runs") else f" {check['unit']}"


def verdict_page(checks: list, subjects: list, counts: dict, part: str = "",
                 failures: list = ()) -> Figure:
    """The table of checks (rows) by subject (columns): measured value and PASS/FAIL; then the
    pipeline items that failed (their subjects are not in the table)."""
    fig = page("Verdict" + (f" ({part})" if part else ""), "2  Verdict")
    colour = "#1b7837" if counts["all_passed"] else "#b2182b"
    if counts["failed"]:
        msg = f"{counts['failed']} of {counts['n_checks']} checks FAILED; {counts['passed']} passed."
    else:
        msg = f"All {counts['n_checks']} checks passed."
    if counts.get("pipeline_failures"):
        msg += f" {counts['pipeline_failures']} pipeline item(s) FAILED (listed below)."
    fig.text(LEFT, 0.915, msg, size=10, weight="bold", color=colour)
    by = {(c["subject"], c["id"]): c for c in checks}
    ids = [cid for cid in CHECKS if any((s, cid) in by for s in subjects)]
    header = ["Check", "Bound"] + list(subjects)
    rows, colours = [], []
    for cid in ids:
        cs = [by.get((s, cid)) for s in subjects]
        present = [c for c in cs if c is not None]
        bounds = {fmt(c["bound"]) for c in present}
        unit = present[0]["unit"]
        u = "" if unit in ("—", "runs") else f" {unit}"
        bound = (f"{OP_SYMBOLS[present[0]['op']]} "
                 f"{bounds.pop()}{u}" if len(bounds) == 1 else "per subject")
        row = [textwrap.fill(present[0]["name"], 30), bound]
        col = [None, None]
        for c in cs:
            if c is None:
                row.append("—")
                col.append(NA_BG)
                continue
            row.append(f"{fmt(c['value'])}\n{'PASS' if c['passed'] else 'FAIL'}")
            col.append(PASS_BG if c["passed"] else FAIL_BG)
        rows.append(row)
        colours.append(col)
    ns = len(subjects)
    h = min(0.042 * (len(rows) + 1), 0.45)
    table(fig, [LEFT, 0.89 - h, RIGHT - LEFT, h], header, rows,
          col_widths=[2.6, 1.3] + [1.0] * ns, fontsize=7.0, colours=colours,
          align=["left", "center"] + ["center"] * ns)
    y = caption(fig, 0.88 - h, "Each cell is the measured value on the subject's adjust run "
                "(fit rows: the tissue fit), green if it passes and red if it fails against the "
                "bound in the second column. A failed check is listed as failed; its reason "
                "follows. Bounds are named constants (momsafe_cli/report/checks.py) explained "
                "in docs/report.md.", width=130)
    failed = [c for c in checks if not c["passed"] and c["subject"] in subjects]
    if failed:
        fig.text(LEFT, y - 0.004, "Failed checks", size=9, weight="bold", color="#b2182b",
                 va="top")
        y -= 0.024
        shown = 8
        lines = [f"{c['subject']}  {c['name']}: {fmt(c['value'])}{_unit(c)}, bound "
                 f"{OP_SYMBOLS[c['op']]} {fmt(c['bound'])}{_unit(c)} — {c['note']}"
                 for c in failed[:shown]]
        if len(failed) > shown:
            lines.append(f"... and {len(failed) - shown} more: "
                         + ", ".join(f"{c['subject']} {c['id']}" for c in failed[shown:]))
        y = paragraph(fig, y, "\n".join(lines), width=135, size=7.0)
    if failures:
        fig.text(LEFT, y - 0.004, "Pipeline failures: not in this report", size=9,
                 weight="bold", color="#b2182b", va="top")
        y -= 0.024
        lines = [f"{f['id']} ({f['status']}): {f['message']}" for f in failures[:8]]
        if len(failures) > 8:
            lines.append(f"... and {len(failures) - 8} more (see the summary file)")
        y = paragraph(fig, y, "\n".join(lines), width=135, size=7.0)
    fig.text(LEFT, y - 0.008, "What each check measures", size=9, weight="bold", va="top")
    expl = "\n".join(f"• {CHECKS[cid][0]}: {RATIONALE[cid]}." for cid in ids)
    paragraph(fig, y - 0.028, expl, width=135, size=7.0)
    return fig


# --------------------------------------------------------------------------------- tissue

def tissue_page(subject: str, fit: dict, series: list) -> Figure:
    """Fitted parameters ± CI beside Table I and the truth; measured vs model force per trial
    with residuals (the paper's Fig. 5); trial-to-trial spread.

    ``fit``: the subject's summary entry; ``series``: (trial, t [s], measured [N], model [N]).
    """
    fig = page(f"Tissue identification — {subject}", "3  Tissue identification")
    synth = fit["truth_available"]
    header = ["Parameter", "Unit", "Fit", "95 % CI", "Table I", "Fit /\nTable I"]
    if synth:
        header += ["Truth", "Error vs\ntruth", "Truth\nin CI"]
    header += ["Trial\nCV"]
    rows = []
    colours = []
    for name, p in fit["params"].items():
        row = [name, p["unit"], fmt(p["value"]), f"[{fmt(p['ci95'][0])}, {fmt(p['ci95'][1])}]",
               fmt(p["table1"]), fmt(p["value"] / p["table1"], 3)]
        col = [None] * len(row)
        if synth:
            row += [fmt(p["truth"]), f"{fmt(p['error_vs_truth_pct'], 3)} %",
                    "yes" if p["truth_in_ci"] else "no"]
            col += [None, None, None if p["truth_in_ci"] else "#fde0c5"]
        cv = fit["trial_spread_cv"].get(name)
        row.append("n/a" if cv is None else f"{fmt(100 * cv, 3)} %")
        col.append(None)
        rows.append(row)
        colours.append(col)
    table(fig, [LEFT, 0.76, RIGHT - LEFT, 0.16], header, rows, fontsize=6.8, colours=colours,
          col_widths=[1.0, 1.0, 1.1, 1.9, 1.0, 0.9] + ([1.1, 1.0, 0.8] if synth else []) + [0.9])
    y = caption(fig, 0.75,
                f"Global fit ({fit['model']} model, {fit['n_trials']} trials, CI method "
                f"{fit['ci_method']}): R² = {fmt(fit['r2'])}, RMSE = {fmt(fit['rmse_N'])} N. "
                "Compare the fit with Table I (the paper's subject) and, for synthetic subjects, "
                "with the truth: the 95 % CI should cover it (orange: it does not). Trial CV is "
                "the spread of the per-trial fits (std/mean)."
                + (f" Warnings: {'; '.join(fit['warnings'])}." if fit["warnings"] else
                   " No fit warnings."))
    ax = _ax(fig, [LEFT + 0.02, 0.47, RIGHT - LEFT - 0.02, y - 0.49], "",
             "contact force F [N]", "Measured (thin) and model (thick) force over each trial")
    axr = _ax(fig, [LEFT + 0.02, 0.345, RIGHT - LEFT - 0.02, 0.1], "time since contact [s]",
              "residual [N]")
    axi = ax.inset_axes([0.3, 0.17, 0.4, 0.42])
    axi.set_title("ramp and peak, first 0.4 s", fontsize=7, loc="left")
    axi.set_xlabel("time since contact [s]", fontsize=6.5)
    axi.set_ylabel("F [N]", fontsize=6.5)
    axi.tick_params(labelsize=6)
    for i, (name, t, meas, model) in enumerate(series):
        c = SUBJECT_COLORS[i % len(SUBJECT_COLORS)]
        t0 = t - t[0]
        td, md, fd = decimate(t0, meas, model, max_points=1500)
        ax.plot(td, md, "-", lw=0.5, color=c, alpha=0.45, label=f"{name} measured")
        ax.plot(td, fd, "-", color=c, lw=1.4, label=f"{name} model")
        tr, rr = decimate(t0, meas - model, max_points=1500)
        axr.plot(tr, rr, "-", color=c, lw=0.5, alpha=0.8)
        m = t0 <= 0.4
        axi.plot(t0[m], meas[m], "-", lw=0.5, color=c, alpha=0.5)
        axi.plot(t0[m], model[m], "-", color=c, lw=1.4)
    ax.legend(ncol=len(series), loc="upper right")
    ax.tick_params(labelbottom=False)
    axr.axhline(0, color="k", lw=0.5)
    axr.sharex(ax)
    y = caption(fig, 0.305,
                "Force of every trial from contact through the end of the hold (the fit window; "
                "the retraction is excluded). Look for the model following the ramp peak and the "
                "slow relaxation; the residuals (measured − model) should scatter around 0 with "
                "no trend. Per-trial RMSE of the global fit: "
                + ", ".join(f"{r['trial']} {fmt(r['rmse_N'])} N" for r in fit["trials"]) + ".")
    axs = _ax(fig, [LEFT + 0.02, 0.105, RIGHT - LEFT - 0.02, y - 0.14], "",
              "per-trial fit / global fit [-]", "Trial-to-trial spread")
    names = list(fit["params"])
    for i, tr in enumerate(fit["per_trial"]):
        if not tr.get("params"):
            continue
        vals = [tr["params"][n] / fit["params"][n]["value"] for n in names]
        axs.plot(np.arange(len(names)) + 0.08 * (i - 1), vals, "o", ms=4,
                 color=SUBJECT_COLORS[i % len(SUBJECT_COLORS)], label=tr["trial"])
    for j, n in enumerate(names):
        p = fit["params"][n]
        lo, hi = p["ci95"][0] / p["value"], p["ci95"][1] / p["value"]
        axs.plot([j, j], [lo, hi], "-", color="k", lw=3, alpha=0.25)
    axs.axhline(1.0, color="k", lw=0.6)
    axs.set_xticks(range(len(names)), names)
    axs.legend(loc="lower left", ncol=4, fontsize=6.5)
    caption(fig, 0.072, "Each trial fitted alone, relative to the global fit (grey bar: the "
            "global 95 % CI). Per-trial values outside the grey bar mean the trials disagree "
            "more than the fit's uncertainty.", width=125)
    return fig


# -------------------------------------------------------------------------------- criteria

def criteria_page(crit: dict, derivation: list, l_index_used: list) -> Figure:
    """Body region, E_index, v_c, L_index and how L_index was derived."""
    fig = page("Injury criterion: energy → momentum", "4  Criteria")
    rows = [(k, v) for k, v in derivation]
    table(fig, [LEFT, 0.62, RIGHT - LEFT, 0.28], ["Quantity", "Value"], rows,
          col_widths=[0.35, 0.65], fontsize=8, align=["left", "left"])
    y = caption(fig, 0.61, "How the momentum limit was obtained (MODEL.md §2): L_index = "
                "2 E_index / v_c, with E_index = (f_t F_max)² / (2k) from the ISO/TS 15066 body "
                "model when a body region is given. The simulations used L_index = "
                f"{fmt(l_index_used)} N·s per axis.")
    ax = _ax(fig, [LEFT + 0.03, 0.2, RIGHT - LEFT - 0.05, y - 0.26], "contact velocity v_c [m/s]",
             "L_index [N·s]", "Momentum limit against contact velocity")
    e = crit.get("E_index_J")
    v0 = crit["v_c_m_s"]
    li = crit["L_index_Ns"]
    li = min(li) if isinstance(li, list) else li
    if e is not None:
        v = np.linspace(0.05, 1.0, 200)
        ax.plot(v, 2 * e / v, color="#2166ac", label=f"L_index = 2·{fmt(e)} J / v_c")
        ax.set_ylim(0, max(2 * e / 0.1, 1.5 * li))
    ax.axhline(li, color="#b2182b", ls="--", lw=0.8, label=f"L_index = {fmt(li)} N·s")
    ax.plot([v0], [li], "o", color="#b2182b")
    ax.legend()
    caption(fig, 0.15, "The criterion's operating point (dot). A faster approach lowers the "
            "momentum limit for the same energy limit; the momentum limit is what the adjustment "
            "loop (eq. 18) bounds.")
    return fig


# ----------------------------------------------------------------------------- closed loop

def _sig(run, name, axis=None, scale=1.0):
    y = np.asarray(run.signals[name], float)
    if axis is not None:
        y = y[:, axis]
    return y * scale


def closed_loop_tracking_page(subject: str, runs: dict, surface_x_m: float) -> Figure:
    """x and y tracking over time and the x–y path with the tissue surface (Fig. 7 a–c)."""
    fig = page(f"Closed loop: tracking — {subject}", "5  Closed loop")
    w = RIGHT - LEFT - 0.02
    ax1 = _ax(fig, [LEFT + 0.02, 0.77, w * 0.55, 0.14], "time t [s]", "x [mm]",
              "x over the whole run")
    ax1z = _ax(fig, [LEFT + 0.02 + w * 0.64, 0.77, w * 0.36, 0.14], "time t [s]", "x [mm]",
               "x around contact")
    ax2 = _ax(fig, [LEFT + 0.02, 0.57, w, 0.14], "time t [s]", "y [mm]", "y over the whole run")
    first = next(iter(runs.values()))
    t = np.asarray(first.t)
    xd = _sig(first, "x_d", None, 1000.0)
    td, xdx, xdy = decimate(t, xd[:, 0], xd[:, 1], max_points=MAX_POINTS)
    xs = surface_x_m * 1000
    for ax in (ax1, ax1z):
        ax.plot(td, xdx, "k--", lw=0.8, label="desired x_d")
        ax.axhline(xs, color="#8c510a", lw=0.8, ls=":", label="tissue surface x_s")
    ax2.plot(td, xdy, "k--", lw=0.8, label="desired y_d")
    order = [c for c in runs if c != "adjust"] + (["adjust"] if "adjust" in runs else [])
    for case in order:
        r = runs[case]
        x = _sig(r, "x", None, 1000.0)
        lw = 1.4 if case == "adjust" else 1.0
        tt, xx, yy = decimate(np.asarray(r.t), x[:, 0], x[:, 1], max_points=MAX_POINTS)
        for ax in (ax1, ax1z):
            ax.plot(tt, xx, color=CASE_COLORS[case], lw=lw, label=CASE_LABELS[case])
        ax2.plot(tt, yy, color=CASE_COLORS[case], lw=lw, label=CASE_LABELS[case])
    ax1z.set_xlim(9.8, float(t[-1]))
    ax1z.set_ylim(xs - 15, xs + 45)
    ax1.legend(ncol=2, loc="lower right", fontsize=6.5)
    ax2.legend(ncol=3, loc="lower right")
    finals = {c: r.summary.get("final_position_mm", [None])[0] for c, r in runs.items()}
    others = [c for c in runs if c != "adjust"]
    text = ("Desired (dashed) and actual end-effector position for every case. Look at the free "
            "motion (0–10.4 s): every case follows the path. Right: after contact (10.4 s)")
    if "adjust" in runs:
        text += (f" the adjust case backs off to x = {fmt(finals['adjust'])} mm "
                 f"({fmt(finals['adjust'] - xs)} mm beyond the surface x_s = {fmt(xs)} mm, but "
                 "with zero force: the tissue recovers more slowly than the arm retreats)")
    if others:
        text += (", while " + ", ".join(CASE_LABELS[c] for c in others) + " stay pressed in "
                 "(final x " + ", ".join(fmt(finals[c]) for c in others) + " mm)")
    y = caption(fig, 0.525, text + ".")
    ax3 = _ax(fig, [LEFT + 0.04, 0.11, 0.36, y - 0.16], "x [mm]", "y [mm]",
              "Path in the plane")
    ax4 = _ax(fig, [LEFT + 0.52, 0.11, 0.34, y - 0.16], "x [mm]", "y [mm]",
              "Path near the tissue")
    for ax in (ax3, ax4):
        ax.plot(xdx, xdy, "k--", lw=0.8, label="desired path")
    for case in order:
        r = runs[case]
        x = _sig(r, "x", None, 1000.0)
        _, xx, yy = decimate(np.asarray(r.t), x[:, 0], x[:, 1], max_points=MAX_POINTS)
        for ax in (ax3, ax4):
            ax.plot(xx, yy, color=CASE_COLORS[case], lw=1.4 if case == "adjust" else 1.0,
                    label=CASE_LABELS[case])
    for ax in (ax3, ax4):
        ax.axvspan(xs, xs + 60, color="#dfc27d", alpha=0.4, lw=0, label="tissue (x > x_s)")
        ax.axvline(xs, color="#8c510a", lw=1.0)
    ax3.set_xlim(-60, xs + 60)
    ax3.set_ylim(-400, 30)
    ax3.set_aspect("equal", adjustable="box")
    ax4.set_xlim(xs - 20, xs + 40)
    ax4.set_ylim(-6, 6)
    ax4.legend(loc="lower left", fontsize=6.5)
    caption(fig, 0.075, f"The arm starts fully stretched at (0, −370) mm (a singular pose), "
            f"moves up to (150, 0) mm and approaches the tissue surface at x_s = {fmt(xs)} mm "
            "along y = 0 at v_c; the tissue (shaded) lies beyond x_s.", width=125)
    return fig


def closed_loop_momentum_page(subject: str, runs: dict, l_index: float) -> Figure:
    """L̂ and true L_ext against L_index, and the contact force (Fig. 7 d–e)."""
    fig = page(f"Closed loop: momentum and force — {subject}", "5  Closed loop")
    panels = [("With and without the adjustment loop", ("adjust", "none")),
              ("With and without the compensator (no adjustment)", ("none", "no-compensator")),
              ("Safe stop (|F̂| > threshold freezes the setpoint)", ("safe-stop", "adjust"))]
    y0 = 0.905
    h = 0.155
    w = RIGHT - LEFT - 0.02
    for k, (title, cases) in enumerate(panels):
        ax = _ax(fig, [LEFT + 0.02, y0 - h, w, h], "time t [s]",
                 "contact momentum L_c,x [N·s]", title)
        axz = ax.inset_axes([0.06, 0.5, 0.3, 0.45]) if k == 0 else None
        if cases[0] not in runs:
            ax.set_axis_off()
            ax.text(0.5, 0.5, f"case {cases[0]} not run", transform=ax.transAxes,
                    ha="center", va="center", size=9, color="#666666")
            if axz is not None:
                axz.set_axis_off()
            y0 -= h + 0.055
            continue
        for case in cases:
            r = runs.get(case)
            if r is None:
                continue
            t = np.asarray(r.t)
            m = t >= 9.5
            tt, lt, lh = decimate(t[m], -_sig(r, "L_ext", 0)[m], -_sig(r, "L_hat", 0)[m],
                                  max_points=MAX_POINTS)
            ax.plot(tt, lt, color=CASE_COLORS[case], label=f"{CASE_LABELS[case]}: true L_c")
            ax.plot(tt, lh, "--", color=CASE_COLORS[case],
                    label=f"{CASE_LABELS[case]}: estimate L̂_c")
            if axz is not None:
                axz.plot(tt, lt, color=CASE_COLORS[case])
                axz.plot(tt, lh, "--", color=CASE_COLORS[case])
        ax.axhline(l_index, color="k", lw=0.8, ls=":", label=f"L_index = {fmt(l_index)} N·s")
        if axz is not None:
            axz.axhline(l_index, color="k", lw=0.8, ls=":")
            axz.set_xlim(10.3, 12.5)
            axz.set_ylim(0, 1.3 * l_index)
            axz.set_title("zoom: reaching L_index", fontsize=6.5, loc="left")
            axz.tick_params(labelsize=6)
        ax.legend(ncol=1, loc="center right" if k == 0 else "upper left", fontsize=6.5)
        ax.set_xlim(9.5, None)
        y0 -= h + 0.055
    axf = _ax(fig, [LEFT + 0.02, y0 - 0.13, w, 0.13], "time t [s]", "contact force F [N]",
              "Contact force, all cases")
    for case, r in runs.items():
        t = np.asarray(r.t)
        m = t >= 9.5
        tt, ff = decimate(t[m], -_sig(r, "F_ext", 0)[m], max_points=MAX_POINTS)
        axf.plot(tt, ff, color=CASE_COLORS[case], label=CASE_LABELS[case],
                 lw=1.4 if case == "adjust" else 1.0)
    axf.set_xlim(9.5, None)
    axf.legend(ncol=4, loc="lower right", fontsize=6.5)
    caption(fig, y0 - 0.165,
            "Contact momentum delivered to the human, L_c = −L_ext (solid: the true ∫F dt; "
            "dashed: the observer's estimate) against L_index (dotted). Look at the adjust case "
            "(green): the estimate stops at L_index, the true momentum overshoots it by the "
            "observer lag (eq. 17) and the force drops to 0 (the subject escapes). Without "
            "adjustment the momentum keeps growing while the clamp persists, with or without "
            "the compensator and after a safe stop.")
    return fig


def overview_page(subjects: list, runs: dict, l_index: float) -> Figure:
    """Every subject's adjust run: true and estimated contact momentum and force."""
    fig = page("Closed loop: every subject (adjust)", "5  Closed loop")
    ax = _ax(fig, [LEFT + 0.02, 0.56, RIGHT - LEFT - 0.02, 0.34], "time t [s]",
             "contact momentum L_c,x [N·s]", "True (solid) and estimated (dashed) momentum")
    axf = _ax(fig, [LEFT + 0.02, 0.17, RIGHT - LEFT - 0.02, 0.30], "time t [s]",
              "contact force F [N]", "Contact force")
    for i, s in enumerate(subjects):
        r = runs[s]["adjust"]
        c = SUBJECT_COLORS[i % len(SUBJECT_COLORS)]
        t = np.asarray(r.t)
        m = (t >= 10.2) & (t <= 13.0)
        tt, lt, lh, ff = decimate(t[m], -_sig(r, "L_ext", 0)[m], -_sig(r, "L_hat", 0)[m],
                                  -_sig(r, "F_ext", 0)[m], max_points=MAX_POINTS)
        ax.plot(tt, lt, color=c, label=s)
        ax.plot(tt, lh, "--", color=c)
        axf.plot(tt, ff, color=c, label=s)
    ax.axhline(l_index, color="k", lw=0.8, ls=":", label=f"L_index = {fmt(l_index)} N·s")
    ax.legend(ncol=4, loc="lower right")
    axf.legend(ncol=4, loc="upper right")
    caption(fig, 0.13, "All subjects' fitted tissues under the adjustment loop, around contact. "
            "Look for every estimate stopping at L_index and every force returning to 0; the "
            "true momentum's overshoot above L_index differs between subjects with the tissue's "
            "stiffness (a stiffer tissue loads faster, so the lag costs more momentum).")
    return fig


# -------------------------------------------------------------------------------- observer

def observer_page(subject: str, runs: dict, eq16: dict) -> Figure:
    """L̂ against the true L_ext and the eq. 16 prediction over time, and the errors."""
    fig = page(f"Observer validation — {subject}", "6  Observer validation")
    y0 = 0.91
    for case in ("adjust", "none"):
        r = runs.get(case)
        if r is None:
            continue
        t = np.asarray(r.t)
        m = t >= 10.0
        ax = _ax(fig, [LEFT + 0.02, y0 - 0.17, RIGHT - LEFT - 0.02, 0.17], "time t [s]",
                 "L_c,x [N·s]", f"{CASE_LABELS[case]}: estimate, truth and eq. 16")
        tt, lt, lh, lq = decimate(t[m], -_sig(r, "L_ext", 0)[m], -_sig(r, "L_hat", 0)[m],
                                  -eq16[case][m, 0], max_points=MAX_POINTS)
        ax.plot(tt, lt, color="k", lw=1.2, label="true L_c")
        ax.plot(tt, lh, color=CASE_COLORS[case], lw=1.2, label="observer L̂_c")
        ax.plot(tt, lq, ":", color="#7570b3", lw=1.5, label="eq. 16 applied to true L_c")
        ax.set_xlim(10.0, 13.0 if case == "adjust" else float(t[-1]))
        ax.legend(loc="lower right")
        if case != "adjust":
            axz = ax.inset_axes([0.06, 0.55, 0.3, 0.4])
            zm = (tt >= 10.3) & (tt <= 11.3)
            axz.plot(tt[zm], lt[zm], color="k", lw=1.2)
            axz.plot(tt[zm], lh[zm], color=CASE_COLORS[case], lw=1.2)
            axz.plot(tt[zm], lq[zm], ":", color="#7570b3", lw=1.5)
            axz.set_title("zoom: the lag after contact", fontsize=6.5, loc="left")
            axz.tick_params(labelsize=6)
        y0 -= 0.225
    ax = _ax(fig, [LEFT + 0.02, y0 - 0.19, RIGHT - LEFT - 0.02, 0.17], "time t [s]",
             "error [N·s]", "Observer error over the whole run (adjust)")
    r = runs["adjust"]
    engaged = r.summary.get("adjust_engaged_s")
    t = np.asarray(r.t)
    e = np.linalg.norm(_sig(r, "L_hat") - _sig(r, "L_ext"), axis=1)
    q = np.linalg.norm(_sig(r, "L_hat") - eq16["adjust"], axis=1)
    tt, ee, qq = decimate(t, e, q, max_points=MAX_POINTS)
    ax.plot(tt, ee, color="#b2182b", label="|L̂ − L_ext|")
    ax.plot(tt, qq, ":", color="#7570b3", lw=1.4, label="|L̂ − eq. 16 prediction|")
    tc = r.diagnostics.get("first_contact_s")
    if tc is not None:
        ax.axvline(tc, color="#8c510a", lw=0.8, ls="--", label=f"first contact {fmt(tc)} s")
    ax.legend(loc="upper right")
    caption(fig, y0 - 0.235,
            "Top: during contact the estimate follows the true momentum with the lag of the "
            "second-order filter eq. 16, L̂ = K1 (s² + K2 s + K1)⁻¹ L_ext (dotted): where the "
            "dotted and coloured lines coincide, the observer behaves as designed. Bottom: the "
            "error before contact is the phantom momentum of the singular start (M̄ is "
            "regularised there, MODEL.md §4), not a contact; during contact it is the lag. "
            f"Once the adjustment moves the arm (adjust, from {fmt(engaged)} s) the observer "
            "departs "            "from eq. 16, which assumes a constant Jacobian: it estimates the joint-space "
            "impulse mapped through the new pose, so it settles below the true ∫F dt "
            "(docs/model.md §6).")
    return fig


def observer_table_page(rows: list, part: str = "") -> Figure:
    """RMS/peak observer error, agreement with eq. 16 and lag, per subject and case."""
    fig = page("Observer validation: error, eq. 16 and lag" + (f" ({part})" if part else ""),
               "6  Observer validation")
    header = ["Subject", "Case", "RMS err\nrun [N·s]", "Peak err\nrun [N·s]",
              "RMS err\ncontact [N·s]", "Peak err\ncontact [N·s]", "RMS vs eq.16\ncontact [N·s]",
              "Lag meas.\n[s]", "Lag eq.16\nK2/K1 [s]"]
    cells = [[r["subject"], r["case"], fmt(r["rms_error_Ns"]), fmt(r["peak_error_Ns"]),
              fmt(r["contact_rms_error_Ns"]), fmt(r["contact_peak_error_Ns"]),
              fmt(r["contact_eq16_rms_Ns"]), fmt(r["lag_measured_s"]), fmt(r["lag_eq16_s"])]
             for r in rows]
    h = min(0.028 * (len(cells) + 1.5), 0.8)
    table(fig, [LEFT, 0.91 - h, RIGHT - LEFT, h], header, cells, fontsize=7,
          col_widths=[0.8, 1.2, 1, 1, 1, 1, 1.1, 0.8, 0.9])
    caption(fig, 0.89 - h,
            "Whole-run errors (accumulated at every control step) include the phantom momentum "
            "of the singular start; contact errors start at first contact. 'RMS vs eq. 16' is "
            "the distance between the observer and eq. 16 applied to the true L_ext: small "
            "means the observer is the designed linear filter of the truth. Measured lag: the "
            "time shift that best aligns L̂_c,x with the true L_c,x during contact (least "
            "squares, 1 ms resolution); the eq. 16 prediction is its low-frequency group delay "
            "K2/K1.")
    return fig


# -------------------------------------------------------------------------------- strategy

def strategy_page(rows: list, cases: list, l_index: float, part: str = "",
                  chart: bool = True) -> Figure:
    """The four strategies: peak force, peak true and estimated momentum, final force, escape."""
    fig = page("Strategy comparison" + (f" ({part})" if part else ""), "7  Strategy comparison")
    y = 0.91
    if chart:
        ax1 = _ax(fig, [LEFT + 0.02, 0.70, 0.38, 0.2], "", "peak true |L_c| [N·s]",
                  "Peak true contact momentum")
        ax2 = _ax(fig, [LEFT + 0.5, 0.70, 0.36, 0.2], "", "final force [N]",
                  "Final contact force")
        for j, case in enumerate(cases):
            vals = [r for r in rows if r["case"] == case]
            pl = [r["peak_contact_momentum_Ns"] for r in vals
                  if r["peak_contact_momentum_Ns"] is not None]
            ff = [r["final_force_N"] for r in vals if r["final_force_N"] is not None]
            for ax, v in ((ax1, pl), (ax2, ff)):
                if v:
                    ax.bar(j, np.mean(v), color=CASE_COLORS[case], alpha=0.6, width=0.6)
                    ax.plot(np.full(len(v), j) + np.linspace(-0.15, 0.15, len(v)), v, "k.",
                            ms=3)
        ax1.axhline(l_index, color="k", ls=":", lw=0.8, label=f"L_index = {fmt(l_index)} N·s")
        ax1.legend(loc="upper left")
        from momsafe_cli.report.checks import ESCAPE_FORCE_N
        ax2.axhline(ESCAPE_FORCE_N, color="k", ls=":", lw=0.8,
                    label=f"escape bound {fmt(ESCAPE_FORCE_N)} N")
        ax2.legend(loc="upper left")
        for ax in (ax1, ax2):
            ax.set_xticks(range(len(cases)), [CASE_LABELS[c] for c in cases], rotation=15)
        y = caption(fig, 0.655, "Bars: mean over subjects; dots: each subject. Look at the "
                    "adjust bar: its momentum stays near L_index and its final force is 0 (the "
                    "subject escapes); the baselines keep pressing and accumulate momentum.") - 0.01
    header = ["Subject", "Case", "Peak force\n[N]", "Peak true\n|L_c| [N·s]",
              "Peak est.\n|L̂_c| [N·s]", "Final force\n[N]", "Escaped", "Adjust at /\nstop at [s]",
              "Final x\n[mm]"]
    cells, colours = [], []
    for r in rows:
        when = r["adjust_engaged_s"] if r["case"] == "adjust" else r["safe_stop_s"]
        cells.append([r["subject"], r["case"], fmt(r["peak_force_N"]),
                      fmt(r["peak_contact_momentum_Ns"]), fmt(r["peak_estimated_momentum_Ns"]),
                      fmt(r["final_force_N"]), "yes" if r["escaped"] else "no", fmt(when),
                      fmt(r["final_position_mm"][0])])
        colours.append([None] * 6 + [PASS_BG if r["escaped"] else FAIL_BG, None, None])
    h = min(ROW_H * (len(cells) + 1.6), y - 0.12)
    table(fig, [LEFT, y - h, RIGHT - LEFT, h], header, cells, fontsize=7, colours=colours,
          col_widths=[0.8, 1.2, 0.9, 1, 1, 0.9, 0.8, 1, 0.8])
    caption(fig, y - h - 0.015,
            "Escaped: final force below the escape bound. Adjust at: first engagement of eq. 18 "
            "(adjust); stop at: the instant the safe stop froze the setpoint (safe-stop). A "
            "safe stop ends the motion but the clamp persists, which is the paper's argument "
            "against it.")
    return fig


# -------------------------------------------------------------------------------- sweep

def sweep_page(df) -> Figure:
    """Peak momentum and final force over a parameter sweep (sweep/summary.csv)."""
    fig = page("Parameter sweep", "7  Strategy comparison")
    w = RIGHT - LEFT - 0.02
    ax1 = _ax(fig, [LEFT + 0.02, 0.57, w, 0.32], "contact velocity v_c [m/s]",
              "peak true |L_c| / L_index [-]", "Peak true momentum relative to the limit")
    ax2 = _ax(fig, [LEFT + 0.02, 0.17, w, 0.3], "contact velocity v_c [m/s]",
              "final force [N]", "Final force")
    li = np.asarray(df["L_index_x_Ns"] if "L_index_x_Ns" in df else df["l_index_Ns"], float)
    vc = np.asarray(df["v_c_m_s"], float) if "v_c_m_s" in df else np.zeros_like(li)
    levels = sorted(set(np.round(li, 9)))
    span = (vc.max() - vc.min()) or 1.0
    for k, level in enumerate(levels):
        m = np.isclose(li, level)
        off = (k - (len(levels) - 1) / 2) * 0.012 * span
        c = SUBJECT_COLORS[k % len(SUBJECT_COLORS)]
        ax1.plot(vc[m] + off, np.asarray(df["peak_contact_momentum_Ns"])[m] / li[m], ".", ms=3,
                 color=c, label=f"L_index {fmt(level)} N·s")
        ax2.plot(vc[m] + off, np.asarray(df["final_force_N"])[m], ".", ms=3, color=c,
                 label=f"L_index {fmt(level)} N·s")
    ax1.axhline(1.0, color="k", ls=":", lw=0.8, label="peak = L_index")
    from momsafe_cli.report.checks import ESCAPE_FORCE_N
    ax2.axhline(ESCAPE_FORCE_N, color="k", ls=":", lw=0.8,
                label=f"escape bound {fmt(ESCAPE_FORCE_N)} N")
    ax1.legend(ncol=3, loc="best")
    ax2.legend(ncol=3, loc="center right")
    caption(fig, 0.11, f"{len(df)} runs (points of one L_index are offset slightly in v_c so "
            "that they do not hide each other). Above the dotted line the delivered momentum "
            "exceeds the limit (the observer lag of eq. 17); a "
            "final force above the escape bound means the clamp persisted.")
    return fig


# -------------------------------------------------------------------------------- appendix

def appendix_pages(sections: list, lines_per_page: int = 92) -> list:
    """Monospaced text pages: ``sections`` = [(heading, text), ...]."""
    lines = []
    for head, text in sections:
        lines.append(("head", head))
        for ln in text.splitlines():
            for piece in textwrap.wrap(ln, 118, subsequent_indent="    ",
                                       drop_whitespace=False) or [""]:
                lines.append(("text", piece))
        lines.append(("text", ""))
    pages = []
    for i in range(0, len(lines), lines_per_page):
        fig = page("Appendix: configuration and software" + (f" ({i // lines_per_page + 1})"
                                                              if i else ""), "8  Appendix")
        y = 0.925
        for kind, text in lines[i:i + lines_per_page]:
            if kind == "head":
                fig.text(LEFT, y, text, size=8, weight="bold", va="top")
            else:
                fig.text(LEFT, y, text, size=6.2, family="DejaVu Sans Mono", va="top")
            y -= 0.0095
        pages.append(fig)
    return pages


def json_block(doc, prefix: str = "", depth: int = 99) -> str:
    """A document as one ``key.path = value`` line per scalar or short list (objects deeper
    than ``depth`` levels are written as one JSON line)."""
    lines = []

    def walk(v, path, level):
        if level < depth and isinstance(v, dict) and v:
            for k, x in v.items():
                walk(x, f"{path}.{k}" if path else str(k), level + 1)
        elif level < depth and isinstance(v, list) and v and \
                any(isinstance(x, (dict, list)) for x in v):
            for i, x in enumerate(v):
                walk(x, f"{path}[{i}]", level + 1)
        else:
            lines.append(f"{path or '(value)'} = {json.dumps(v, ensure_ascii=False)}")

    walk(doc, prefix, 0)
    return "\n".join(lines)


def run_figure(result, title: str = "") -> Figure:
    """One closed-loop run at a glance (``momsafe simulate --plot``): x and y against the
    setpoint, contact momentum (true and estimated) against L_index, and the contact force.

    Parameters
    ----------
    result : momsafe_cli.sim.SimResult
        The run (signals ``t`` [s], ``x``, ``x_d``, ``x_adj`` [m], ``L_ext``, ``L_hat`` [N*s],
        ``F_ext`` [N]).
    title : str
        Figure title (default: strategy, compensator and tissue of the run).
    """
    from matplotlib.figure import Figure

    s, cfg = result.summary, result.config
    t = np.asarray(result.t)
    x = np.asarray(result.signals["x"]) * 1000.0
    sp = (np.asarray(result.signals["x_d"]) - np.asarray(result.signals["x_adj"])) * 1000.0
    lc = -np.asarray(result.signals["L_ext"])
    lh = -np.asarray(result.signals["L_hat"])
    force = -np.asarray(result.signals["F_ext"])[:, 0]
    tt, xx, xy, sx, sy, lcn, lhn, ff = decimate(
        t, x[:, 0], x[:, 1], sp[:, 0], sp[:, 1], np.hypot(lc[:, 0], lc[:, 1]),
        np.hypot(lh[:, 0], lh[:, 1]), force, max_points=MAX_POINTS)
    fig = Figure(figsize=(8.27, 7.5), layout="constrained")
    axes = fig.subplots(2, 2)
    colour = CASE_COLORS.get(s["strategy"], "#1b7837")
    for ax, actual, target, name in ((axes[0, 0], xx, sx, "x"), (axes[0, 1], xy, sy, "y")):
        ax.plot(tt, target, "k--", lw=0.8, label=f"setpoint {name}_d − {name}_adj")
        ax.plot(tt, actual, color=colour, label=f"actual {name}")
        ax.set(xlabel="time t [s]", ylabel=f"{name} [mm]", title=f"{name} tracking")
        ax.legend(loc="lower right")
    li = min(s["L_index_Ns"])
    ax = axes[1, 0]
    ax.plot(tt, lcn, color=colour, label="true |L_c| = |∫F dt|")
    ax.plot(tt, lhn, "--", color=colour, label="estimated |L̂_c|")
    ax.axhline(li, color="k", ls=":", lw=0.8, label=f"L_index = {fmt(li)} N·s")
    ax.set(xlabel="time t [s]", ylabel="contact momentum [N·s]", title="Momentum")
    ax.legend(loc="center left")
    ax = axes[1, 1]
    ax.plot(tt, ff, color=colour)
    ax.set(xlabel="time t [s]", ylabel="contact force F [N]", title="Contact force")
    comp = "on" if s["compensator"] else "off"
    fig.suptitle(title or f"{s['scenario']}: strategy {s['strategy']}, compensator {comp}, "
                          f"tissue {cfg.get('tissue_source', '?')} — peak |L_c| "
                          f"{fmt(s['peak_contact_momentum_Ns'])} N·s, final force "
                          f"{fmt(s['final_force_N'])} N", fontsize=9)
    return fig


def figure_format(path) -> str:
    """The file format a plot path names (png, pdf, svg); InputError for anything else."""
    from pathlib import Path

    from momsafe_cli.errors import InputError

    fmt_name = Path(path).suffix.lstrip(".").lower()
    if fmt_name not in ("png", "pdf", "svg"):
        raise InputError("plot file must end in .png, .pdf or .svg", path=path)
    return fmt_name


def save_figure(fig, path) -> None:
    """Write a figure atomically in the format its suffix names (png, pdf, svg)."""
    from momsafe_cli.atomic import atomic_path

    fmt_name = figure_format(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt_name, dpi=150)
