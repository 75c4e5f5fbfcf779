"""The test suite's wall time against one cold ``momsafe run`` of the default study (not a test).

    python benchmarks/bench_suite.py [-m "not slow"]

Runs the default study into a fresh output folder (cold: nothing to reuse) as a whole process,
then ``python -m pytest`` (the README's test command) as a whole process, and prints both and
their ratio (target: the suite at most 4 times the cold run).  Run it on a quiet machine: both
figures are wall times.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TARGET = 4.0


def _wall(cmd) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-m", dest="marker", default=None, help="pytest -m expression")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as out:
        cold = _wall([sys.executable, "-m", "momsafe_cli", "run", "--out-dir", str(Path(out))])
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"]
    if args.marker:
        cmd += ["-m", args.marker]
    suite = _wall(cmd)
    ratio = suite / cold
    print(f"cold momsafe run (default study): {cold:7.1f} s")
    print(f"python -m pytest{' -m ' + repr(args.marker) if args.marker else ''}:"
          f" {suite:7.1f} s")
    print(f"suite / cold run: {ratio:.2f} (target <= {TARGET:g}: "
          f"{'met' if ratio <= TARGET else 'NOT met'})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
