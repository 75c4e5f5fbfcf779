"""Strategy comparison (not a test): the paper's ``adjust``, ``safe-stop`` and ``none`` against
``bounded`` (docs/model.md §9) over the environments of docs/strategies.md.

Prints one row per environment and strategy: delivered momentum / L_index (the peak of
|∫F_contact dt|), peak contact force / F_max (the region's force limit), outcome, retreat
behind the first contact, time from the first contact to the last (escape; only when the
outcome is ``escaped``) and when the strategy acted; then the worst ``bounded`` ratio per
target.  Writes a PDF: the table pages, then one page per environment with the delivered
momentum and the contact force of ``adjust`` against ``bounded`` (and what each strategy
estimated).  Exits 1 if ``bounded`` misses a target.

    python benchmarks/strategy_comparison.py OUT.pdf [--velocity V] [--markdown]

``--markdown`` prints the table as Markdown (the form docs/strategies.md quotes).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from matplotlib.backends.backend_pdf import PdfPages

from momsafe_cli.atomic import atomic_path
from momsafe_cli.report.figures import LEFT, RIGHT, caption, footer, page, style, table
from momsafe_cli.sim import SimConfig, case_config, get_scenario, simulate
from momsafe_cli.sim.closed_loop import contact_end_text, flagged
from momsafe_cli.sim.config import NonIdeal

#: The brief's non-idealities (docs/strategies.md).
NON_IDEAL = NonIdeal(encoder_resolution=1e-5, torque_noise=0.05, model_error=0.1, delay=1)
#: (label, scenario, tissue scale, non-idealities, bound on bounded's delivered / L_index).
ENVIRONMENTS = (
    ("tissue x0.5", "paper-clamp", 0.5, None, 1.05),
    ("tissue x1", "paper-clamp", 1.0, None, 1.05),
    ("tissue x2", "paper-clamp", 2.0, None, 1.05),
    ("tissue x3", "paper-clamp", 3.0, None, 1.05),
    ("tissue x10", "paper-clamp", 10.0, None, 1.05),
    ("iso-clamp", "iso-clamp", 1.0, None, 1.10),
    ("rigid-clamp", "rigid-clamp", 1.0, None, 1.10),
    ("link-clamp", "link-clamp", 1.0, None, 1.05),
    ("oblique-clamp", "oblique-clamp", 1.0, None, 1.05),
    ("free-bump", "free-bump", 1.0, None, 1.05),
) + tuple((f"{name}, non-ideal", name, 1.0, NON_IDEAL, 1.15)
          for name in ("paper-clamp", "iso-clamp", "rigid-clamp", "link-clamp",
                       "oblique-clamp", "free-bump"))
CASES = ("adjust", "safe-stop", "none", "bounded")
#: Table rows per PDF page.
ROWS_PER_PAGE = 26
#: Final contact force below which a run counts as released [N] (the escape rule).
RELEASED = 0.5


def run_case(scenario: str, scale: float, nonideal, case: str, velocity: float):
    """One run at the step rule's step, checked by step halving (docs/model.md §5.2, §6)."""
    cfg = SimConfig(scenario=get_scenario(scenario, approach_speed=velocity),
                    tissue_scale=scale, nonideal=nonideal or NonIdeal())
    return simulate(case_config(case, cfg), check_step=True)


def row(label: str, case: str, res) -> dict:
    """The comparison figures of one run."""
    s = res.summary
    li = min(s["L_index_Ns"])
    force = np.linalg.norm(res.signals["F_contact"], axis=1)
    escape = None
    if s["outcome"] == "escaped" and s["first_contact_s"] is not None:
        touching = np.flatnonzero(force > 0.0)
        escape = float(res.t[touching[-1]] - s["first_contact_s"]) if touching.size else 0.0
    return {"environment": label, "strategy": case,
            "momentum_ratio": (s["peak_contact_momentum_Ns"] or 0.0) / li,
            "force_ratio": (s["peak_force_N"] or 0.0) / s["force_limit_N"],
            "outcome": s["outcome"] + (f" {s['end_s']:.2f} s" if s["outcome"] == "diverged"
                                       else ""),
            "retreat_mm": s["max_retreat_mm"], "escape_s": escape,
            "engaged_s": s["engaged_s"], "criterion_met": s["criterion_met"],
            "end": contact_end_text(s), "dt_s": res.diagnostics["dt_s"],
            "halving": res.diagnostics["step_halving"]}


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


HEADER = ("environment", "strategy", "L/L_index", "F/F_max", "outcome", "contact end",
          "retreat mm", "escape s", "acted s")


def cells(r: dict) -> list:
    """A row's cells; a figure that moved by 2 % or more under step halving is marked."""
    sh = r["halving"]
    return [r["environment"], r["strategy"],
            flagged(_fmt(r["momentum_ratio"], ".3f"), sh, "peak_contact_momentum_Ns"),
            flagged(_fmt(r["force_ratio"], ".2f"), sh, "peak_force_N"), r["outcome"],
            r["end"], _fmt(r["retreat_mm"], ".1f"), _fmt(r["escape_s"], ".2f"),
            _fmt(r["engaged_s"], ".3f")]


def text_table(rows) -> str:
    widths = [max(len(h), *(len(cells(r)[i]) for r in rows)) for i, h in enumerate(HEADER)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(HEADER, widths))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(cells(r), widths)) for r in rows]
    return "\n".join(lines)


def markdown_table(rows) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    for r in rows:
        c = cells(r)
        if r["strategy"] == "bounded":
            c = [f"**{x}**" for x in c]
        lines.append("| " + " | ".join(c) + " |")
    return "\n".join(lines)


def _traces(ax_l, ax_f, res, colour, label, estimate, est_label):
    t = res.t
    ax_l.plot(t, np.linalg.norm(res.signals["L_contact"], axis=1), color=colour, lw=1.4,
              label=f"{label}: delivered |∫F dt|")
    ax_l.plot(t, estimate, color=colour, lw=0.9, ls="--", label=f"{label}: {est_label}")
    ax_f.plot(t, np.linalg.norm(res.signals["F_contact"], axis=1), color=colour, lw=1.2,
              label=label)


def environment_page(label, runs, limit, l_index, velocity):
    """Delivered momentum and contact force of adjust against bounded in one environment."""
    fig = page(f"{label}: adjust against bounded", "strategy comparison")
    adjust, bounded = runs["adjust"], runs["bounded"]
    t0 = min(r.summary["first_contact_s"] or 10.0 for r in (adjust, bounded)) - 0.2
    ax_l = fig.add_axes([LEFT, 0.56, RIGHT - LEFT, 0.33])
    ax_f = fig.add_axes([LEFT, 0.16, RIGHT - LEFT, 0.33])
    _traces(ax_l, ax_f, adjust, "#1b7837", "adjust",
            np.linalg.norm(adjust.signals["L_hat"], axis=1), "observer |L̂|")
    _traces(ax_l, ax_f, bounded, "#762a83", "bounded", bounded.signals["L_bound"],
            "bound Λ (§9.2)")
    ax_l.axhline(l_index, color="#444444", lw=0.8, ls=":", label="L_index")
    ax_l.axhline(limit * l_index, color="#b2182b", lw=0.8, ls=":",
                 label=f"target {limit:g} L_index")
    # until both have escaped, diverged or acted, and a little after: 1 to 3 s
    ends = [r.t[-1] if r.summary["outcome"] == "diverged" else
            max(r.summary["engaged_s"] or t0, r.t[np.flatnonzero(
                np.linalg.norm(r.signals["F_contact"], axis=1) > 0.0)[-1]])
            for r in (adjust, bounded)]
    span = min(3.0, max(1.0, max(ends) - t0 + 0.6))
    for ax in (ax_l, ax_f):
        ax.set_xlim(t0, t0 + span)
        ax.legend(fontsize=6.5, loc="upper right")
    top = max(2.0 * l_index, 1.2 * limit * l_index)
    ax_l.set_ylim(0, top)
    ax_l.set_ylabel("momentum [N·s]")
    ax_f.set_ylabel("contact force [N]")
    ax_f.set_xlabel("t [s]")
    fmax = max(np.linalg.norm(r.signals["F_contact"], axis=1).max() for r in (adjust, bounded))
    ax_f.set_ylim(0, 1.1 * max(fmax, 1.0))
    s_a, s_b = adjust.summary, bounded.summary
    caption(fig, 0.105,
            f"Approach at {velocity:g} m/s, L_index = {l_index:g} N·s.  adjust: "
            f"{s_a['outcome']}, delivered {s_a['peak_contact_momentum_Ns']:.2f} N·s; bounded: "
            f"{s_b['outcome']}, delivered {s_b['peak_contact_momentum_Ns']:.2f} N·s, retreat "
            f"triggered at {_fmt(s_b['engaged_s'], '.3f')} s (contact at "
            f"{_fmt(s_b['first_contact_s'], '.3f')} s).  Solid: the momentum the human "
            "received; dashed: what the strategy acted on (adjust: the observer's estimate, "
            "bounded: its bound on the momentum delivered by the end of unloading).")
    return fig


def table_pages(rows, velocity):
    pages = []
    chunks = [rows[i:i + ROWS_PER_PAGE] for i in range(0, len(rows), ROWS_PER_PAGE)]
    for n, chunk in enumerate(chunks):
        fig = page(f"Strategy comparison ({n + 1}/{len(chunks)})", "strategy comparison")
        colours = [["#ece2f0" if r["strategy"] == "bounded" else None] * len(HEADER)
                   for r in chunk]
        height = table(fig, LEFT, 0.92, RIGHT - LEFT, HEADER, [cells(r) for r in chunk],
                       col_widths=[2.4, 1.1, 1.9, 1.7, 1.3, 2.0, 0.9, 0.8, 0.8],
                       fontsize=6.5, colours=colours)
        caption(fig, 0.90 - height,
                f"Approach at {velocity:g} m/s, L_index = 10 N·s, the step rule's dt (0.1 ms; "
                "ISO spring 50 µs, rigid 12.5 µs).  A figure that changes by 2 % or more when "
                "the step is halved is marked unconverged with the change.  L/L_index: the "
                "peak delivered momentum |∫F_contact dt|; F/F_max: the peak contact force "
                "over the region's limit (2 F_max for the free limb); retreat: the largest "
                "displacement behind the position of first contact, against the contact "
                "normal; escape: first to last contact (escaped runs); acted: when the "
                "strategy first acted.  Non-ideal: encoder resolution 1e-5 rad, torque noise "
                "0.05 N·m, model error +10 %, one step of delay.")
        pages.append(fig)
    return pages


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pdf", help="PDF to write")
    ap.add_argument("--velocity", type=float, default=0.25, help="approach speed [m/s]")
    ap.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    rows, runs = [], {}
    for label, scenario, scale, nonideal, _limit in ENVIRONMENTS:
        for case in CASES:
            res = run_case(scenario, scale, nonideal, case, args.velocity)
            rows.append(row(label, case, res))
            if case in ("adjust", "bounded"):
                runs.setdefault(label, {})[case] = res
    wall = time.perf_counter() - t0
    print(markdown_table(rows) if args.markdown else text_table(rows))
    print(f"\n{len(rows)} runs in {wall:.1f} s")
    failures = []
    worst = {}
    for (label, _sc, _s, _ni, limit), r in zip(ENVIRONMENTS,
                                              [r for r in rows if r["strategy"] == "bounded"]):
        worst[limit] = max(worst.get(limit, 0.0), r["momentum_ratio"])
        if (r["momentum_ratio"] > limit or not r["outcome"].startswith("escaped")
                or (r["retreat_mm"] or 0.0) > 50.0):
            failures.append(label)
    for limit, w in sorted(worst.items()):
        print(f"bounded, target <= {limit:g} L_index: worst {w:.3f}")
    with style(), atomic_path(args.pdf, suffix=".pdf.tmp") as tmp, PdfPages(tmp) as pdf:
        figs = table_pages(rows, args.velocity)
        figs += [environment_page(label, runs[label], limit, 10.0, args.velocity)
                 for label, _sc, _s, _ni, limit in ENVIRONMENTS]
        for i, fig in enumerate(figs):
            footer(fig, "momsafe strategy comparison (benchmarks/strategy_comparison.py)",
                   i + 1, len(figs))
            pdf.savefig(fig)
    print(f"wrote {args.pdf} ({len(figs)} pages)")
    if failures:
        print(f"bounded misses a target in: {', '.join(failures)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
