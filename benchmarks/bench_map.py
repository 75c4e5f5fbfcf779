"""Benchmark of robustness maps (not a test).

Runs a map of full 20 s ``paper-clamp`` runs at the default step over tissue scale x velocity x
L_index (``--cells``, default 10,000: 25 x 20 x 20) for ``--strategy`` (default adjust, or
``all`` for adjust, bounded and none) on the local pool (``--workers``, default all cores) and
optionally on a local Dask cluster (``--dask``), with the shared pre-contact snapshot
(momsafe_cli/maps/snapshot.py) and without it (``--snapshot on|off|both``), and prints per run
the wall time, cells per second and the ratio to the lean bound: the lean single-core compiled
loop of the same closed loop (``lean_loop.py``) for the paper scenario, times the number of
cells, divided by the number of cores (target ratio <= 1.25; with the snapshot the aim is
45 s for 10,000 cells on 2 cores).  Each figure is printed with the load average of the
machine at its end (the machine may be shared), and the peak resident memory of this process
and of the largest worker (flat in the number of cells: no signals are recorded).  Tables with
and without the snapshot, and on the pool and on Dask, are compared byte for byte.

It also measures where the prefixes are best run: in the workers (what the map does: each
worker runs each group's prefix once, in parallel with the other's cells) against once in the
parent (the configurations of every cell built there to find the groups, every distinct prefix
run serially before the cells are sent out).

    python benchmarks/bench_map.py [--cells N] [--workers W] [--strategy S|all]
                                   [--snapshot on|off|both] [--dask] [--repeat R]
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
#: The snapshot's aim for 10,000 cells on 2 cores [s] (0.625 x the lean bound there).
SNAPSHOT_AIM_S = 45.0


def _grid(cells: int) -> tuple[int, int, int]:
    """Axis lengths (tissue scale, velocity, L_index) of about ``cells`` cells, 5:4:4."""
    base = (cells / 80) ** (1 / 3)
    return max(2, round(5 * base)), max(2, round(4 * base)), max(2, round(4 * base))


def _load() -> str:
    return f"load {os.getloadavg()[0]:.2f}"


def _rss_mb(who) -> float:
    return resource.getrusage(who).ru_maxrss / 1024


def _cpu_s() -> float:
    """CPU time of this process and of its ended workers [s] (on a shared machine a steadier
    yardstick than the wall time)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _prefix_placement(spec, strategy) -> None:
    """Time the two places the prefixes can be run: in the parent, serially, after building
    every cell's configuration; in the workers (at most every group once per worker)."""
    from momsafe_cli.maps import snapshot
    from momsafe_cli.maps.grid import cell_config
    from momsafe_cli.sim.kernel import prefix_holds

    t0 = time.perf_counter()
    configs = [cell_config(spec, strategy, c) for c in spec.cells()]
    t_configs = time.perf_counter() - t0
    keys = [snapshot.group_key(cfg) for cfg in configs]
    groups = dict(zip(keys, configs))
    t_keys = time.perf_counter() - t0 - t_configs
    t0 = time.perf_counter()
    states = {key: snapshot.run_prefix(cfg) for key, cfg in groups.items()}
    t_prefixes = time.perf_counter() - t0
    shared = sum(states[key] is not None and prefix_holds(states[key], cfg.packed())
                 for key, cfg in zip(keys, configs))
    own = {snapshot.group_key(cfg, own_l_index=True) for key, cfg in zip(keys, configs)
           if states[key] is not None and not prefix_holds(states[key], cfg.packed())}
    print(f"  {strategy}: {len(groups)} prefix groups, {shared} of {len(configs)} cells "
          f"resume from theirs, the other {len(configs) - shared} (an L_index decision in "
          f"the prefix) from the prefixes of {len(own)} groups of their L_index; one prefix "
          f"{t_prefixes / len(groups) * 1e3:.1f} ms ({_load()})")
    print(f"    prefixes in the parent: {t_configs + t_keys + t_prefixes:.2f} s serial before "
          f"any cell starts (configs of every cell {t_configs:.2f} s, group keys "
          f"{t_keys:.2f} s, {len(groups)} prefixes {t_prefixes:.2f} s); in the workers: at "
          f"most {t_prefixes:.2f} s of each worker's time, in parallel with the cells")


def _compile_in_another_process() -> None:
    """Compile the kernel into its on-disk cache without loading it here: a forked pool
    worker would inherit a kernel loaded in this process, while a Dask worker (a fresh
    interpreter) loads its own in its first task; each loads it, as in ``momsafe map``."""
    import subprocess
    import sys

    subprocess.run([sys.executable, "-c", "from momsafe_cli.sim import SimConfig, simulate; "
                    "from momsafe_cli.maps.snapshot import run_prefix; "
                    "simulate(SimConfig()); run_prefix(SimConfig())"], check=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=10_000)
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--strategy", default="adjust", help="a case, or 'all' (adjust, bounded, "
                                                        "none)")
    ap.add_argument("--snapshot", choices=("on", "off", "both"), default="both")
    ap.add_argument("--dask", action="store_true", help="also run on a local Dask cluster "
                                                        "(with the snapshot)")
    ap.add_argument("--repeat", type=int, default=1, help="run each kind this many times, "
                                                          "interleaved; compare the best")
    args = ap.parse_args(argv)

    from momsafe_cli.maps.axes import parse_axis
    from momsafe_cli.maps.grid import MapSpec
    from momsafe_cli.pipeline.executor import Executor
    from momsafe_cli.sim import SimConfig
    from momsafe_cli.stages.map_files import run_map

    strategies = ("adjust", "bounded", "none") if args.strategy == "all" else (args.strategy,)
    ns, nv, nl = _grid(args.cells)
    axes = (parse_axis(f"tissue_scale=0.5:20:{ns}:log"), parse_axis(f"velocity=0.05:0.5:{nv}"),
            parse_axis(f"l_index=5:20:{nl}"))
    cfg = SimConfig()
    _compile_in_another_process()
    run_lean(cfg)
    lean = statistics.median(_time(run_lean, cfg) for _ in range(7))
    lean_cpu = min(_time(run_lean, cfg, clock=time.thread_time) for _ in range(7))
    cores = os.cpu_count() or 1
    n_cells = ns * nv * nl
    bound = lean * n_cells / cores
    print(f"map of {n_cells:,} cells ({ns} tissue scales x {nv} velocities x {nl} L_index), "
          f"paper-clamp, 20 s at dt = {cfg.dt:g} s, {args.workers} workers on {cores} cores")
    print(f"  lean loop (one paper run, one core): {lean * 1e3:.1f} ms (CPU "
          f"{lean_cpu * 1e3:.1f} ms) -> lean bound {bound:.1f} s ({_load()})")
    snaps = {"on": (True,), "off": (False,), "both": (True, False)}[args.snapshot]
    for strategy in strategies:
        spec = MapSpec(axes=axes, strategies=(strategy,))
        runs = ([("local", s) for s in snaps] + ([("dask", True)] if args.dask else [])) \
            * args.repeat                  # interleaved: a load change hits every kind alike
        tables: dict = {}
        walls: dict = {}
        for kind, snap in runs:
            cpu0 = _cpu_s()
            with tempfile.TemporaryDirectory() as out:
                with Executor(kind, args.workers) as ex:
                    t0 = time.perf_counter()
                    res = run_map(spec, out, ex, snapshot=snap)
                    wall = time.perf_counter() - t0
                with open(os.path.join(out, "map.csv")) as fh:
                    tables.setdefault((kind, snap), set()).add(fh.read())
            cpu = _cpu_s() - cpu0      # the workers' once they have ended
            walls.setdefault((kind, snap), []).append(wall)
            ratio = wall / bound
            aim = (f"; aim {SNAPSHOT_AIM_S:.0f} s for 10,000 cells on 2 cores: "
                   f"{'met' if wall * 10_000 / n_cells <= SNAPSHOT_AIM_S else 'NOT met'}"
                   if snap and cores == 2 else "")
            print(f"  {strategy:<8} {kind:<5} {'snapshot' if snap else 'full runs'}: "
                  f"{wall:7.1f} s, {n_cells / wall:6.1f} cells/s, ratio to the lean bound "
                  f"{ratio:.2f} (target <= {TARGET_RATIO}: "
                  f"{'met' if ratio <= TARGET_RATIO else 'NOT met'}{aim}); safe "
                  f"{res.summary['safe_share'][strategy]:.0%}; {_load()}")
            print(f"    CPU {cpu:.1f} s in all ({cpu / n_cells * 1e3:.1f} ms a cell: "
                  f"{cpu / (n_cells * lean_cpu):.2f} x the lean loop's CPU; workers' start, "
                  f"cells, the files)")
        best = {key: min(w) for key, w in walls.items()}
        if True in snaps:        # after the maps: it loads the kernel into this process
            _prefix_placement(spec, strategy)
        if args.repeat > 1:
            for kind, snap in walls:
                print(f"    best of {args.repeat}, {kind} {'snapshot' if snap else 'full runs'}"
                      f": {best[kind, snap]:.1f} s, {n_cells / best[kind, snap]:.1f} cells/s, "
                      f"ratio to the lean bound {best[kind, snap] / bound:.2f}")
        print(f"    identical tables (every run): {len(set().union(*tables.values())) == 1}")
        if ("local", False) in best and ("local", True) in best:
            print(f"    snapshot / full runs time: "
                  f"{best['local', True] / best['local', False]:.2f}")
        if ("dask", True) in best:
            diff = best["dask", True] / best["local", True] - 1
            print(f"    Dask vs local pool: {diff:+.1%} (target within 10 %: "
                  f"{'met' if abs(diff) <= 0.10 else 'NOT met'})")
    print(f"  peak resident memory: this process {_rss_mb(resource.RUSAGE_SELF):.0f} MB, "
          f"largest worker {_rss_mb(resource.RUSAGE_CHILDREN):.0f} MB")
    return 0


def _time(fn, *args, clock=time.perf_counter) -> float:
    t0 = clock()
    fn(*args)
    return clock() - t0


if __name__ == "__main__":
    raise SystemExit(main())
