"""The test suite's wall time against one cold ``momsafe run`` of the default study (not a test).

    python benchmarks/bench_suite.py [-m "not slow"]

Runs the default study into a fresh output folder (cold: nothing to reuse) as a whole process,
then ``python -m pytest`` (the README's test command) as a whole process, then the cold run
again, and prints them and the ratio of the suite to the mean of the two cold runs (target: the
suite at most 4 times the cold run).  Run it on a quiet machine: the figures are wall times, and
a virtual machine's speed can drift by tens of percent within minutes (the two cold runs show
how much it did); the CPU times (user + system, the process and its children) are printed
beside them: the suite can use every CPU, one run mostly one.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TARGET = 4.0


def _timed(cmd) -> tuple[float, float]:
    """Wall and CPU seconds (user + system of the process and its children) of ``cmd``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _cold_run() -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as out:
        return _timed([sys.executable, "-m", "momsafe_cli", "run", "--out-dir", str(Path(out))])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-m", dest="marker", default=None, help="pytest -m expression")
    args = ap.parse_args(argv)
    before = _cold_run()
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"]
    if args.marker:
        cmd += ["-m", args.marker]
    suite = _timed(cmd)
    after = _cold_run()
    cold = (before[0] + after[0]) / 2
    tests = "python -m pytest" + (f" -m {args.marker!r}" if args.marker else "")
    for label, (wall, cpu) in (("cold momsafe run (default study), before", before),
                               (tests, suite),
                               ("cold momsafe run (default study), after", after)):
        print(f"{label:45s} {wall:7.1f} s  (cpu {cpu:6.1f} s)")
    ratio = suite[0] / cold
    print(f"suite / mean cold run: {ratio:.2f} (target <= {TARGET:g}: "
          f"{'met' if ratio <= TARGET else 'NOT met'}); in cpu: "
          f"{suite[1] / ((before[1] + after[1]) / 2):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
