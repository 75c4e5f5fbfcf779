"""The report's pages: one function per page, each taking plain data and returning a
:class:`matplotlib.figure.Figure` of A4 portrait size.

House style in one place (:data:`STYLE`, :func:`style`, :func:`page`, :func:`caption`,
:func:`table`, :func:`legend_above`, :func:`unit`): DejaVu Sans, 8 pt text, a bold page title
with its section, every axis labelled with its unit in brackets (``[N·s]``: products with a
middle dot, powers as superscripts, the same in tables), measured values with 4 significant
figures (``fmt(v, fixed=True)``), a legend in the title row above its plot (so it never covers
data) and under each figure a caption that says what to look at.  Figures are built with
:class:`~matplotlib.figure.Figure` directly (no pyplot state), so they can be rendered by any
backend and in worker processes; signals are thinned to the plotted resolution
(:func:`~momsafe_cli.report.analysis.decimate`, at most :data:`MAX_POINTS` per line).
"""

from __future__ import annotations

import contextlib
import json
import math
import textwrap
from typing import TYPE_CHECKING

import numpy as np

from momsafe_cli.report.analysis import decimate
from momsafe_cli.report.checks import CHECKS, ESCAPE_FORCE_N, OP_SYMBOLS, RATIONALE, fmt
from momsafe_cli.units import unit
from momsafe_cli.wording import counted

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: A4 portrait [in].
A4 = (8.27, 11.69)
#: Most points drawn per line (two per pixel column of a full-width plot at 150 dpi).
MAX_POINTS = 2000
#: Text and figure style (matplotlib rcParams), applied while pages are built and saved.
#: Type 3 fonts: every page is its own PDF (rendered in parallel, joined by pdfjoin), and a
#: Type 42 font subset costs 0.4 s per file against 0.015 s; the text stays extractable.
#: A fixed title position skips matplotlib's per-draw search for overlapping tick labels.
STYLE = {
    "font.family": "DejaVu Sans", "font.size": 8, "axes.titlesize": 9, "axes.labelsize": 8,
    "xtick.labelsize": 7, "ytick.labelsize": 7, "legend.fontsize": 7, "legend.frameon": False,
    "legend.handlelength": 1.8, "legend.columnspacing": 1.2, "legend.borderaxespad": 0.3,
    "lines.linewidth": 1.0, "axes.grid": True, "grid.alpha": 0.3, "grid.linewidth": 0.5,
    "axes.spines.top": False, "axes.spines.right": False, "pdf.fonttype": 3,
    "svg.fonttype": "none", "axes.titleweight": "bold", "axes.titlelocation": "left",
    "axes.titley": 1.0, "axes.titlepad": 4.0, "axes.unicode_minus": True,
}
#: One colour per strategy case, everywhere.
CASE_COLORS = {"adjust": "#1b7837", "none": "#b2182b", "no-compensator": "#e08214",
               "safe-stop": "#2166ac", "bounded": "#762a83"}
CASE_LABELS = {"adjust": "adjust (eq. 18)", "none": "none", "no-compensator": "no compensator",
               "safe-stop": "safe stop", "bounded": "bounded"}
PASS_BG, FAIL_BG, HEAD_BG, NA_BG, WARN_BG = "#d9f0d3", "#f4a6a6", "#e0e0e0", "#f5f5f5", "#fde0c5"
FAIL_FG, PASS_FG, WARN_FG = "#b2182b", "#1b7837", "#8c510a"
LEFT, RIGHT = 0.09, 0.95
#: Top of a page's content (below the title rule) and bottom (above the footer).
TOP, BOTTOM = 0.925, 0.045
SUBJECT_COLORS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02",
                  "#a6761d", "#666666")
#: Width of an average character of DejaVu Sans [em], to wrap table cells before drawing.
CHAR_EM = 0.6
#: Horizontal padding of a table cell's text [pt].
CELL_PAD_PT = 3.0


@contextlib.contextmanager
def style():
    """The house style as an rcParams context."""
    import matplotlib

    with matplotlib.rc_context(STYLE):
        yield


def num(v, digits: int = 4) -> str:
    """A measured value: ``digits`` significant figures, trailing zeros kept (12.00)."""
    return fmt(v, digits, fixed=True)


def signed(v, digits: int = 4) -> str:
    """A margin or difference with its sign (+0.2400, −1.088)."""
    if v is None or not math.isfinite(float(v)):
        return "n/a"
    return ("+" if v >= 0 else "−") + num(abs(v), digits)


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


def _lines(text: str, width: int) -> list:
    out = []
    for para in text.split("\n"):
        out.extend(textwrap.wrap(para, width) or [""])
    return out


def caption(fig, y: float, text: str, width: int = 120, colour: str = "#222222",
            weight: str = "normal") -> float:
    """Wrapped caption starting at figure height ``y`` (top); returns the y below it."""
    lines = _lines(text, width)
    fig.text(LEFT, y, "\n".join(lines), size=7.5, va="top", style="italic", color=colour,
             weight=weight, linespacing=1.35)
    return y - 0.0145 * len(lines) - 0.006


def paragraph(fig, y, text, width=110, size=8.0, **kw) -> float:
    """Wrapped upright text from figure height ``y`` (top); returns the y below it."""
    lines = _lines(text, width)
    fig.text(LEFT, y, "\n".join(lines), size=size, va="top", linespacing=1.3, **kw)
    return y - 0.0155 * len(lines) * size / 8.0 - 0.006


def heading(fig, y: float, text: str, colour: str = "black") -> float:
    """A bold section heading at figure height ``y`` (top); returns the y below it."""
    fig.text(LEFT, y, text, size=9, weight="bold", color=colour, va="top")
    return y - 0.02


def _wrap_cell(text: str, chars: int) -> str:
    out = []
    for line in str(text).split("\n"):
        if len(line) <= chars:
            out.append(line)
        else:
            out.extend(textwrap.wrap(line, max(chars, 4), break_on_hyphens=False,
                                     break_long_words=False))
    return "\n".join(out)


def _table_layout(width: float, header, rows, col_widths, fontsize: float, spacing: float):
    """Column fractions, wrapped cells (header first) and row heights [figure fraction] of a
    table ``width`` wide on an A4 page."""
    n = len(header)
    col_widths = col_widths or [1.0] * n
    tot = float(sum(col_widths))
    fracs = [w / tot for w in col_widths]
    chars = [max(4, int((f * width * A4[0] * 72 - 2 * CELL_PAD_PT) / (CHAR_EM * fontsize)))
             for f in fracs]
    grid = [[_wrap_cell(c, int(chars[j] * 0.92)) for j, c in enumerate(header)]]
    grid += [[_wrap_cell(c, chars[j]) for j, c in enumerate(r)] for r in rows]
    line_h = fontsize * 1.22 / 72 / A4[1]
    heights = [(max(c.count("\n") + 1 for c in r) + 0.75 * spacing) * line_h for r in grid]
    return fracs, grid, heights


def table_height(header, rows, col_widths=None, fontsize: float = 7.0,
                 spacing: float = 1.0, width: float = RIGHT - LEFT) -> float:
    """Height :func:`table` will take [figure fraction]."""
    return sum(_table_layout(width, header, rows, col_widths, fontsize, spacing)[2])


def table(fig, left: float, top: float, width: float, header, rows, col_widths=None,
          fontsize: float = 7.0, colours=None, align=None, spacing: float = 1.0,
          weights=None) -> float:
    """A grid table from (``left``, ``top``) ``width`` wide (figure fraction of an A4 page);
    returns its bottom.

    Each row is as tall as its tallest cell; a cell wider than its column is wrapped at word
    boundaries (estimated from :data:`CHAR_EM`).  Cell backgrounds and borders are one patch
    collection and each cell one figure text (a fraction of the cost of ``Axes.table``).
    Every cell text carries ``momsafe_cell``, its cell's box in figure fraction, so that a
    test can check that it stays inside.
    """
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle
    from matplotlib.transforms import Bbox

    fracs, grid, heights = _table_layout(width, header, rows, col_widths, fontsize, spacing)
    xs = left + width * np.concatenate([[0.0], np.cumsum(fracs)])
    px = CELL_PAD_PT / 72 / A4[0]
    patches, faces = [], []
    y = top
    for r, (cells, h) in enumerate(zip(grid, heights)):
        for c, text in enumerate(cells):
            x0, x1 = xs[c], xs[c + 1]
            patches.append(Rectangle((x0, y - h), x1 - x0, h))
            face = HEAD_BG if r == 0 else (colours[r - 1][c] if colours is not None else None)
            faces.append(face or "white")
            if not text:
                continue
            a = align[c] if align else "center"
            if r == 0 and a != "left":
                a = "center"
            tx = x0 + px if a == "left" else (x1 - px if a == "right" else (x0 + x1) / 2)
            wgt = "bold" if r == 0 else (weights[r - 1][c] if weights is not None else None)
            t = fig.text(tx, y - h / 2, text, ha=a, va="center", fontsize=fontsize,
                         weight=wgt or "normal", linespacing=1.12)
            t.momsafe_cell = Bbox([[x0, y - h], [x1, y]])
        y -= h
    # One collection on the figure itself: no axes to create and draw per table.
    fig.add_artist(PatchCollection(patches, facecolors=faces, edgecolors="#888888",
                                   linewidths=0.4, transform=fig.transFigure, zorder=0.5))
    return y


def _renderer(fig):
    """A renderer to measure ``fig``'s texts before it is saved (an Agg canvas)."""
    canvas = fig.canvas
    if not hasattr(canvas, "get_renderer"):
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        canvas = FigureCanvasAgg(fig)
    return canvas.get_renderer()


def legend_above(ax, ncol: int | None = None, **kw):
    """The axes' legend in its title row, right-aligned above the plot (never over data).

    Without ``ncol``, the most columns that leave the title clear (measured; more rows stack
    upwards into the space above the plot)."""
    from matplotlib.font_manager import FontProperties

    handles, labels = ax.get_legend_handles_labels()
    opts = dict(loc="lower right", bbox_to_anchor=(1.0, 1.0), borderaxespad=0.15, **kw)
    if ncol is not None:
        return ax.legend(handles, labels, ncol=ncol, **opts)
    fig = ax.figure
    r = _renderer(fig)
    title = ax.get_title(loc="left")
    import matplotlib

    prop = FontProperties(size=matplotlib.rcParams["axes.titlesize"],
                          weight=matplotlib.rcParams["axes.titleweight"])
    title_w = r.get_text_width_height_descent(title, prop, ismath=False)[0] if title else 0.0
    x_free = ax.get_window_extent(r).x0 + title_w + 6 * fig.dpi / 72
    for k in range(len(labels), 0, -1):
        leg = ax.legend(handles, labels, ncol=k, **opts)
        if k == 1 or leg.get_window_extent(r).x0 >= x_free:
            return leg
    return None


def _ax(fig, rect, xlabel, ylabel, title=""):
    ax = fig.add_axes(rect)
    ax.locator_params(nbins=6)       # readable ticks (and fewer tick artists to draw)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    return ax


def _sig(run, name, axis=None, scale=1.0):
    y = np.asarray(run.signals[name], float)
    if axis is not None:
        y = y[:, axis]
    return y * scale


# ----------------------------------------------------------------------------------- cover

def cover_page(meta: dict, contents: list) -> Figure:
    """Title, provenance, gains, criterion and the verdict headline; ``contents``: (page
    number, title) of every page."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=A4)
    fig.text(LEFT, 0.90, meta["title"], size=20, weight="bold")
    sub = "Observer, tissue fits and safety strategies against ground truth"
    if meta["title"] != "momsafe validation report":
        sub = "momsafe validation report — " + sub[0].lower() + sub[1:]
    fig.text(LEFT, 0.875, sub, size=10, color="#444444")
    fig.add_artist(_hline(fig, 0.862))
    v = meta["verdict"]
    colour = PASS_FG if v["all_passed"] else FAIL_FG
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
    y = table(fig, LEFT, 0.81, RIGHT - LEFT, ["Item", "Value"], rows, col_widths=[0.25, 0.75],
              fontsize=7.5, align=["left", "left"], spacing=1.6)
    g = meta["gains"]
    grows = [("K_p", fmt(g["kp"][0]), fmt(g["kp"][1]), "1/s²", "integral gain on ∫e (eq. 19)"),
             ("K_d", fmt(g["kd"][0]), fmt(g["kd"][1]), "1/s", "proportional gain on e"),
             ("K1", fmt(g["k1"][0]), fmt(g["k1"][1]), "1/s²", "observer integral gain (eq. 13)"),
             ("K2", fmt(g["k2"][0]), fmt(g["k2"][1]), "1/s", "observer proportional gain"),
             ("g_c", fmt(g["gc"]), "", "rad/s", "pseudo-derivative cut-off (eq. 26)"),
             ("α", fmt(g["alpha"]), "", "1/kg²", "regularisation threshold (eq. 27)"),
             ("safe-stop force", fmt(g["safe_stop_force"]), "", "N", "|F̂| threshold of safe stop"),
             ("dt", fmt(meta["dt_s"]), "", "s", "control and integration step")]
    y = heading(fig, y - 0.022, "Controller gains (x, y)")
    y = table(fig, LEFT, y, RIGHT - LEFT, ["Gain", "x", "y", "Unit", "Meaning"], grows,
              col_widths=[0.16, 0.12, 0.12, 0.1, 0.5], fontsize=7.5, spacing=1.2,
              align=["left", "center", "center", "center", "left"])
    y = heading(fig, y - 0.022, "Contents")
    per_col = max(1, math.ceil(len(contents) / 2))
    for col in range(0, len(contents), per_col):
        chunk = contents[col:col + per_col]
        x = LEFT + (col // per_col) * 0.44
        fig.text(x + 0.025, y, "\n".join(str(n) for n, _ in chunk), size=7.5, va="top",
                 ha="right", linespacing=1.5)
        fig.text(x + 0.04, y, "\n".join(t for _, t in chunk), size=7.5, va="top",
                 linespacing=1.5)
    return fig


# --------------------------------------------------------------------------------- verdict

def _unit(check) -> str:
    return "" if check["unit"] in ("—", "runs") else f" {check['unit']}"


def _verdict_cell(c) -> str:
    """Measured value with its unit, then PASS/FAIL and the margin to the bound."""
    status = "PASS" if c["passed"] else "FAIL"
    if c["unit"] == "runs":      # a count: the margin says nothing the bound does not
        return f"{fmt(c['value'])} of {fmt(c['bound'])}\n{status}"
    return f"{num(c['value'])}{_unit(c)}\n{status} {signed(c.get('margin'))}"


def verdict_page(checks: list, subjects: list, counts: dict, part: str = "",
                 failures: list | tuple = ()) -> Figure:
    """The table of checks (rows) by subject (columns): measured value with its unit,
    PASS/FAIL and the margin to the bound; then the failed checks with their reason, the
    pipeline items that failed (their subjects are not in the table) and what each check
    measures."""
    fig = page("Verdict" + (f" ({part})" if part else ""), "2  Verdict")
    colour = PASS_FG if counts["all_passed"] else FAIL_FG
    if counts["failed"]:
        msg = (f"{counts['failed']} of {counts['n_checks']} checks FAILED; "
               f"{counts['passed']} passed.")
    else:
        msg = f"All {counts['n_checks']} checks passed."
    if counts.get("pipeline_failures"):
        msg += f" {counted(counts['pipeline_failures'], 'pipeline item')} FAILED (listed below)."
    fig.text(LEFT, 0.915, msg, size=10, weight="bold", color=colour)
    by = {(c["subject"], c["id"]): c for c in checks}
    ids = [cid for cid in CHECKS if any((s, cid) in by for s in subjects)]
    header = ["Check", "Bound"] + list(subjects)
    rows, colours, weights = [], [], []
    for cid in ids:
        cs = [by.get((s, cid)) for s in subjects]
        present = [c for c in cs if c is not None]
        bounds = {fmt(c["bound"]) for c in present}
        bound = (f"{OP_SYMBOLS[present[0]['op']]} {bounds.pop()}{_unit(present[0])}"
                 if len(bounds) == 1 else "per subject")
        row = [present[0]["name"], bound]
        col: list[str | None] = [None, None]
        wgt: list[str | None] = [None, None]
        for c in cs:
            if c is None:
                row.append("—")
                col.append(NA_BG)
                wgt.append(None)
                continue
            row.append(_verdict_cell(c))
            col.append(PASS_BG if c["passed"] else FAIL_BG)
            wgt.append(None if c["passed"] else "bold")
        rows.append(row)
        colours.append(col)
        weights.append(wgt)
    ns = len(subjects)
    y = table(fig, LEFT, 0.895, RIGHT - LEFT, header, rows, col_widths=[2.0, 1.05] + [1.0] * ns,
              fontsize=6.8, colours=colours, weights=weights, spacing=1.3,
              align=["left", "center"] + ["center"] * ns)
    y = caption(fig, y - 0.008, "Each cell is the measured value on the subject's adjust run "
                "(fit rows: the tissue fit) with its unit, green if it passes and red if it "
                "fails against the bound in the second column, and its margin to the bound in "
                "the same unit (bound − value for an upper bound, value − bound for a lower "
                "one: negative is by how much it fails). Bounds are named constants "
                "(momsafe_cli/report/checks.py) explained in docs/report.md.", width=130)
    failed = [c for c in checks if not c["passed"] and c["subject"] in subjects]
    if failed:
        y = heading(fig, y - 0.004, "Failed checks", FAIL_FG)
        shown = 8
        lines = [f"{c['subject']}  {c['name']}: {num(c['value'])}{_unit(c)}, bound "
                 f"{OP_SYMBOLS[c['op']]} {fmt(c['bound'])}{_unit(c)} — {c['note']}"
                 for c in failed[:shown]]
        if len(failed) > shown:
            lines.append(f"... and {len(failed) - shown} more: "
                         + ", ".join(f"{c['subject']} {c['id']}" for c in failed[shown:]))
        y = paragraph(fig, y, "\n".join(lines), width=135, size=7.0)
    if failures:
        y = heading(fig, y - 0.004, "Pipeline failures: not in this report", FAIL_FG)
        lines = [f"{f['id']} ({f['status']}): {f['message']}" for f in failures[:8]]
        if len(failures) > 8:
            lines.append(f"... and {len(failures) - 8} more (see the summary file)")
        y = paragraph(fig, y, "\n".join(lines), width=135, size=7.0)
    y = heading(fig, y - 0.008, "What each check measures")
    expl = "\n".join(f"• {CHECKS[cid][0]}: {RATIONALE[cid]}." for cid in ids)
    paragraph(fig, y, expl, width=135, size=7.0)
    return fig


# --------------------------------------------------------------------------------- tissue

#: The paper's closed-form tissue model (``tissue.fit.MODELS``; docs/model.md §1).
CLOSED_FORM = "closed-form"


def tissue_page(subject: str, fit: dict, series: list) -> Figure:
    """Fitted parameters ± CI beside Table I and the truth; measured vs model force per trial
    with residuals (the paper's Fig. 5); trial-to-trial spread.

    ``fit``: the subject's summary entry; ``series``: (trial, t [s], measured [N], model [N]).
    """
    fig = page(f"Tissue identification — {subject}", "3  Tissue identification")
    synth = fit["truth_available"]
    closed = fit["model"] == CLOSED_FORM
    header = ["Parameter", "Unit", "Fit", "95 % CI", "Table I", "Fit /\nTable I"]
    if synth:
        header += ["Truth", "Error vs\ntruth", "Truth\nin CI"]
    header += ["Trial\nCV"]
    rows, colours = [], []
    for name, p in fit["params"].items():
        row = [name, unit(p["unit"]), num(p["value"]),
               f"[{num(p['ci95'][0])}, {num(p['ci95'][1])}]", fmt(p["table1"]),
               num(p["value"] / p["table1"])]
        col: list[str | None] = [None] * len(row)
        if synth:
            row += [num(p["truth"]), f"{signed(p['error_vs_truth_pct'])} %",
                    "yes" if p["truth_in_ci"] else "no"]
            col += [None, None, None if p["truth_in_ci"] or closed else WARN_BG]
        cv = fit["trial_spread_cv"].get(name)
        row.append("n/a" if cv is None else f"{num(100 * cv)} %")
        col.append(None)
        rows.append(row)
        colours.append(col)
    y = table(fig, LEFT, 0.92, RIGHT - LEFT, header, rows, fontsize=6.8, colours=colours,
              col_widths=[1.1, 0.85, 1.05, 2.35, 0.85, 0.8] + ([1.05, 1.05, 0.7] if synth else [])
              + [0.95], spacing=1.4)
    if closed and synth:
        y = caption(fig, y - 0.008,
                    "Closed-form fit against a rate-form truth: this subject is synthetic, "
                    "generated with the rate form of the tissue model (docs/model.md §1, the "
                    "default 'ode' model). The closed form (eqs. 22–25) is exact only for the "
                    "ideal ramp-hold of eq. 21 and is not expected to match the rate form, so "
                    "the errors against the truth measure the difference between the two "
                    "forms, not the quality of the fit; fit with the default model to compare "
                    "with the truth.", colour=WARN_FG, weight="bold")
    y = caption(fig, y - 0.006,
                f"Global fit ({fit['model']} model, {fit['n_trials']} trials, CI method "
                f"{fit['ci_method']}): R² = {num(fit['r2'])}, RMSE = {num(fit['rmse_N'])} N. "
                "Compare the fit with Table I (the paper's subject) and, for synthetic subjects, "
                "with the truth: the 95 % CI should cover it (orange: it does not). Trial CV is "
                "the spread of the per-trial fits (std/mean)."
                + (f" Warnings: {'; '.join(fit['warnings'])}." if fit["warnings"] else
                   " No fit warnings."))
    w = RIGHT - LEFT - 0.02
    top = y - 0.03
    ax = _ax(fig, [LEFT + 0.02, 0.475, w, top - 0.475], "", "contact force F [N]",
             "Force over each trial")
    axr = _ax(fig, [LEFT + 0.02, 0.355, w, 0.1], "time since contact [s]", "residual [N]")
    axi = ax.inset_axes([0.33, 0.25, 0.36, 0.4])
    axi.set_title("ramp and peak, first 0.4 s", fontsize=7, loc="left")
    axi.set_xlabel("time since contact [s]", fontsize=6.5)
    axi.set_ylabel("F [N]", fontsize=6.5)
    axi.tick_params(labelsize=6)
    for i, (name, t, meas, model) in enumerate(series):
        c = SUBJECT_COLORS[i % len(SUBJECT_COLORS)]
        t0 = np.asarray(t) - t[0]
        _band(ax, t0, meas, c, f"{name} measured")
        td, fd = decimate(t0, model, max_points=MAX_POINTS)
        ax.plot(td, fd, "-", color="k", lw=0.9, zorder=3,
                label="model (each trial)" if i == len(series) - 1 else None)
        tr, rr = decimate(t0, meas - model, max_points=MAX_POINTS)
        axr.plot(tr, rr, "-", color=c, lw=0.5, alpha=0.8)
        m = t0 <= 0.4
        _band(axi, t0[m], meas[m], c, None)
        axi.plot(t0[m], model[m], "-", color="k", lw=0.9, zorder=3)
    legend_above(ax, fontsize=6.5)
    ax.tick_params(labelbottom=False)
    axr.axhline(0, color="k", lw=0.5)
    axr.sharex(ax)
    y = caption(fig, 0.305,
                "Force of every trial from contact through the end of the hold (the fit window; "
                "the retraction is excluded): each coloured band is a trial's measured force "
                "(its extent over each plotted pixel, noise included), the black line the model "
                "fitted to all trials. Look for the model following the ramp peak and the slow "
                "relaxation inside the bands; the "
                "residuals (measured − model) should scatter around 0 with no trend. Per-trial "
                "RMSE of the global fit: "
                + ", ".join(f"{r['trial']} {num(r['rmse_N'])} N" for r in fit["trials"]) + ".")
    axs = _ax(fig, [LEFT + 0.02, 0.105, w, y - 0.14], "", "per-trial fit / global fit [-]",
              "Trial-to-trial spread")
    names = list(fit["params"])
    lo_hi = []
    for j, n in enumerate(names):
        p = fit["params"][n]
        lo, hi = p["ci95"][0] / p["value"], p["ci95"][1] / p["value"]
        lo_hi += [lo, hi]
        axs.plot([j, j], [lo, hi], "-", color="k", lw=4, alpha=0.22, solid_capstyle="butt",
                 label="global 95 % CI" if j == 0 else None)
    vals_all = []
    for i, tr in enumerate(fit["per_trial"]):
        if not tr.get("params"):
            continue
        vals = [tr["params"][n] / fit["params"][n]["value"] for n in names]
        vals_all += vals
        axs.plot(np.arange(len(names)) + 0.1 * (i - 1), vals, "o", ms=4,
                 color=SUBJECT_COLORS[i % len(SUBJECT_COLORS)], label=tr["trial"])
    axs.axhline(1.0, color="k", lw=0.6)
    span = [v for v in lo_hi + vals_all if math.isfinite(v)] or [1.0]
    lo, hi = min(span), max(span)
    pad = 0.12 * max(hi - lo, 0.05)
    axs.set_ylim(lo - pad, hi + pad)             # every CI end and every trial visible
    axs.set_xlim(-0.5, len(names) - 0.5)
    axs.set_xticks(range(len(names)), names)
    axs.set_xlabel("parameter")
    legend_above(axs, fontsize=6.5)
    caption(fig, 0.072, "Each trial fitted alone, relative to the global fit (grey bar: the "
            "global 95 % CI). Per-trial values outside the grey bar mean the trials disagree "
            "more than the fit's uncertainty.", width=125)
    return fig


def _band(ax, t, y, colour, label):
    """A noisy signal as the band it spans per plotted pixel column (min to max)."""
    t = np.asarray(t)
    y = np.asarray(y, float)
    n = len(t)
    bins = min(n, MAX_POINTS // 2)
    if n < 2:
        return
    edges = np.linspace(0, n, bins + 1).astype(int)
    starts = edges[:-1][np.diff(edges) > 0]
    lo = np.minimum.reduceat(y, starts)
    hi = np.maximum.reduceat(y, starts)
    ax.fill_between(t[starts], lo, hi, color=colour, alpha=0.45, lw=0, label=label)


# -------------------------------------------------------------------------------- criteria

def criteria_page(crit: dict, derivation: list, l_index_used: list) -> Figure:
    """Body region, E_index, v_c, L_index and how L_index was derived."""
    fig = page("Injury criterion: energy → momentum", "4  Criteria")
    rows = []
    for k, v in derivation:
        if k == "Inputs":          # the runner's record, as "name = value unit" pairs
            try:
                v = ", ".join(f"{param_label(n)} = {value_text(x, n)}"
                              for n, x in json.loads(v).items())
            except (ValueError, AttributeError):
                pass
            k = "Inputs (pipeline)"
        rows.append((k, v))
    y = table(fig, LEFT, 0.91, RIGHT - LEFT, ["Quantity", "Value"], rows,
              col_widths=[0.35, 0.65], fontsize=8, align=["left", "left"], spacing=1.6)
    y = caption(fig, y - 0.01, "How the momentum limit was obtained (docs/model.md §2): L_index = "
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
    ax.plot([v0], [li], "o", color="#b2182b", label=f"operating point v_c = {fmt(v0)} m/s")
    ax.legend(loc="upper right")
    caption(fig, 0.15, "The criterion's operating point (dot). A faster approach lowers the "
            "momentum limit for the same energy limit; the momentum limit is what the adjustment "
            "loop (eq. 18) bounds.")
    return fig


#: Units and meanings of configuration entries (pipeline.json, criteria.json, the simulation
#: configuration), by key; keys ending in a unit suffix (``_s``, ``_m_s``, ...) need no entry.
PARAMS = {
    "l1": ("m", "link 1 length"), "l2": ("m", "link 2 length"),
    "m1": ("kg", "link 1 point mass"), "m2": ("kg", "link 2 point mass"),
    "r1": ("m", "link 1 centre-of-mass distance"), "r2": ("m", "link 2 centre-of-mass distance"),
    "I1": ("kg·m²", "link 1 inertia about its CoM"),
    "I2": ("kg·m²", "link 2 inertia about its CoM"),
    "g": ("m/s²", "gravity"), "kp": ("1/s²", "integral gain on ∫e (eq. 19)"),
    "kd": ("1/s", "proportional gain on e"), "k1": ("1/s²", "observer integral gain (eq. 13)"),
    "k2": ("1/s", "observer proportional gain"),
    "gc": ("rad/s", "pseudo-derivative cut-off (eq. 26)"),
    "alpha": ("1/kg²", "regularisation threshold (eq. 27)"),
    "safe_stop_force": ("N", "|F̂| threshold of the safe stop"),
    "exponents": ("-", "stiffness exponents of δ (k1, k2, k3)"),
    "bootstrap": ("-", "bootstrap resamples for the CIs (0: Jacobian)"),
    "sweep_points": ("-", "parameter-sweep points"),
}
#: Unit suffixes of configuration keys, longest first.
SUFFIXES = (("_m_s", "m/s"), ("_Ns", "N·s"), ("_rad", "rad"), ("_mm", "mm"), ("_J", "J"),
            ("_N", "N"), ("_m", "m"), ("_s", "s"))


def param_unit(key: str) -> str:
    """Unit of a configuration entry ("" when it has none)."""
    leaf = key.rsplit(".", 1)[-1]
    if leaf in PARAMS:
        u = PARAMS[leaf][0]
        return "" if u == "-" else u
    return next((u for sfx, u in SUFFIXES if leaf.endswith(sfx)), "")


def param_label(key: str) -> str:
    """A configuration key without its unit suffix (``velocity_m_s`` -> ``velocity``)."""
    leaf = key.rsplit(".", 1)[-1]
    if leaf in PARAMS:
        return key
    for sfx, _ in SUFFIXES:
        if leaf.endswith(sfx) and len(leaf) > len(sfx):
            return key[:len(key) - len(sfx)]
    return key


def value_text(v, key: str = "") -> str:
    """A configuration value with its unit, as the appendix and the criterion page show it."""
    u = param_unit(key) if key else ""
    if isinstance(v, dict):
        return ", ".join(f"{k} = {value_text(x)}" for k, x in v.items())
    if isinstance(v, (list, tuple)):
        text = "(" + ", ".join(value_text(x) for x in v) + ")"
    elif isinstance(v, bool):
        text = "yes" if v else "no"
    elif isinstance(v, (int, float)):
        text = fmt(v, 6)
    elif v is None:
        return "none"
    else:
        text = str(v)
    return f"{text} {u}" if u else text


# ----------------------------------------------------------------------------- closed loop

def _order(runs) -> list:
    """Cases in drawing order: the controller under test last, on top."""
    return [c for c in runs if c != "adjust"] + (["adjust"] if "adjust" in runs else [])


def closed_loop_tracking_page(subject: str, runs: dict, surface_x_m: float) -> Figure:
    """x and y tracking over time and the x–y path with the tissue surface (Fig. 7 a–c)."""
    fig = page(f"Closed loop: tracking — {subject}", "5  Closed loop")
    w = RIGHT - LEFT - 0.02
    ax1 = _ax(fig, [LEFT + 0.02, 0.755, w * 0.56, 0.135], "time t [s]", "x [mm]",
              "x over the whole run")
    ax1z = _ax(fig, [LEFT + 0.02 + w * 0.66, 0.755, w * 0.34, 0.135], "time t [s]", "x [mm]",
               "x around contact")
    ax2 = _ax(fig, [LEFT + 0.02, 0.565, w, 0.135], "time t [s]", "y [mm]", "y over the whole run")
    first = next(iter(runs.values()))
    t = np.asarray(first.t)
    xd = _sig(first, "x_d", None, 1000.0)
    td, xdx, xdy = decimate(t, xd[:, 0], xd[:, 1], max_points=MAX_POINTS)
    xs = surface_x_m * 1000
    for ax in (ax1, ax1z):
        ax.plot(td, xdx, "k--", lw=0.8, label="desired x_d")
        ax.axhline(xs, color="#8c510a", lw=0.8, ls=":", label="tissue surface x_s")
    ax2.plot(td, xdy, "k--", lw=0.8, label="desired y_d")
    order = _order(runs)
    paths = {}
    for case in order:
        r = runs[case]
        x = _sig(r, "x", None, 1000.0)
        lw = 1.4 if case == "adjust" else 1.0
        tt, xx, yy = decimate(np.asarray(r.t), x[:, 0], x[:, 1], max_points=MAX_POINTS)
        paths[case] = (xx, yy)
        for ax in (ax1, ax1z):
            ax.plot(tt, xx, color=CASE_COLORS[case], lw=lw, label=CASE_LABELS[case])
        ax2.plot(tt, yy, color=CASE_COLORS[case], lw=lw, label=CASE_LABELS[case])
    ax1z.set_xlim(9.8, float(t[-1]))
    ax1z.set_ylim(xs - 15, xs + 45)
    legend_above(ax2, fontsize=6.5)
    finals = {c: r.summary.get("final_position_mm", [None])[0] for c, r in runs.items()}
    others = [c for c in runs if c != "adjust"]
    text = ("Desired (dashed) and actual end-effector position for every case (colours in the "
            "legend of the y plot; dotted: the tissue surface x_s). Look at the free motion "
            "(0–10.4 s): every case follows the path. Top right: after contact (10.4 s)")
    if "adjust" in runs:
        text += (f" the adjust case backs off to x = {num(finals['adjust'])} mm "
                 f"({num(finals['adjust'] - xs)} mm beyond the surface x_s = {fmt(xs)} mm, but "
                 "with zero force: the tissue recovers more slowly than the arm retreats)")
    if others:
        text += (", while " + ", ".join(CASE_LABELS[c] for c in others) + " stay pressed in "
                 "(final x " + ", ".join(num(finals[c]) for c in others) + " mm)")
    y = caption(fig, 0.51, text + ".")
    ax3 = _ax(fig, [LEFT + 0.04, 0.11, 0.36, y - 0.15], "x [mm]", "y [mm]",
              "Path in the plane")
    ax4 = _ax(fig, [LEFT + 0.52, 0.11, 0.34, y - 0.15], "x [mm]", "y [mm]",
              "Path near the tissue")
    for ax in (ax3, ax4):
        ax.plot(xdx, xdy, "k--", lw=0.8)
        for case in order:
            xx, yy = paths[case]
            ax.plot(xx, yy, color=CASE_COLORS[case], lw=1.4 if case == "adjust" else 1.0)
        ax.axvspan(xs, xs + 60, color="#dfc27d", alpha=0.4, lw=0)
        ax.axvline(xs, color="#8c510a", lw=1.0)
    ax3.set_xlim(-60, xs + 60)
    ax3.set_ylim(-400, 30)
    ax3.set_aspect("equal", adjustable="box")
    ax4.set_xlim(xs - 20, xs + 40)
    ax4.set_ylim(-6, 6)
    caption(fig, 0.075, f"The arm starts fully stretched at (0, −370) mm (a singular pose), "
            f"moves up to (150, 0) mm and approaches the tissue surface at x_s = {fmt(xs)} mm "
            "along y = 0 at v_c; the tissue (shaded) lies beyond x_s. Colours as above.",
            width=125)
    return fig


def _momentum(ax, runs, cases, t0, l_index, estimate=True, named=True):
    """True (solid) and estimated (dashed) L_c,x of ``cases`` from ``t0`` on, the controller
    under test drawn last (on top); ``named``: the case in the legend labels."""
    for case in [c for c in cases if c != "adjust"] + (["adjust"] if "adjust" in cases else []):
        name = f"{CASE_LABELS[case]}: " if named else ""
        r = runs[case]
        t = np.asarray(r.t)
        m = t >= t0
        tt, lt, lh = decimate(t[m], -_sig(r, "L_ext", 0)[m], -_sig(r, "L_hat", 0)[m],
                              max_points=MAX_POINTS)
        z = 3 if case == "adjust" else 2
        ax.plot(tt, lt, color=CASE_COLORS[case], lw=1.4, zorder=z, label=f"{name}true L_c")
        if estimate:
            ax.plot(tt, lh, "--", color=CASE_COLORS[case], lw=1.1, zorder=z,
                    label=f"{name}estimate L̂_c")
    ax.axhline(l_index, color="k", lw=0.8, ls=":", label=f"L_index = {fmt(l_index)} N·s")


def closed_loop_momentum_page(subject: str, runs: dict, l_index: float) -> Figure:
    """The momentum delivered under the adjustment loop against L_index (the key result),
    then L̂ and the true L_ext of every case against L_index, and the contact force
    (Fig. 7 d–e).  A comparison whose case was not run is left out (and said so)."""
    fig = page(f"Closed loop: momentum and force — {subject}", "5  Closed loop")
    w = RIGHT - LEFT - 0.02
    adj = runs["adjust"]
    s = adj.summary
    peak, est = s["peak_contact_momentum_Ns"], s["peak_estimated_momentum_Ns"]
    t_adj = s.get("adjust_engaged_s")
    t_c = adj.diagnostics.get("first_contact_s") or 10.4
    y = 0.89
    h_key = 0.165
    ax = _ax(fig, [LEFT + 0.02, y - h_key, w, h_key], "time t [s]", "contact momentum L_c,x [N·s]",
             "Delivered momentum under the adjustment loop")
    _momentum(ax, {"adjust": adj}, ["adjust"], t_c - 0.2, l_index, named=False)
    t = np.asarray(adj.t)
    lc = -_sig(adj, "L_ext", 0)
    k = int(np.argmax(lc))
    if peak is not None and peak > l_index:
        ax.axhspan(l_index, peak, color=FAIL_BG, alpha=0.6, lw=0, zorder=1,
                   label=f"overshoot {signed(peak - l_index)} N·s")
    ax.plot([t[k]], [lc[k]], "o", color=FAIL_FG, ms=4, zorder=4)
    t_end = max(t_c + 1.2, float(t[k]) + 0.8)
    top = 1.3 * max(peak or 0.0, est or 0.0, l_index)
    ax.set_xlim(t_c - 0.2, t_end)
    ax.set_ylim(0, top)
    ratio = f" = {num(peak / l_index)} L_index" if peak is not None else ""
    x_txt = t_c - 0.15
    ax.annotate(f"delivered (true) peak\n{num(peak)} N·s{ratio}",
                xy=(t[k], lc[k]), xytext=(x_txt, 0.62 * top), ha="left", va="center",
                size=7.5, weight="bold", color=FAIL_FG,
                arrowprops={"arrowstyle": "->", "color": FAIL_FG, "lw": 0.8})
    ax.text(x_txt, 0.4 * top, f"estimated peak {num(est)} N·s\n(eq. 18 bounds it by "
            f"L_index = {fmt(l_index)} N·s)", ha="left", va="center", size=7.5,
            color=CASE_COLORS["adjust"])
    if t_adj is not None and t_c - 0.2 <= t_adj <= t_end:
        ax.axvline(t_adj, color="#666666", lw=0.7, ls="-.", label=f"eq. 18 engages {num(t_adj)} s")
    legend_above(ax, fontsize=6.5)
    y -= h_key + 0.045
    y = caption(fig, y + 0.012, "The key result. The estimate L̂_c (dashed) stops at L_index: "
                "that is what eq. 18 bounds. The momentum really delivered, L_c = ∫F dt "
                "(solid), keeps rising for the observer lag (eq. 17, ≈ K2/K1 · F) and ends "
                f"{signed(peak - l_index if peak is not None else None)} N·s above the limit "
                "(shaded); the arm then backs off and the force drops to 0.", width=125) - 0.03
    panels = [("With and without the adjustment loop", ("none", "adjust"), "none")]
    row = [p for p in (("With and without the compensator", ("none", "no-compensator"),
                        "no-compensator"),
                       ("Safe stop (|F̂| > threshold freezes the setpoint)",
                        ("safe-stop", "adjust"), "safe-stop")) if p[2] in runs]
    h = 0.13
    if panels[0][2] in runs:
        ax = _ax(fig, [LEFT + 0.02, y - h, w, h], "time t [s]", "contact momentum L_c,x [N·s]",
                 panels[0][0])
        _momentum(ax, runs, panels[0][1], 9.5, l_index)
        ax.set_xlim(9.5, None)
        legend_above(ax, ncol=3, fontsize=6)
        y -= h + 0.06
    if row:
        wi = (w - 0.08) / 2 if len(row) == 2 else w
        for i, (title, cases, _) in enumerate(row):
            ax = _ax(fig, [LEFT + 0.02 + i * (wi + 0.08), y - h, wi, h], "time t [s]",
                     "L_c,x [N·s]", title)
            _momentum(ax, runs, [c for c in cases if c in runs], 9.5, l_index)
            ax.set_xlim(9.5, None)
            ax.legend(loc="upper left", fontsize=6)
        y -= h + 0.06
    hf = 0.11
    axf = _ax(fig, [LEFT + 0.02, y - hf, w, hf], "time t [s]", "contact force F [N]",
              "Contact force, all cases")
    for case in _order(runs):
        r = runs[case]
        t = np.asarray(r.t)
        m = t >= 9.5
        tt, ff = decimate(t[m], -_sig(r, "F_ext", 0)[m], max_points=MAX_POINTS)
        axf.plot(tt, ff, color=CASE_COLORS[case], label=CASE_LABELS[case],
                 lw=1.4 if case == "adjust" else 1.0, zorder=3 if case == "adjust" else 2)
    axf.set_xlim(9.5, None)
    legend_above(axf, fontsize=6.5)
    missing = [CASE_LABELS[c] for c in ("none", "no-compensator", "safe-stop") if c not in runs]
    caption(fig, y - hf - 0.04,
            "Contact momentum delivered to the human, L_c = −L_ext (solid: the true ∫F dt; "
            "dashed: the observer's estimate) against L_index (dotted). Without adjustment the "
            "momentum keeps growing while the clamp persists, with or without the compensator "
            "and after a safe stop."
            + (f" Not run in this pipeline: {', '.join(missing)}." if missing else ""))
    return fig


def overview_page(subjects: list, runs: dict, l_index: float) -> Figure:
    """Every subject's adjust run (``runs``: subject -> its adjust CaseRun): true and
    estimated contact momentum and force around contact."""
    fig = page("Closed loop: every subject (adjust)", "5  Closed loop")
    ax = _ax(fig, [LEFT + 0.02, 0.56, RIGHT - LEFT - 0.02, 0.33], "time t [s]",
             "contact momentum L_c,x [N·s]", "True (solid) and estimated (dashed) momentum")
    axf = _ax(fig, [LEFT + 0.02, 0.17, RIGHT - LEFT - 0.02, 0.30], "time t [s]",
              "contact force F [N]", "Contact force")
    for i, s in enumerate(subjects):
        r = runs[s]
        c = SUBJECT_COLORS[i % len(SUBJECT_COLORS)]
        t = np.asarray(r.t)
        m = (t >= 10.2) & (t <= 13.0)
        tt, lt, lh, ff = decimate(t[m], -_sig(r, "L_ext", 0)[m], -_sig(r, "L_hat", 0)[m],
                                  -_sig(r, "F_ext", 0)[m], max_points=MAX_POINTS)
        ax.plot(tt, lt, color=c, label=s)
        ax.plot(tt, lh, "--", color=c)
        axf.plot(tt, ff, color=c, label=s)
    ax.axhline(l_index, color="k", lw=0.8, ls=":", label=f"L_index = {fmt(l_index)} N·s")
    legend_above(ax, fontsize=6.5)
    legend_above(axf, fontsize=6.5)
    caption(fig, 0.13, "All subjects' fitted tissues under the adjustment loop, around contact. "
            "Look for every estimate stopping at L_index and every force returning to 0; the "
            "true momentum's overshoot above L_index differs between subjects with the tissue's "
            "stiffness (a stiffer tissue loads faster, so the lag costs more momentum).")
    return fig


# -------------------------------------------------------------------------------- observer

def _crossing(t, y, level):
    """First time y reaches ``level`` (linear interpolation), or None."""
    i = np.flatnonzero(np.asarray(y) >= level)
    if i.size == 0 or i[0] == 0:
        return None
    k = i[0]
    return float(t[k - 1] + (level - y[k - 1]) * (t[k] - t[k - 1]) / (y[k] - y[k - 1]))


def observer_page(subject: str, runs: dict, eq16: dict, metrics: dict | None = None) -> Figure:
    """L̂ against the true L_ext and the eq. 16 prediction over time, the lag after contact,
    and the errors (``metrics``: case -> the summary's observer figures)."""
    fig = page(f"Observer validation — {subject}", "6  Observer validation")
    metrics = metrics or {}
    w = RIGHT - LEFT - 0.02
    y0 = 0.895

    def curves(ax, case, t0, t1):
        r = runs[case]
        t = np.asarray(r.t)
        m = (t >= t0) & (t <= t1)
        tt, lt, lh, lq = decimate(t[m], -_sig(r, "L_ext", 0)[m], -_sig(r, "L_hat", 0)[m],
                                  -eq16[case][m, 0], max_points=MAX_POINTS)
        ax.plot(tt, lt, color="k", lw=1.2, label="true L_c")
        ax.plot(tt, lh, color=CASE_COLORS[case], lw=1.2, label="observer L̂_c")
        ax.plot(tt, lq, ":", color="#7570b3", lw=1.5, label="eq. 16 applied to true L_c")
        ax.set_xlim(t0, t1)
        return tt, lt, lh

    if "adjust" in runs:
        ax = _ax(fig, [LEFT + 0.02, y0 - 0.16, w, 0.16], "time t [s]", "L_c,x [N·s]",
                 f"{CASE_LABELS['adjust']}: estimate, truth and eq. 16")
        curves(ax, "adjust", 10.0, 13.0)
        legend_above(ax, fontsize=6.5)
        y0 -= 0.225
    if "none" in runs:
        r = runs["none"]
        wl = w * 0.56
        ax = _ax(fig, [LEFT + 0.02, y0 - 0.16, wl, 0.16], "time t [s]", "L_c,x [N·s]",
                 f"{CASE_LABELS['none']}: the whole contact")
        curves(ax, "none", 10.0, float(np.asarray(r.t)[-1]))
        ax.legend(loc="upper left", fontsize=6.5)
        axz = _ax(fig, [LEFT + 0.02 + wl + 0.085, y0 - 0.16, w - wl - 0.085, 0.16],
                  "time t [s]", "L_c,x [N·s]", "The lag after contact")
        tt, lt, lh = curves(axz, "none", 10.3, 11.3)
        top = float(np.max(lt)) if len(lt) else 1.0
        level = 0.55 * top
        t1, t2 = _crossing(tt, lt, level), _crossing(tt, lh, level)
        lag = (metrics.get("none") or {}).get("lag_measured_s")
        lag16 = (metrics.get("none") or {}).get("lag_eq16_s")
        if t1 is not None and t2 is not None:
            axz.annotate("", xy=(t2, level), xytext=(t1, level),
                         arrowprops={"arrowstyle": "<->", "color": "#444444", "lw": 1.0})
            axz.text(10.33, 0.93 * top, f"measured lag {fmt(lag)} s\neq. 16: K2/K1 = "
                     f"{fmt(lag16)} s", va="top", size=6.5)
        y0 -= 0.225
    ax = _ax(fig, [LEFT + 0.02, y0 - 0.16, w, 0.16], "time t [s]", "error [N·s]",
             "Observer error over the whole run (adjust)")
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
        ax.axvline(tc, color="#8c510a", lw=0.8, ls="--", label=f"first contact {num(tc)} s")
    legend_above(ax, fontsize=6.5)
    caption(fig, y0 - 0.205,
            "Top: during contact the estimate follows the true momentum with the lag of the "
            "second-order filter eq. 16, L̂ = K1 (s² + K2 s + K1)⁻¹ L_ext (dotted): where the "
            "dotted and coloured lines coincide, the observer behaves as designed. Middle right: "
            "the first second of contact, where the estimate trails the truth by the lag "
            "(arrow; measured by least squares over the contact phase). Bottom: the error "
            "before contact is the phantom momentum of the singular start (M̄ is regularised "
            "there, docs/model.md §4), not a contact; during contact it is the lag. Once the "
            f"adjustment moves the arm (adjust, from {num(engaged)} s) the observer departs "
            "from eq. 16, which assumes a constant Jacobian: it estimates the joint-space "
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
    cells = [[r["subject"], r["case"], num(r["rms_error_Ns"]), num(r["peak_error_Ns"]),
              num(r["contact_rms_error_Ns"]), num(r["contact_peak_error_Ns"]),
              num(r["contact_eq16_rms_Ns"]), num(r["lag_measured_s"], 3), num(r["lag_eq16_s"], 3)]
             for r in rows]
    y = table(fig, LEFT, 0.91, RIGHT - LEFT, header, cells, fontsize=7, spacing=1.4,
              col_widths=[0.8, 1.2, 1, 1, 1, 1, 1.1, 0.8, 0.9])
    caption(fig, y - 0.015,
            "Whole-run errors (accumulated at every control step) include the phantom momentum "
            "of the singular start; contact errors start at first contact. 'RMS vs eq. 16' is "
            "the distance between the observer and eq. 16 applied to the true L_ext: small "
            "means the observer is the designed linear filter of the truth. Measured lag: the "
            "time shift that best aligns L̂_c,x with the true L_c,x during contact (least "
            "squares, to the 1 ms record spacing, hence 3 significant figures); the eq. 16 "
            "prediction is its low-frequency group delay K2/K1.")
    return fig


# -------------------------------------------------------------------------------- strategy

#: Case names under the bar charts (CASE_LABELS, short enough to stand side by side).
CASE_TICKS = {"adjust": "adjust", "none": "none", "no-compensator": "no\ncomp.",
              "safe-stop": "safe\nstop", "bounded": "bounded"}


def _bar_chart(ax, rows, cases, key):
    for j, case in enumerate(cases):
        v = [r[key] for r in rows if r["case"] == case and r[key] is not None]
        if v:
            ax.bar(j, np.mean(v), color=CASE_COLORS[case], alpha=0.6, width=0.6)
            ax.plot(np.full(len(v), j) + np.linspace(-0.18, 0.18, len(v)), v, "k.", ms=3)
    ax.set_xticks(range(len(cases)), [CASE_TICKS[c] for c in cases])
    ax.set_xlabel("case")


def _not_triggered(rows) -> list:
    return [r for r in rows if r["case"] == "safe-stop" and r["safe_stop_s"] is None]


def _ratio(value, limit: float) -> float:
    """value / limit, NaN for a figure that does not exist."""
    return np.nan if value is None else value / limit


def strategy_page(rows: list, cases: list, l_index: float, part: str = "",
                  chart: bool = True, safe_stop_force_N: float | None = None) -> Figure:
    """The four strategies: peak force, peak true and estimated momentum, the estimated force
    the safe stop watches, final force, escape; a safe stop that never triggered is called
    out."""
    fig = page("Strategy comparison" + (f" ({part})" if part else ""), "7  Strategy comparison")
    y = 0.905
    if chart:
        h, gap = 0.165, 0.075
        wc = (RIGHT - LEFT - 0.04 - 2 * gap) / 3
        x0 = LEFT + 0.04
        ax1 = _ax(fig, [x0, y - h, wc, h], "", "peak true |L_c| [N·s]", "Peak true momentum")
        ax2 = _ax(fig, [x0 + wc + gap, y - h, wc, h], "", "final force [N]", "Final force")
        ax3 = _ax(fig, [x0 + 2 * (wc + gap), y - h, wc, h], "subject", "peak / L_index [-]",
                  "Adjust: peak / L_index")
        _bar_chart(ax1, rows, cases, "peak_contact_momentum_Ns")
        _bar_chart(ax2, rows, cases, "final_force_N")
        ax1.axhline(l_index, color="k", ls=":", lw=0.8)
        ax2.axhline(ESCAPE_FORCE_N, color="k", ls=":", lw=0.8)
        adj = [r for r in rows if r["case"] == "adjust"]
        xs = np.arange(len(adj))
        # a run without contact (e.g. one that diverged before it) has no peaks: NaN
        true = [_ratio(r["peak_contact_momentum_Ns"], l_index) for r in adj]
        est = [_ratio(r["peak_estimated_momentum_Ns"], l_index) for r in adj]
        ax3.axhline(1.0, color="k", ls=":", lw=0.8)
        ax3.plot(xs, true, "o", color=FAIL_FG, ms=4, label="true (delivered)")
        ax3.plot(xs, est, "s", color=CASE_COLORS["adjust"], ms=3.5, label="estimated")
        vals = [v for v in true + est + [1.0] if np.isfinite(v)]
        ax3.set_ylim(min(vals) - 0.04, max(vals) + 0.04)
        ax3.set_xlim(-0.6, len(adj) - 0.4)
        ax3.set_xticks(xs, [r["subject"] for r in adj])
        ax3.legend(loc="center", fontsize=6.5, handletextpad=0.3)
        over = [t - 1 for t in true if np.isfinite(t)]
        y = caption(fig, y - h - 0.055,
                    "Bars: mean over subjects (no comp.: no compensator); dots: each subject; "
                    "dotted: L_index = "
                    f"{fmt(l_index)} N·s (left) and the {fmt(ESCAPE_FORCE_N)} N escape bound "
                    "(middle). Under adjust the momentum stays near L_index and the final force "
                    "is 0 (the subject escapes); the baselines keep pressing and accumulate "
                    "momentum. Right: the same adjust runs on their own scale: the estimate "
                    "stops at L_index (dotted, 1), the delivered momentum exceeds it by "
                    + (f"{num(100 * min(over), 3)}–{num(100 * max(over), 3)} %" if over else
                       "n/a") + " (the observer lag, eq. 17).") - 0.005
    header = ["Subject", "Case", "Peak force\n[N]", "Peak true\n|L_c| [N·s]",
              "Peak est.\n|L̂_c| [N·s]", "Peak est.\n|F̂| [N]", "Final force\n[N]", "Escaped",
              "Adjust at /\nstop at [s]", "Final x\n[mm]"]
    cells, colours = [], []
    for r in rows:
        if r["case"] == "adjust":
            when = num(r["adjust_engaged_s"])
        elif r["case"] == "safe-stop":
            when = num(r["safe_stop_s"]) if r["safe_stop_s"] is not None else "not triggered"
        elif r["case"] == "bounded":
            when = num(r.get("engaged_s")) if r.get("engaged_s") is not None else "not triggered"
        else:
            when = "—"
        cells.append([r["subject"], r["case"], num(r["peak_force_N"]),
                      num(r["peak_contact_momentum_Ns"]), num(r["peak_estimated_momentum_Ns"]),
                      num(r.get("peak_estimated_force_N")), num(r["final_force_N"]),
                      "yes" if r["escaped"] else "no", when, num(r["final_position_mm"][0])])
        shade: list[str | None] = [None] * 7
        colours.append(shade + [PASS_BG if r["escaped"] else FAIL_BG,
                                FAIL_BG if when == "not triggered" else None, None])
    y = table(fig, LEFT, y, RIGHT - LEFT, header, cells, fontsize=6.8, colours=colours,
              col_widths=[0.75, 1.25, 0.85, 0.95, 0.95, 0.85, 0.9, 0.75, 1.05, 0.8])
    thr = ("the threshold" if safe_stop_force_N is None
           else f"the {num(safe_stop_force_N)} N threshold")
    y = caption(fig, y - 0.012,
                "Escaped: the run's outcome (docs/model.md §5.6). Adjust at: first engagement of "
                "eq. 18 (adjust); stop at: the instant the safe stop froze the setpoint "
                "(safe-stop; '—': not applicable). Peak est. |F̂|: the largest estimated contact "
                "force once the safe stop is armed, which the safe stop compares with "
                f"{thr}. A safe stop ends the motion but the clamp persists, which is the "
                "paper's argument against it.")
    for r in _not_triggered(rows):
        y = caption(fig, y - 0.004,
                    f"{r['subject']}: the safe stop never triggered. The estimated force |F̂| "
                    f"peaked at {num(r.get('peak_estimated_force_N'))} N, under {thr}, while "
                    f"the true force reached {num(r['peak_force_N'])} N (the observer's lag "
                    "and steady error, eq. 17); the arm kept pressing (final force "
                    f"{num(r['final_force_N'])} N, peak true momentum "
                    f"{num(r['peak_contact_momentum_Ns'])} N·s).", colour=FAIL_FG,
                    weight="bold")
    return fig


# -------------------------------------------------------------------------------- sweep

def scenario_page(scenario: dict, rows: list) -> Figure:
    """A scenario beyond the paper's clamp (docs/model.md §5.1–5.6): what the arm touches and
    how, and per subject and case the outcome, the delivered momentum and the force."""
    name = scenario.get("name", "?")
    fig = page(f"Scenario: {name}", "Scenario")
    geo = (f"limb cross-section, centre {fmt(1000 * scenario['limb_center_m'][0])}, "
           f"{fmt(1000 * scenario['limb_center_m'][1])} mm, radius "
           f"{fmt(1000 * scenario['limb_radius_m'])} mm (either link)"
           if scenario.get("geometry") == "circle" else
           f"end effector against the plane through ({fmt(1000 * scenario['surface_x_m'])}, "
           f"{fmt(1000 * scenario.get('surface_y_m', 0.0))}) mm, normal "
           f"({fmt(scenario.get('normal', [1, 0])[0])}, {fmt(scenario.get('normal', [1, 0])[1])})")
    info = [("Scenario", f"{name}: {scenario.get('description', '')}"), ("Contact", geo),
            ("Environment", scenario.get("environment", "tissue")),
            ("Human", scenario.get("human", "clamped")),
            ("Approach speed [m/s]", fmt(scenario.get("approach_speed_m_s")))]
    y = table(fig, LEFT, 0.91, RIGHT - LEFT, ["Quantity", "Value"], info,
              col_widths=[0.3, 0.7], fontsize=8, align=["left", "left"], spacing=1.6)
    header = ["Subject", "Case", "Outcome", "Delivered\n|L_c| [N·s]", "Peak force\n[N]",
              "Force limit\n[N]", "Momentum\ncriterion", "Force\ncriterion"]
    cells = [[r["subject"], r["case"], r["outcome"], num(r["peak_contact_momentum_Ns"]),
              num(r["peak_force_N"]), num(r["force_limit_N"]),
              "met" if r["criterion_met"] else "NOT met",
              "met" if r["force_criterion_met"] else "NOT met"] for r in rows]
    y = table(fig, LEFT, y - 0.02, RIGHT - LEFT, header, cells, fontsize=7)
    caption(fig, y - 0.01, "Outcome (docs/model.md §5.6): escaped (the arm at rest, the "
            "contact ended or the arm withdrawn half-way), pinned (at rest under 0.5 N, still "
            "held), clamped (≥ 0.5 N), diverged (the loop stopped: non-finite "
            "state, joint speed, setpoint outside the workspace, elbow flip) or moving. A "
            "diverged run's figures are those up to the time it stopped.")
    return fig


#: Modules a page function imports besides this one's (pandas among the map page's): the page
#: worker that draws such pages imports them as it starts (render.PagePool).
PAGE_MODULES = {"map_page": ("momsafe_cli.maps.figures", "momsafe_cli.maps.grid",
                             "momsafe_cli.maps.output")}


def map_page(m: dict, kind: str, strategy: str = "", title: str = "") -> Figure:
    """A page of the robustness map (docs/maps.md) on an A4 page: ``kind`` is ``summary``,
    ``delivered_over_L_index``, ``force_over_limit``, ``outcome`` or ``difference`` (of
    ``strategy`` against the map's first strategy)."""
    from momsafe_cli.maps import figures as MF
    from momsafe_cli.maps.grid import MapSpec
    from momsafe_cli.maps.output import map_frame

    spec = MapSpec.from_dict(m["spec"])
    frame = map_frame(spec, m["rows"])
    margin = 0.03
    if kind == "summary":
        return MF.summary_page(spec, frame, size=A4, margin=margin)
    if kind == "outcome":
        fig = MF.outcome_page(spec, frame, strategy, size=A4, margin=margin)
    elif kind == "difference":
        fig = MF.difference_page(spec, frame, spec.strategies[0], strategy, size=A4,
                                 margin=margin)
    else:
        fig = MF.metric_page(spec, frame, strategy, kind, size=A4, margin=margin)
    if title:  # the contents' title on the page (the report's verify looks for it)
        fig.suptitle(f"{title}\n{spec.scenario}; black line: boundary of the safe region",
                     fontsize=11)
    return fig


def sweep_page(df) -> Figure:
    """Peak momentum and final force over a parameter sweep (sweep/summary.csv columns)."""
    fig = page("Parameter sweep", "7  Strategy comparison")
    w = RIGHT - LEFT - 0.02
    ax1 = _ax(fig, [LEFT + 0.02, 0.56, w, 0.32], "contact velocity v_c [m/s]",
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
    ax2.axhline(ESCAPE_FORCE_N, color="k", ls=":", lw=0.8,
                label=f"escape bound {fmt(ESCAPE_FORCE_N)} N")
    legend_above(ax1, fontsize=6.5)
    legend_above(ax2, fontsize=6.5)
    caption(fig, 0.11, f"{len(df['final_force_N'])} runs (points of one L_index are offset "
            "slightly in v_c so that they do not hide each other). Above the dotted line the "
            "delivered momentum exceeds the limit (the observer lag of eq. 17); a final force "
            "above the escape bound means the clamp persisted.")
    return fig


# -------------------------------------------------------------------------------- appendix

#: Table font and spacing of the appendix.
APPENDIX_FONT, APPENDIX_SPACING = 7.0, 0.5


def appendix_block_height(block: dict) -> float:
    """Height of one appendix block (heading and table) on an A4 page [figure fraction]."""
    return 0.022 + table_height(block["header"], block["rows"], block["widths"],
                                APPENDIX_FONT, APPENDIX_SPACING) + 0.014


def appendix_page(blocks: list, part: str = "") -> Figure:
    """Configuration tables: ``blocks`` = [{"heading", "header", "rows", "widths",
    "align"?, "mono"?}, ...] (the build paginates them with :func:`appendix_block_height`)."""
    fig = page("Appendix: configuration and software" + (f" ({part})" if part else ""),
               "8  Appendix")
    y = TOP
    for b in blocks:
        y = heading(fig, y, b["heading"]) - 0.002
        y = table(fig, LEFT, y, RIGHT - LEFT, b["header"], b["rows"], col_widths=b["widths"],
                  fontsize=APPENDIX_FONT, align=b.get("align") or ["left"] * len(b["header"]),
                  spacing=APPENDIX_SPACING) - 0.014
    return fig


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
    from momsafe_cli import __version__
    from momsafe_cli.atomic import atomic_path

    fmt_name = figure_format(path)
    # the mark by which a later command knows the file as its own (momsafe_cli/owned.py)
    mark = {"png": {"Software": f"momsafe {__version__}"}}.get(
        fmt_name, {"Creator": f"momsafe {__version__}"})
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt_name, dpi=150, metadata=mark)
