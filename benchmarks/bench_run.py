"""Pipeline speed: the default study cold and warm, and a 1,000-point sweep on 1 and 2 workers.

    python benchmarks/bench_run.py

Targets (2-core machine): warm rerun <= 2 s; 1,000-point sweep <= 45 s with 2 workers;
near-linear speed-up from 1 to 2 workers.  The warm figure is a whole `momsafe run` process
(interpreter start and imports included), as a user sees it.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _cli(args, cwd):
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "momsafe_cli", *args], cwd=cwd,
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"momsafe {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}")
    return wall


def _sweep_only(root: Path) -> Path:
    """The shipped sweep example without the report and strategy cases: just 1,000 points."""
    text = (REPO / "pipelines" / "lindex_velocity_sweep.toml").read_text()
    text = text.replace('cases = ["adjust", "none"]', 'cases = ["adjust"]')
    text = text.replace('[report]\n', '[report]\nenabled = false\n')
    path = root / "pipelines" / "sweep_bench.toml"
    path.write_text(text)
    return path


def main():
    from momsafe_cli.pipeline import runner
    from momsafe_cli.pipeline.executor import Executor
    from momsafe_cli.pipeline.spec import load_spec

    tmp = Path(tempfile.mkdtemp(prefix="momsafe-bench-"))
    try:
        shutil.copytree(REPO / "data" / "raw", tmp / "data" / "raw")
        shutil.copytree(REPO / "pipelines", tmp / "pipelines")
        (tmp / "reports").mkdir()
        default = ["run", "pipelines/upper_arm_validation.toml", "-o", "out/default"]
        cold1 = _cli(default + ["--workers", "1"], tmp)
        warm = min(_cli(default, tmp) for _ in range(3))
        cold2 = _cli(default + ["--workers", "2", "--force"], tmp)
        print(f"default pipeline (6 subjects, 4 cases, report): cold {cold1:.2f} s on 1 worker, "
              f"{cold2:.2f} s on 2 workers (--force); warm rerun {warm:.2f} s "
              f"(target <= 2 s)")

        spec = load_spec(_sweep_only(tmp))
        n = len(spec.sweep_points())
        times = {}
        for workers in (1, 2):
            out = tmp / "out" / f"sweep{workers}"
            with Executor("local", workers) as ex:
                report = runner.run(spec, out, ex)
            assert not report.failures, [it.message for it in report.failures]
            times[workers] = report.stage_seconds["sweep"]
        print(f"sweep of {n} simulations: {times[1]:.2f} s on 1 worker, {times[2]:.2f} s on "
              f"2 workers (target <= 45 s); speed-up {times[1] / times[2]:.2f}x "
              f"({times[1] / times[2] / 2:.0%} of linear)")
        same = ((tmp / "out/sweep1/sweep/summary.csv").read_text()
                == (tmp / "out/sweep2/sweep/summary.csv").read_text())
        print(f"sweep results identical on 1 and 2 workers: {same}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
