"""A small run directory (ingest, fit, criteria, the simulated cases) for the report tests."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np

RAW = Path(__file__).resolve().parents[1] / "data" / "raw"


def make_run_dir(run_dir, subjects=("S01",), *, region="upper_arm_elbow", contact="transient",
                 velocity=0.25, l_index=None, cases=None, duration=None, scenario=None):
    """Write RUN_DIR/{store.h5, fits/, criteria.json, sims/} for ``subjects`` of the bundled data.

    ``l_index`` (N*s) replaces the criterion derived from the body region (the record then says
    so, as the batch runner writes it).  ``scenario`` names another scenario than the paper's.
    """
    from momsafe_cli.criteria import criteria
    from momsafe_cli.layout import criteria_path, fit_path, sim_path
    from momsafe_cli.sim import SimConfig, simulate
    from momsafe_cli.sim.config import CASES
    from momsafe_cli.sim.scenario import get_scenario, paper_clamp
    from momsafe_cli.stages.fit import fit as run_fit
    from momsafe_cli.stages.ingest import ingest as run_ingest
    from momsafe_cli.tissue.fit import load_fit_json

    run_dir = Path(run_dir)
    raw = run_dir / "_raw"
    for s in subjects:
        shutil.copytree(RAW / s, raw / s)
    run_ingest(raw, run_dir / "store.h5")
    run_fit(run_dir / "store.h5", run_dir / "fits")
    if l_index is None:
        crit = criteria(region=region, contact=contact, velocity=velocity)
        crit["inputs"] = {"body_region": region, "contact": contact, "velocity_m_s": velocity}
        li = (crit["L_index_Ns"], crit["L_index_Ns"])
    else:
        li = (float(l_index), float(l_index))
        crit = {"E_index_J": None, "v_c_m_s": velocity, "L_index_Ns": li[0],
                "source": "L_index given directly", "inputs": {"l_index_Ns": list(li)}}
    criteria_path(run_dir).write_text(json.dumps(crit, indent=2) + "\n")
    kw = {} if duration is None else {"duration": duration}
    sc = (paper_clamp(approach_speed=velocity, **kw) if scenario is None
          else get_scenario(scenario, approach_speed=velocity, **kw))
    for s in subjects:
        params, _doc = load_fit_json(fit_path(run_dir, s))
        base = SimConfig(scenario=sc, tissue=params, tissue_source=f"fit:{s}", l_index=li,
                         criteria={k: v for k, v in crit.items() if k != "inputs"})
        for case, (strategy, comp) in CASES.items():
            if cases is not None and case not in cases:
                continue
            res = simulate(base.replace(strategy=strategy, compensator=comp))
            res.save_h5(sim_path(run_dir, s, case))
            doc = dict(res.summary)
            doc["diagnostics"] = res.diagnostics
            doc["success"] = res.success
            doc["message"] = res.message
            sim_path(run_dir, s, case, ".json").write_text(json.dumps(doc, indent=2) + "\n")
    shutil.rmtree(raw)
    return run_dir


# ------------------------------------------------------------------------------ page layout

#: A unit in an axis label: one style everywhere, "[N·s]" (brackets, middle dot, superscripts).
UNIT = re.compile(r"\[[^\[\]]+\]")
#: The other styles, which must not appear in any text the report draws.
OTHER_UNIT_STYLE = re.compile(r"\bN\*s\b|\bmm\^\d|\bs\^\d|\(N·s\)|\(N\)|\(mm\)|\(s\)")
#: Overlaps smaller than this are rounding [px at 100 dpi].
TOL_PX = 1.0


def _drawn_texts(fig):
    """Draw ``fig`` at 100 dpi (no pixels) and return (text, bbox) of every text drawn, and
    the renderer."""
    from matplotlib.text import Text

    drawn, seen = [], {}
    orig = Text.draw

    def record(self, renderer):
        orig(self, renderer)
        seen["renderer"] = renderer
        if self.get_visible() and self.get_text().strip():
            drawn.append((self, Text.get_window_extent(self, renderer)))

    Text.draw = record
    try:
        fig.set_dpi(100)
        fig.draw_without_rendering()
    finally:
        Text.draw = orig
    return drawn, seen.get("renderer")


def _inside(inner, outer, tol=TOL_PX):
    return (inner.x0 >= outer.x0 - tol and inner.x1 <= outer.x1 + tol
            and inner.y0 >= outer.y0 - tol and inner.y1 <= outer.y1 + tol)


def _overlap(a, b, tol=TOL_PX):
    return (min(a.x1, b.x1) - max(a.x0, b.x0) > tol) and (min(a.y1, b.y1) - max(a.y0, b.y0) > tol)


def _describe(t):
    where = "figure" if t.axes is None else (t.axes.get_title(loc="left") or "axes")
    return f"{t.get_text()[:40]!r} ({where})"


def _covers_data(ax, box, renderer) -> list:
    """What of an axes' lines, markers, bands and bars the display box ``box`` lies on."""
    from matplotlib.collections import PolyCollection

    out = []
    for line in ax.get_lines():
        if not line.get_visible() or not len(line.get_xdata()):
            continue
        path = line.get_transform().transform_path(line.get_path())
        if line.get_linestyle() not in ("None", "none", "", " ") and \
                path.intersects_bbox(box, filled=False):
            out.append(f"the line {line.get_label()!r}")
        elif line.get_marker() not in ("None", "none", "", " ", None):
            v = path.vertices
            if np.any((v[:, 0] > box.x0) & (v[:, 0] < box.x1) & (v[:, 1] > box.y0)
                      & (v[:, 1] < box.y1)):
                out.append(f"markers of {line.get_label()!r}")
    for coll in ax.collections:
        if isinstance(coll, PolyCollection) and coll.get_visible():
            for p in coll.get_paths():
                if coll.get_transform().transform_path(p).intersects_bbox(box, filled=True):
                    out.append("a band")
                    break
    for cont in ax.containers:
        for patch in cont:
            if _overlap(patch.get_window_extent(renderer), box):
                out.append("a bar")
                break
    return out


def _on_data(ax, drawn, renderer) -> list:
    """Problems where a legend inside the plot or a text placed in it lies on the data."""
    out = []
    leg = ax.get_legend()
    if leg is not None and leg.get_visible():
        box = leg.get_window_extent(renderer)
        if _overlap(box, ax.get_window_extent(renderer)):   # outside, it covers nothing
            out += [f"legend covers {what}" for what in _covers_data(ax, box, renderer)]
    for t, box in drawn:
        if t in ax.texts:
            out += [f"text {t.get_text()[:30]!r} lies on {what}"
                    for what in _covers_data(ax, box, renderer)]
    return out


def _is_number(text: str) -> bool:
    try:
        float(text.replace("\u2212", "-"))
    except ValueError:
        return False
    return True


def layout_problems(fig) -> list:
    """Everything a reader would squint at on a page, as messages: texts overlapping one
    another, leaving the figure, leaving their table cell or axes, lying on another plot;
    legends on data; axes whose numbers have no label or a label without a unit in brackets;
    another unit style."""
    drawn, renderer = _drawn_texts(fig)
    problems = []
    page = fig.bbox
    for t, bb in drawn:
        if not _inside(bb, page):
            problems.append(f"text leaves the page: {_describe(t)}")
        if OTHER_UNIT_STYLE.search(t.get_text()):
            problems.append(f"unit not in the report's style: {_describe(t)}")
        cell = getattr(t, "momsafe_cell", None)
        if cell is not None:
            if not _inside(bb, fig.transFigure.transform_bbox(cell)):
                problems.append(f"text leaves its table cell: {_describe(t)}")
        elif t.axes is not None and t in t.axes.texts and \
                not _inside(bb, t.axes.get_window_extent(renderer)):
            problems.append(f"text leaves its axes: {_describe(t)}")
    from matplotlib.text import Text

    plots = [ax for ax in fig.axes if ax.axison and ax.get_visible()]
    owner = {id(t): ax for ax in fig.axes for t in ax.findobj(Text)}   # insets: their parent
    for t, bb in drawn:
        for ax in plots:
            if owner.get(id(t)) is ax:
                continue                   # its own plot (or the plot its inset lies in)
            if _overlap(bb, ax.bbox):
                problems.append(f"text lies on another plot: {_describe(t)} on "
                                f"{ax.get_title(loc='left') or 'axes'!r}")
    for i in range(len(drawn)):
        for j in range(i + 1, len(drawn)):
            if _overlap(drawn[i][1], drawn[j][1]):
                problems.append(f"texts overlap: {_describe(drawn[i][0])} and "
                                f"{_describe(drawn[j][0])}")
    shown = {id(t) for t, _ in drawn}
    for ax in fig.axes:
        if not ax.axison or not ax.get_visible():
            continue
        problems += [f"{ax.get_title(loc='left') or 'axes'}: {p}"
                     for p in _on_data(ax, drawn, renderer)]
        for axis, label in ((ax.xaxis, ax.get_xlabel()), (ax.yaxis, ax.get_ylabel())):
            numbers = [t for t in axis.get_ticklabels() if id(t) in shown]
            if not numbers:
                continue                   # no tick labels drawn (a shared axis)
            categorical = not all(_is_number(t.get_text()) for t in numbers)
            name = ax.get_title(loc="left") or "inset"
            if not label:
                problems.append(f"{name}: {axis.axis_name} axis has no label")
            elif not categorical and not UNIT.search(label):
                problems.append(f"{name}: {axis.axis_name} label {label!r} has no [unit]")
    return problems
