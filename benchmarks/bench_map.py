"""Benchmark of robustness maps (not a test).

Runs a map of full 20 s ``paper-clamp`` runs at the default step over tissue scale x velocity x
L_index (``--cells``, default 10,000: 25 x 20 x 20) for ``--strategy`` (default adjust) on the
local pool (``--workers``, default all cores) and optionally on a local Dask cluster
(``--dask``), and prints cells per second and the ratio to the lean bound: the lean
single-core compiled loop of the same closed loop (``lean_loop.py``) for the paper scenario,
times the number of cells, divided by the number of cores (target ratio <= 1.25).  Also prints
the peak resident memory of this process (flat in the number of cells: no signals are
recorded).

    python benchmarks/bench_map.py [--cells N] [--workers W] [--strategy S] [--dask]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time

from lean_loop import run_lean  # beside this script

#: Target: the map at most this many times the lean bound.
TARGET_RATIO = 1.25


def _grid(cells: int) -> tuple[int, int, int]:
    """Axis lengths (tissue scale, velocity, L_index) of about ``cells`` cells, 5:4:4."""
    base = (cells / 80) ** (1 / 3)
    return max(2, round(5 * base)), max(2, round(4 * base)), max(2, round(4 * base))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=10_000)
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--strategy", default="adjust")
    ap.add_argument("--dask", action="store_true", help="also run on a local Dask cluster")
    args = ap.parse_args(argv)

    from momsafe_cli.maps.axes import parse_axis
    from momsafe_cli.maps.grid import MapSpec
    from momsafe_cli.pipeline.executor import Executor
    from momsafe_cli.sim import SimConfig, simulate
    from momsafe_cli.stages.map_files import run_map

    ns, nv, nl = _grid(args.cells)
    spec = MapSpec(axes=(parse_axis(f"tissue_scale=0.5:20:{ns}:log"),
                         parse_axis(f"velocity=0.05:0.5:{nv}"),
                         parse_axis(f"l_index=5:20:{nl}")), strategies=(args.strategy,))
    cfg = SimConfig()
    simulate(cfg)
    run_lean(cfg)
    lean = statistics.median(_time(run_lean, cfg) for _ in range(7))
    cores = os.cpu_count() or 1
    bound = lean * spec.n_cells / cores
    print(f"map of {spec.n_cells:,} cells ({ns} tissue scales x {nv} velocities x {nl} L_index), "
          f"strategy {args.strategy}, paper-clamp, 20 s at dt = {cfg.dt:g} s")
    print(f"  lean loop (one paper run, one core): {lean * 1e3:.1f} ms -> lean bound "
          f"{bound:.1f} s on {cores} cores")
    results = {}
    kinds = [("local", args.workers)] + ([("dask", args.workers)] if args.dask else [])
    for kind, workers in kinds:
        with tempfile.TemporaryDirectory() as out, Executor(kind, workers) as ex:
            t0 = time.perf_counter()
            res = run_map(spec, out, ex)
            wall = time.perf_counter() - t0
            results[kind] = (open(os.path.join(out, "map.csv")).read(), wall)
        ratio = wall / bound
        print(f"  {kind:<5} pool, {workers} workers: {wall:7.1f} s, "
              f"{spec.n_cells / wall:7.1f} cells/s, ratio to the lean bound {ratio:.2f} "
              f"(target <= {TARGET_RATIO}: {'met' if ratio <= TARGET_RATIO else 'NOT met'}); "
              f"safe {res.summary['safe_share']}")
    if "dask" in results:
        same = results["dask"][0] == results["local"][0]
        print(f"  Dask / local time: {results['dask'][1] / results['local'][1]:.2f}; "
              f"identical tables: {same}")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"  peak resident memory of this process: {rss:.0f} MB")
    return 0


def _time(fn, *args) -> float:
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


if __name__ == "__main__":
    raise SystemExit(main())
