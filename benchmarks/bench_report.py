"""Benchmark of ``momsafe report`` (not a test).

Builds the report of an existing run directory (for the bundled study: ``python -m momsafe_cli
run -o /tmp/rep_run``, 6 subjects x 5 cases and a 200-run map, 28 pages) as a whole process,
the way a user runs it, and prints the median of ``--repeat`` builds against the target:

* first build: no page cache (every page drawn, in parallel worker processes);
* rebuild: the page cache of the previous build present (only the pages whose content changed
  are drawn: here the cover, which shows the date);
* with ``--source DIR``, the same for another checkout's package (e.g. an older commit
  exported with ``git archive``), interleaved with this one so that both see the same load.

The run directory is copied to a temporary folder first and never modified.  The machine's
load average is printed too: on a shared machine the wall times vary with it, the CPU times
(the process and its workers) much less, so the two checkouts are compared on both.

    python benchmarks/bench_report.py RUN_DIR [--repeat 3] [--target 3.0] [--source DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CACHE = Path(".momsafe") / "report-pages"


def _build(source: Path, run_dir: Path, out: Path, cold: bool) -> tuple[float, float]:
    """Wall and CPU seconds of one ``python -m momsafe_cli report`` process."""
    if cold:
        shutil.rmtree(run_dir / CACHE, ignore_errors=True)
    env = dict(os.environ, PYTHONPATH=str(source))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "momsafe_cli", "report", str(run_dir), "-o", str(out)],
                   cwd=source, env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--target", type=float, default=3.0, help="target wall time [s]")
    ap.add_argument("--source", type=Path, default=None,
                    help="another checkout to time the same way (its package root)")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / args.run_dir.name
        shutil.copytree(args.run_dir, run_dir, ignore=shutil.ignore_patterns(".momsafe"))
        out = Path(tmp) / "reports" / "bench.pdf"
        sources = [("this checkout", ROOT)]
        if args.source is not None:
            sources.append((f"{args.source}", args.source.resolve()))
        _build(ROOT, run_dir, out, cold=True)              # numba cache, OS file cache
        results = {}
        for _ in range(args.repeat):
            for name, src in sources:
                cases = [("first build (no page cache)", True)]
                if src == ROOT:
                    cases.append(("rebuild (page cache of the last build)", False))
                for label, cold in cases:
                    if not cold:
                        _build(src, run_dir, out, cold=True)     # the cache the rebuild reuses
                    results.setdefault((name, label), []).append(_build(src, run_dir, out, cold))
        import json

        pages = len(json.loads(out.with_suffix(".summary.json").read_text())["pages"])
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"momsafe report of {args.run_dir} ({pages} pages), whole process, median of "
          f"{args.repeat}; {cpus} CPUs, load average {load:.1f}; target {args.target:g} s")
    for (name, label), runs in results.items():
        wall = statistics.median(w for w, _ in runs)
        cpu = statistics.median(c for _, c in runs)
        verdict = "within target" if wall <= args.target else "over target"
        print(f"  {name:>14}  {label:40s} {wall:6.2f} s  (cpu {cpu:5.2f} s; "
              f"{wall / args.target:4.2f} x target, {verdict})")
        # The build is CPU-bound: no schedule of its work on these CPUs beats cpu / CPUs.
        print(f"  {'':>14}  {'':40s} floor  {cpu / cpus:5.2f} s  (its cpu spread over "
              f"{cpus} CPUs)")
    if args.source is not None:
        ours = statistics.median(w for w, _ in results[("this checkout",
                                                        "first build (no page cache)")])
        theirs = statistics.median(w for w, _ in results[(f"{args.source}",
                                                          "first build (no page cache)")])
        cpu_ours = statistics.median(c for _, c in results[("this checkout",
                                                            "first build (no page cache)")])
        cpu_theirs = statistics.median(c for _, c in results[(f"{args.source}",
                                                              "first build (no page cache)")])
        print(f"  first build, {args.source} / this checkout: {theirs / ours:.2f} x wall, "
              f"{cpu_theirs / cpu_ours:.2f} x cpu")


if __name__ == "__main__":
    main()
