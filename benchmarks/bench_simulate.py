"""Benchmark of the closed-loop simulation (not a test).

Prints: the paper scenario (20 s at dt = 0.1 ms) with ``simulate()`` after warm-up and with the
lean loop of ``lean_loop.py`` (the same closed loop as one bare compiled function: the least
work the loop can be done in), both the median of several runs measured alternately in this
process, and their ratio (target: ``simulate()`` at most 1.5 times the lean loop); the same
scenario with the straightforward per-step Python/NumPy reference implementation; and a batch
of scenarios (L_index x v_c x tissue parameters) on all CPUs.  Exits with status 1 if the lean
loop and ``simulate()`` disagree (peak contact momentum, final position and joint state to
1e-9 relative): then the yardstick is not the same closed loop.

    python benchmarks/bench_simulate.py [--reference-seconds S] [--batch N] [--workers W]
                                        [--repeat R]

``--reference-seconds`` limits the reference run to the first S simulated seconds (its time is
then scaled to 20 s; default: the full 20 s).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time

import numpy as np
from lean_loop import run_lean  # beside this script

from momsafe_cli.sim import SimConfig, simulate, sweep
from momsafe_cli.sim.reference import reference_simulate
from momsafe_cli.tissue.model import TABLE_I

#: simulate() may take at most this many times the lean loop.
TARGET_RATIO = 1.5
#: Relative agreement required between the lean loop and simulate().
AGREEMENT = 1e-9


def _agreement(res, lean) -> dict:
    """Relative differences between simulate()'s result and the lean loop's final figures."""
    peak, x, y, th1, th2, w1, w2 = lean
    pos = np.array(res.summary["final_position_mm"]) / 1000.0
    theta = res.signals["theta"][-1]
    dtheta = res.signals["dtheta"][-1]

    def rel(a, b):
        a, b = np.atleast_1d(a), np.atleast_1d(b)
        return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))

    return {"peak contact momentum": rel(res.summary["peak_contact_momentum_Ns"], peak),
            "final position": rel(pos, [x, y]),
            "final joint angles": rel(theta, [th1, th2]),
            # θ' is near rest at the end: relative to the largest speed of the run
            "final joint velocities": float(np.linalg.norm(dtheta - [w1, w2])
                                            / np.abs(res.signals["dtheta"]).max())}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference-seconds", type=float, default=20.0)
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--repeat", type=int, default=9)
    args = ap.parse_args(argv)

    cfg = SimConfig()
    t0 = time.perf_counter()
    simulate(cfg)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_lean(cfg)
    first_lean = time.perf_counter() - t0
    times, lean_times = [], []
    for _ in range(args.repeat):      # alternate, so both see the same machine load
        t0 = time.perf_counter()
        res = simulate(cfg)
        times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        lean = run_lean(cfg)
        lean_times.append(time.perf_counter() - t0)
    compiled = statistics.median(times)
    lean_t = statistics.median(lean_times)
    ratio = compiled / lean_t
    kernel = res.diagnostics["wall_time_s"]
    print(f"paper scenario (20 s, dt = {cfg.dt:g} s, {cfg.n_steps} steps)")
    print(f"  first call (load from the disk cache or compile): {first * 1e3:9.1f} ms "
          f"(lean loop {first_lean * 1e3:.1f} ms)")
    print(f"  simulate(), median of {args.repeat}:                  {compiled * 1e3:9.1f} ms "
          f"(loop alone {kernel * 1e3:.1f} ms)")
    print(f"  lean loop (lean_loop.py), median of {args.repeat}:    {lean_t * 1e3:9.1f} ms")
    print(f"  simulate() / lean loop:                          {ratio:9.2f}   "
          f"(target <= {TARGET_RATIO}: {'met' if ratio <= TARGET_RATIO else 'NOT met'})")
    agree = _agreement(res, lean)
    worst = max(agree.values())
    print(f"  lean loop vs simulate(): max relative difference {worst:.1e} "
          f"({', '.join(f'{k} {v:.1e}' for k, v in agree.items())})")
    if not worst <= AGREEMENT:
        print(f"error: the lean loop disagrees with simulate() (> {AGREEMENT:g} relative): "
              "it is not the same closed loop", file=sys.stderr)
        return 1

    T = min(args.reference_seconds, cfg.scenario.duration)
    t0 = time.perf_counter()
    if T >= cfg.scenario.duration:
        reference_simulate(cfg)
    else:
        _ref_prefix(cfg, T)
    ref = (time.perf_counter() - t0) * cfg.scenario.duration / T
    print(f"  reference Python/NumPy implementation:           {ref:9.2f} s"
          f"{'' if T >= cfg.scenario.duration else f' (scaled from {T:g} s)'}")
    print(f"  speed-up:                                        {ref / compiled:9.0f} x")

    n = args.batch
    rng = np.random.default_rng(0)
    l_index = rng.uniform(5.0, 15.0, n)
    v_c = rng.uniform(0.15, 0.35, n)
    tissue = TABLE_I.as_array() * rng.uniform(0.7, 1.3, (n, 5))
    t0 = time.perf_counter()
    df = sweep(l_index, v_c, tissue, workers=args.workers)
    batch = time.perf_counter() - t0
    print(f"batch of {n} scenarios (L_index x v_c x tissue), {args.workers} workers: "
          f"{batch:7.2f} s ({batch / n * 1e3:.1f} ms per run, {int(df['success'].sum())} ok)")
    return 0


def _ref_prefix(cfg, T):
    """Reference run over the first T seconds (the scenario shortened, motions kept)."""
    sc = cfg.scenario
    segs = tuple(s for s in sc.segments if s.t1 <= T) or sc.segments[:1]
    short = dataclasses.replace(sc, segments=segs, duration=max(T, segs[-1].t1))
    return reference_simulate(cfg.replace(scenario=short))


if __name__ == "__main__":
    raise SystemExit(main())
