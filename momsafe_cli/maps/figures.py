"""The pages of ``map.pdf``: per strategy a heat map of the delivered momentum / L_index
(a diverging colour map centred at 1), of the peak force / F_max and of the outcome, the
boundary of the safe region drawn on each, and with two strategies their difference."""

from __future__ import annotations

from typing import Any

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.colors import BoundaryNorm, ListedColormap, TwoSlopeNorm
from matplotlib.figure import Figure

from momsafe_cli import __version__
from momsafe_cli.atomic import atomic_path
from momsafe_cli.maps.axes import Axis
from momsafe_cli.maps.grid import MapSpec
from momsafe_cli.units import unit
from momsafe_cli.wording import counted

#: Every outcome of a run (``sim.closed_loop.OUTCOMES``) and a failed cell, in legend order.
OUTCOME_COLOURS = {"escaped": "#1a9850", "moving": "#a6d96a", "pinned": "#fee08b",
                   "clamped": "#fdae61", "chattering": "#f46d43", "diverged": "#d73027",
                   "failed": "#404040"}
#: metric -> (title, colour-bar label, centre of the diverging map)
METRICS = {"delivered_over_L_index": ("Delivered momentum / L_index",
                                      "peak |∫F dt| / L_index [-]", 1.0),
           "force_over_limit": ("Peak contact force / F_max",
                                "peak force / force limit [-]", 1.0)}
PAGE = (11.0, 8.5)
#: Panels of a third axis shown at most (evenly chosen among its values).
MAX_PANELS = 6


def _edges(axis: Axis) -> np.ndarray:
    """Cell edges of an axis for pcolormesh (index positions for a categorical axis)."""
    if axis.categorical or len(axis.values) == 1:
        return np.arange(len(axis.values) + 1) - 0.5
    v = np.asarray(axis.values, float)
    if axis.log:
        lv = np.log(v)
        mid = 0.5 * (lv[1:] + lv[:-1])
        return np.exp(np.concatenate([[2 * lv[0] - mid[0]], mid, [2 * lv[-1] - mid[-1]]]))
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _centres(axis: Axis) -> np.ndarray:
    return np.arange(len(axis.values)) if axis.categorical else np.asarray(axis.values, float)


def _format_axis(ax, axis: Axis, which: str) -> None:
    set_label = ax.set_xlabel if which == "x" else ax.set_ylabel
    set_label(axis.label)
    if axis.categorical:
        ticks = (ax.set_xticks if which == "x" else ax.set_yticks)
        ticks(range(len(axis.values)), [v.replace("_", " ") for v in axis.values],
              rotation=90 if which == "x" else 0, fontsize=7)
    elif axis.log:
        (ax.set_xscale if which == "x" else ax.set_yscale)("log")


def _grid(spec: MapSpec, part: pd.DataFrame, column: str) -> np.ndarray:
    """``column`` of one strategy's rows as an array of the map's shape (NaN where empty)."""
    values = part[column]
    if column == "safe":
        return values.fillna(False).astype(float).to_numpy().reshape(spec.shape)
    return pd.to_numeric(values, errors="coerce").to_numpy(float).reshape(spec.shape)


def _panels(spec: MapSpec):
    """(title, index into the third axis) of each panel: one panel without a third axis."""
    if len(spec.axes) < 3:
        return [("", None)]
    third = spec.axes[2]
    idx = np.unique(np.linspace(0, len(third.values) - 1, min(MAX_PANELS, len(third.values)))
                    .round().astype(int))
    return [(f"{third.name} = {_value(third, i)} {unit(third.unit)}".rstrip(), int(i))
            for i in idx]


def _value(axis: Axis, i: int) -> str:
    v = axis.values[i]
    return v if axis.categorical else f"{v:.4g}"


def _slice(arr: np.ndarray, k):
    return arr if k is None else arr[..., k]


def _draw(ax, spec: MapSpec, values: np.ndarray, safe: np.ndarray, cmap, norm):
    """One panel: a heat map (2 or 3 axes) or a curve (1 axis), the safe region's boundary."""
    xa = spec.axes[0]
    if len(spec.axes) == 1:
        x = _centres(xa)
        ax.plot(x, values, "o-", color="#2c7bb6", ms=3)
        for i, ok in enumerate(safe):
            if ok:
                lo, hi = _edges(xa)[i], _edges(xa)[i + 1]
                ax.axvspan(lo, hi, color="#1a9850", alpha=0.12, lw=0)
        _format_axis(ax, xa, "x")
        return None
    ya = spec.axes[1]
    ax.grid(False)
    mesh = ax.pcolormesh(_edges(xa), _edges(ya), values.T, cmap=cmap, norm=norm,
                         shading="flat")
    if 0 < np.nansum(safe) < safe.size:
        X, Y = np.meshgrid(_centres(xa), _centres(ya), indexing="ij")
        ax.contour(X, Y, safe, levels=[0.5], colors="k", linewidths=1.6)
    _format_axis(ax, xa, "x")
    _format_axis(ax, ya, "y")
    return mesh


#: Room around a map's panels [in]: a panel's tick labels and label left of it and below it,
#: its title above it, the gap to the next panel; the page title; the colour bar and its
#: labels to the right.  Fixed, not found by a layout engine (which measured every page's text
#: twice: half of a page's drawing time): the labels of a map are of few kinds, and the
#: figures pass the report's layout check for 1, 2 and 3 axes (tests/test_map.py).
PANEL_LEFT, PANEL_BOTTOM, PANEL_TITLE, PANEL_GAP = 0.78, 0.5, 0.24, 0.2
PAGE_TITLE, BAR_ROOM, BAR_WIDTH = 0.62, 1.25, 0.22
#: Width of one character of a tick label, and of a number's [in] (7 pt, with room).
CHAR_IN, NUMBER_IN = 0.058, 0.3


def _names_room(names, which: str) -> float:
    """Room tick labels that are names take beyond a number's [in] (``which`` "x": turned
    upright below the panel)."""
    if not names:
        return 0.0
    longest = max(len(str(v)) for v in names) * CHAR_IN
    return longest if which == "x" else max(0.0, longest - NUMBER_IN)


def _names(axis: Axis) -> tuple:
    return axis.values if axis.categorical else ()


def _page(spec: MapSpec, title: str, fill, size=PAGE, margin: float = 0.0,
          y_names: tuple = (), bar_names: tuple = ()) -> tuple[Figure, np.ndarray, Any, Any]:
    """A page of panels; ``fill(ax, k)`` draws panel k and returns its mappable (or None).
    ``size`` [in]; ``margin``: the share of the page kept free at the top and the bottom (a
    report's header and footer); ``y_names``, ``bar_names``: the tick labels of a map of one
    axis (its y axis) and of the colour bar when they are names (the outcomes).  Returns the
    figure, its panels, the first mappable and the axes for its colour bar (None for a map of
    one axis: a curve, no colours)."""
    panels = _panels(spec)
    n = len(panels)
    cols = min(n, 3 if size[0] > size[1] else 2)
    rows = int(np.ceil(n / cols))
    width, height = size
    bar = len(spec.axes) >= 2
    x0, x1 = 0.0, width - (BAR_ROOM + _names_room(bar_names, "y") if bar else PANEL_GAP)
    y0, y1 = height * margin, height * (1 - margin) - PAGE_TITLE
    left = PANEL_LEFT + _names_room(_names(spec.axes[1]) if len(spec.axes) > 1 else y_names, "y")
    bottom = PANEL_BOTTOM + _names_room(_names(spec.axes[0]), "x")
    top = PANEL_TITLE if panels[0][0] else PANEL_GAP
    cw, ch = (x1 - x0) / cols, (y1 - y0) / rows
    fig = Figure(figsize=size)
    axes = []
    for k in range(n):
        r, c = divmod(k, cols)
        cx, cy = x0 + c * cw, y1 - (r + 1) * ch
        axes.append(fig.add_axes(((cx + left) / width, (cy + bottom) / height,
                                  (cw - left - PANEL_GAP) / width, (ch - bottom - top) / height)))
    mappable = None
    for ax, (sub, k) in zip(axes, panels):
        m = fill(ax, k)
        mappable = mappable or m
        if sub:
            ax.set_title(sub, fontsize=9)
    cax = None
    if bar:
        tall = 0.85 * (y1 - y0 - bottom - top)
        cax = fig.add_axes(((x1 + 0.15) / width, (y0 + bottom + 0.075 * (y1 - y0)) / height,
                            BAR_WIDTH / width, tall / height), label="<colorbar>")
    fig.suptitle(title, fontsize=13)
    return fig, np.array(axes, dtype=object), mappable, cax


def metric_page(spec: MapSpec, frame: pd.DataFrame, strategy: str, metric: str,
                **page) -> Figure:
    """Heat map of ``metric`` (:data:`METRICS`) for ``strategy``, the safe boundary in black."""
    part = frame[frame["strategy"] == strategy]
    title, label, centre = METRICS[metric]
    values = _grid(spec, part, metric)
    safe = _grid(spec, part, "safe")
    finite = values[np.isfinite(values)]
    hi = max(float(finite.max()) if finite.size else 2 * centre, centre * 1.001)
    lo = min(float(finite.min()) if finite.size else 0.0, centre * 0.999)
    norm = TwoSlopeNorm(vcenter=centre, vmin=lo, vmax=hi)
    cmap = matplotlib.colormaps["RdBu_r"].with_extremes(bad="#bdbdbd")

    def fill(ax, k):
        m = _draw(ax, spec, _slice(values, k), _slice(safe, k), cmap, norm)
        if len(spec.axes) == 1:
            ax.axhline(centre, color="k", lw=0.8, ls="--")
            ax.set_ylabel(label)
        return m

    fig, axes, mappable, cax = _page(spec, f"{title} — {strategy} ({spec.scenario})\nblack "
                                           "line: boundary of the safe region", fill, **page)
    if mappable is not None:
        fig.colorbar(mappable, cax=cax, label=label)
    return fig


def outcome_page(spec: MapSpec, frame: pd.DataFrame, strategy: str, **page) -> Figure:
    """The outcome of every cell as categories (escaped, moving, pinned, clamped, chattering,
    diverged, failed)."""
    part = frame[frame["strategy"] == strategy]
    names = list(OUTCOME_COLOURS)
    codes = part["outcome"].map({n: i for i, n in enumerate(names)}).to_numpy(float) \
        .reshape(spec.shape)
    safe = _grid(spec, part, "safe")
    cmap = ListedColormap([OUTCOME_COLOURS[n] for n in names])
    norm = BoundaryNorm(np.arange(len(names) + 1) - 0.5, len(names))

    def fill(ax, k):
        vals = _slice(codes, k)
        if len(spec.axes) == 1:
            x = _centres(spec.axes[0])
            ax.scatter(x, vals, c=[OUTCOME_COLOURS[names[int(v)]] for v in vals], s=30)
            ax.set_yticks(range(len(names)), names)
            ax.set_ylim(-0.5, len(names) - 0.5)
            ax.set_ylabel("outcome")
            _format_axis(ax, spec.axes[0], "x")
            return None
        return _draw(ax, spec, vals, _slice(safe, k), cmap, norm)

    fig, axes, mappable, cax = _page(spec, f"Outcome — {strategy} ({spec.scenario})\nblack "
                                           "line: boundary of the safe region", fill,
                                     y_names=tuple(names) if len(spec.axes) == 1 else (),
                                     bar_names=tuple(names), **page)
    if mappable is not None:
        bar = fig.colorbar(mappable, cax=cax, ticks=range(len(names)), label="outcome")
        bar.ax.set_yticklabels(names)
    return fig


def difference_page(spec: MapSpec, frame: pd.DataFrame, a: str, b: str, **page) -> Figure:
    """Delivered momentum / L_index of ``b`` minus that of ``a`` (negative: ``b`` delivers
    less)."""
    va = _grid(spec, frame[frame["strategy"] == a], "delivered_over_L_index")
    vb = _grid(spec, frame[frame["strategy"] == b], "delivered_over_L_index")
    diff = vb - va
    safe = _grid(spec, frame[frame["strategy"] == b], "safe")
    finite = np.abs(diff[np.isfinite(diff)])
    span = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
    norm = TwoSlopeNorm(vcenter=0.0, vmin=-span, vmax=span)
    cmap = matplotlib.colormaps["PuOr_r"].with_extremes(bad="#bdbdbd")
    label = f"({b} − {a}) delivered / L_index [-]"

    def fill(ax, k):
        m = _draw(ax, spec, _slice(diff, k), _slice(safe, k), cmap, norm)
        if len(spec.axes) == 1:
            ax.axhline(0.0, color="k", lw=0.8, ls="--")
            ax.set_ylabel(label)
        return m

    fig, axes, mappable, cax = _page(spec, f"Difference: {b} − {a}, delivered momentum / "
                                           f"L_index\nblack line: {b}'s safe region", fill,
                                     **page)
    if mappable is not None:
        fig.colorbar(mappable, cax=cax, label=label)
    return fig


def summary_page(spec: MapSpec, frame: pd.DataFrame, size=PAGE, margin: float = 0.0) -> Figure:
    """Cover: what was varied, the share of safe cells and the outcomes per strategy."""
    fig = Figure(figsize=size)
    ax = fig.add_axes((0.06, 0.06 + margin, 0.88, 0.86 - 2 * margin))
    ax.axis("off")
    lines = [f"Robustness map — scenario {spec.scenario}, {counted(spec.n_cells, 'cell')} × "
             f"{counted(len(spec.strategies), 'strategy')}", ""]
    for a in spec.axes:
        vals = ", ".join(_value(a, i) for i in range(len(a.values)))
        width = 70 if size[0] < size[1] else 110
        lines.append(f"axis {a.label}: {counted(len(a.values), 'value')}"
                     f"{' (log)' if a.log else ''}:")
        lines.append(f"    {vals[:width]}{'…' if len(vals) > width else ''}")
    lines.append("L_index: " + (f"{spec.l_index:g} N·s" if spec.l_index else
                                f"from the body region ({spec.contact}), 2E/v_c"))
    lines += ["", "A cell is safe when the delivered momentum is within", "L_index on every "
              "axis and in norm, the peak force within", "the region's limit, and the human is "
              "neither left clamped", "or pinned nor the loop diverged.", ""]
    for s in spec.strategies:
        part = frame[frame["strategy"] == s]
        counts = part["outcome"].value_counts()
        shares = ", ".join(f"{n} {counts.get(n, 0)}" for n in OUTCOME_COLOURS
                           if counts.get(n, 0))
        lines.append(f"{s:<16} safe {part['safe'].mean():6.1%}   ({shares})")
    ax.text(0, 1, "\n".join(lines), va="top", family="monospace",
            fontsize=10 if size[0] > size[1] else 8)
    return fig


def map_figures(spec: MapSpec, frame: pd.DataFrame) -> list:
    """Every page of ``map.pdf``, in order."""
    figs = [summary_page(spec, frame)]
    for s in spec.strategies:
        figs += [metric_page(spec, frame, s, "delivered_over_L_index"),
                 metric_page(spec, frame, s, "force_over_limit"), outcome_page(spec, frame, s)]
    if len(spec.strategies) >= 2:
        first = spec.strategies[0]
        figs += [difference_page(spec, frame, first, s) for s in spec.strategies[1:]]
    return figs


def write_pdf(spec: MapSpec, frame: pd.DataFrame, path) -> int:
    """Write ``map.pdf`` atomically; return its number of pages."""
    figs = map_figures(spec, frame)
    # Creator: the mark by which a later map knows the file as its own (momsafe_cli/owned.py)
    with atomic_path(path, suffix=".pdf") as tmp, \
            PdfPages(tmp, metadata={"Creator": f"momsafe {__version__}"}) as pdf:
        for fig in figs:
            pdf.savefig(fig)
    return len(figs)
