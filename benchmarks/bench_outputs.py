"""What the fault handling costs: HDF5 outputs built in memory, one BLAS thread per process.

    python benchmarks/bench_outputs.py

1. A simulation's run file (``SimResult.save_h5``, through ``atomic_path``, which builds an
   HDF5 target in memory and writes its bytes at once) against the same h5py writes straight
   to a temporary file (what ``atomic_path`` did before: HDF5 crashes the process when such a
   write finds the disk full).
2. The fit of every bundled subject (``momsafe fit data/raw``) with momsafe's one BLAS thread
   against the library default (one per core), in fresh processes; momsafe's CLI pins the
   thread count, so the default is measured by calling the fit stage without the CLI.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _run_file_writes(repeat: int = 15) -> None:
    import h5py

    from momsafe_cli.sim import case_config, get_scenario
    from momsafe_cli.sim import simulate as run_closed_loop
    from momsafe_cli.sim.config import SimConfig
    from momsafe_cli.sim.kernel import SIGNALS
    from momsafe_cli.tissue.model import TABLE_I

    base = SimConfig(scenario=get_scenario("paper-clamp"), tissue=TABLE_I, l_index=(10.0, 10.0))
    res = run_closed_loop(case_config("adjust", base))
    desc = {name: d for name, _w, _u, d in SIGNALS}

    def direct(path):  # the writes of save_h5, onto a file on disk
        with h5py.File(path, "w") as f:
            f.create_dataset("t", data=res.t)
            grp = f.create_group("signals")
            for name, arr in res.signals.items():
                ds = grp.create_dataset(name, data=arr, compression="gzip",
                                        compression_opts=4, shuffle=True)
                ds.attrs["unit"] = res.units[name]
                ds.attrs["description"] = desc.get(name, "")

    with tempfile.TemporaryDirectory() as tmp:
        staged, plain = [], []
        for i in range(repeat):
            t0 = time.perf_counter()
            res.save_h5(Path(tmp) / f"staged{i}.h5")
            staged.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            direct(Path(tmp) / f"direct{i}.h5")
            plain.append(time.perf_counter() - t0)
        size = (Path(tmp) / "staged0.h5").stat().st_size
    s, p = statistics.median(staged), statistics.median(plain)
    print(f"run file ({size / 1e6:.2f} MB), median of {repeat}: built in memory {s * 1e3:.1f} ms, "
          f"written to disk directly {p * 1e3:.1f} ms, ratio {s / p:.2f}")


_FIT = """
import sys, time
from momsafe_cli.stages.fit import fit
t0 = time.perf_counter()
fit(sys.argv[1], sys.argv[2])
print(time.perf_counter() - t0)
"""


def _fit_threads(repeat: int = 3) -> None:
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env["PYTHONPATH"] = str(REPO)
    times = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, extra in (("1 thread (momsafe)", {"OPENBLAS_NUM_THREADS": "1"}),
                             (f"library default ({os.cpu_count()} cores)", {})):
            runs = []
            for _ in range(repeat):
                out = subprocess.run([sys.executable, "-c", _FIT, str(REPO / "data" / "raw"),
                                      tmp], env={**env, **extra}, capture_output=True,
                                     text=True, check=True)
                runs.append(float(out.stdout.split()[-1]))
            times[label] = statistics.median(runs)
    (one, t1), (default, td) = times.items()
    print(f"fit of every bundled subject, median of {repeat}: {one} {t1:.2f} s, {default} "
          f"{td:.2f} s, ratio {t1 / td:.2f}")


if __name__ == "__main__":
    _run_file_writes()
    _fit_threads()
