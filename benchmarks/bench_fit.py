"""Time to fit one subject (3 trials, 6 s hold at 1 kHz): compiled model vs a plain Python loop.

The reference is a straightforward per-sample Python implementation of the same rate form
(docs/model.md §1: exact exponential update of each Maxwell branch with the mid-point stiffness,
unilateral contact, branch reset out of contact).  Both are first checked to give the same force
to 1e-9 N; then the library's global fit is timed with each model plugged in.

Run:  python benchmarks/bench_fit.py
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time
from unittest import mock

import numpy as np

from momsafe_cli.rawdata import load_subjects
from momsafe_cli.tissue import fit as fitmod
from momsafe_cli.tissue.model import DEFAULT_EXPONENTS, TABLE_I, rate_form_force
from momsafe_cli.tissue.synth import SynthConfig, write_synth


def python_rate_form(t, delta, params=TABLE_I, exponents=DEFAULT_EXPONENTS):
    """Per-sample pure-Python rate form [N] (reference implementation, no numpy in the loop)."""
    g1, g2, g3, c2, c3 = (float(v) for v in (params.as_array() if hasattr(params, "as_array")
                                            else params))
    n1, n2, n3 = exponents
    t = [float(v) for v in t]
    d = [float(v) for v in delta]
    out = [0.0] * len(t)
    d0 = max(d[0], 0.0)
    out[0] = g1 * d0 ** (n1 + 1.0) if d0 > 0.0 else 0.0
    f2 = f3 = 0.0
    for i in range(1, len(t)):
        d1 = d[i]
        if d1 <= 0.0:
            f2 = f3 = 0.0
            out[i] = 0.0
            continue
        a = max(d[i - 1], 0.0)
        dt = t[i] - t[i - 1]
        dm = 0.5 * (a + d1)
        rate = (d1 - a) / dt
        k2 = g2 * dm ** n2
        k3 = g3 * dm ** n3
        f2 = f2 - (c2 * rate - f2) * math.expm1(-k2 / c2 * dt)
        f3 = f3 - (c3 * rate - f3) * math.expm1(-k3 / c3 * dt)
        out[i] = max(g1 * d1 ** (n1 + 1.0) + f2 + f3, 0.0)
    return np.array(out)


def _time(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main():
    with tempfile.TemporaryDirectory() as tmp:
        write_synth(f"{tmp}/raw", 1, 0, SynthConfig(hold_s=(6.0, 6.0), rate_hz=1000.0))
        (subject,) = load_subjects(f"{tmp}/raw")
    n = sum(tr.fit_stop - tr.fit_start for tr in subject.trials)
    tr = subject.trials[0]
    a = rate_form_force(tr.t, tr.delta, TABLE_I)
    b = python_rate_form(tr.t, tr.delta, TABLE_I)
    err = float(np.max(np.abs(a - b)))
    assert err < 1e-9, err
    print(f"subject: 3 trials, {n} samples in the fit windows (6 s hold at 1 kHz)")
    print(f"compiled vs Python model: max |dF| = {err:.2e} N over {tr.t.size} samples")

    t_eval_c = _time(lambda: [rate_form_force(x.t, x.delta, TABLE_I) for x in subject.trials], 20)
    t_eval_p = _time(lambda: [python_rate_form(x.t, x.delta, TABLE_I) for x in subject.trials], 3)
    print(f"one model evaluation (3 trials): compiled {t_eval_c * 1e3:.2f} ms, "
          f"Python {t_eval_p * 1e3:.1f} ms ({t_eval_p / t_eval_c:.0f} x)")

    fit_subject = fitmod.fit_subject
    fit_subject(subject, per_trial=False)  # warm-up (JIT cache load)
    t_global = _time(lambda: fit_subject(subject, per_trial=False), 5)
    t_full = _time(lambda: fit_subject(subject), 3)
    with mock.patch.object(fitmod, "rate_form_force", python_rate_form):
        res = fit_subject(subject, per_trial=False)
        t_py = _time(lambda: fit_subject(subject, per_trial=False), 1)
    nfev = res.extras["optimizer"]["nfev"]
    print(f"global fit, compiled model : {t_global:8.3f} s per subject")
    print(f"global + 3 per-trial fits  : {t_full:8.3f} s per subject (target <= 1 s)")
    print(f"global fit, Python model   : {t_py:8.3f} s per subject "
          f"({nfev} residual evaluations + FD Jacobians)")
    print(f"speed-up                   : {t_py / t_global:8.1f} x")


if __name__ == "__main__":
    main()
