"""Benchmark of the closed-loop simulation (not a test).

Prints: the paper scenario (20 s at dt = 0.1 ms) with the compiled core after warm-up (median
of several runs), the same scenario with the straightforward per-step Python/NumPy reference
implementation and the ratio, and a batch of 1,000 scenarios (L_index x v_c x tissue
parameters) on all CPUs.

    python benchmarks/bench_simulate.py [--reference-seconds S] [--batch N] [--workers W]

``--reference-seconds`` limits the reference run to the first S simulated seconds (its time is
then scaled to 20 s; default: the full 20 s).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference-seconds", type=float, default=20.0)
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--repeat", type=int, default=9)
    args = ap.parse_args(argv)

    from momsafe_cli.sim import SimConfig, simulate, sweep
    from momsafe_cli.sim.reference import reference_simulate
    from momsafe_cli.tissue.model import TABLE_I

    cfg = SimConfig()
    t0 = time.perf_counter()
    simulate(cfg)
    first = time.perf_counter() - t0
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        res = simulate(cfg)
        times.append(time.perf_counter() - t0)
    compiled = statistics.median(times)
    kernel = res.diagnostics["wall_time_s"]
    print(f"paper scenario (20 s, dt = {cfg.dt:g} s, {cfg.n_steps} steps)")
    print(f"  first call (load from the disk cache or compile): {first * 1e3:9.1f} ms")
    print(f"  compiled, simulate() median of {args.repeat}:        {compiled * 1e3:9.1f} ms "
          f"(loop alone {kernel * 1e3:.1f} ms)")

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
    import dataclasses

    from momsafe_cli.sim.reference import reference_simulate

    sc = cfg.scenario
    segs = tuple(s for s in sc.segments if s.t1 <= T) or sc.segments[:1]
    short = dataclasses.replace(sc, segments=segs, duration=max(T, segs[-1].t1))
    return reference_simulate(cfg.replace(scenario=short))


if __name__ == "__main__":
    raise SystemExit(main())
