"""Step convergence of the reported figures (not a test): every environment of the strategy
comparison (every scenario of ``momsafe simulate --list-scenarios``, the tissue scales, the
non-ideal rows) under every strategy, at the step rule's step (docs/model.md §5.2), each run
repeated at dt/2 (docs/model.md §6).

Prints one row per run: the step, the outcome and how the contact ended, and for the peak
delivered momentum, the peak contact force and the final force (the mean over the last
second) the value and its change under step halving, marked when it is 2 % or more; then the
count of unconverged figures and the wall time.

    python benchmarks/step_convergence.py [--markdown] [--workers N]

``--markdown`` prints the table docs/strategies.md quotes.
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ThreadPoolExecutor

from strategy_comparison import ENVIRONMENTS, run_case

from momsafe_cli.sim.closed_loop import contact_end_text

#: Every comparison case (``momsafe simulate --strategy``).
CASES = ("adjust", "none", "no-compensator", "safe-stop", "bounded")
FIGURES = (("peak_contact_momentum_Ns", "peak L N·s", ".4g"), ("peak_force_N", "peak F N", ".4g"),
           ("final_force_N", "final F N", ".4g"))
HEADER = ("environment", "strategy", "dt µs", "outcome", "contact end") + tuple(
    label for _k, label, _f in FIGURES) + ("converged",)


def cell(fig: dict, spec: str) -> str:
    value = "-" if fig["value"] is None else format(fig["value"], spec)
    rel = fig["relative_change"]
    change = "n/a" if rel is None else f"{100.0 * rel:.2g} %"
    return f"{value} ({change})" if fig["converged"] else f"**{value} ({change}) ✗**"


def row(label: str, case: str, res) -> list:
    s, sh = res.summary, res.diagnostics["step_halving"]
    return [label, case, f"{1e6 * res.diagnostics['dt_s']:g}", s["outcome"],
            contact_end_text(s)] + [cell(sh["figures"][k], spec) for k, _l, spec in FIGURES] + [
        "yes" if sh["converged"] else "**no**" + ("" if sh["same_outcome"] else
                                                  f" (dt/2: {sh['half_dt_outcome']})")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="threads")
    ap.add_argument("--velocity", type=float, default=0.25, help="approach speed [m/s]")
    args = ap.parse_args(argv)
    jobs = [(label, sc, scale, ni, case) for label, sc, scale, ni, _lim in ENVIRONMENTS
            for case in CASES]
    t0 = time.perf_counter()
    run_case(*jobs[0][1:], args.velocity)   # loads (or compiles) the core once
    with ThreadPoolExecutor(max_workers=args.workers) as pool:
        results = list(pool.map(lambda j: run_case(*j[1:], args.velocity), jobs))
    wall = time.perf_counter() - t0
    rows = [row(j[0], j[4], r) for j, r in zip(jobs, results)]
    if args.markdown:
        print("| " + " | ".join(HEADER) + " |")
        print("|" + "---|" * len(HEADER))
        for r in rows:
            print("| " + " | ".join(r) + " |")
    else:
        widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(HEADER)]
        for r in [list(HEADER)] + rows:
            print("  ".join(c.ljust(w) for c, w in zip(r, widths)))
    bad = sum(not r.diagnostics["step_halving"]["figures"][k]["converged"]
              for r in results for k, _l, _s in FIGURES)
    runs = sum(not r.diagnostics["step_halving"]["converged"] for r in results)
    print(f"\n{len(results)} runs (each twice: dt and dt/2) in {wall:.1f} s; {bad} of "
          f"{3 * len(results)} figures unconverged, {runs} runs not converged")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
