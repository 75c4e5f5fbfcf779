"""Run the closed loop: :func:`simulate` (one run, a :class:`SimResult`) and
:func:`simulate_batch` / :func:`sweep` (many runs in parallel, summaries only).

The loop itself is :func:`momsafe_cli.sim.kernel.run_closed_loop` (numba, cached on disk).
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from momsafe_cli.errors import ParameterError, SimulationError
from momsafe_cli.sim.config import CASES, SimConfig
from momsafe_cli.sim.kernel import (
    N_S,
    N_SIG,
    OK,
    S_INDEX,
    SIGNAL_COLS,
    SIGNALS,
    SINGULAR,
    run_closed_loop,
)
from momsafe_cli.sim.result import SUMMARY_KEYS, SimResult, json_ready
from momsafe_cli.sim.scenario import with_approach_speed
from momsafe_cli.tissue.model import TissueParams


def _run_arrays(config: SimConfig, record: bool = True):
    n = config.n_steps
    stride = config.stride if record else n + 1
    rec = np.zeros((N_SIG, n // stride + 1))
    summ = np.full(N_S, np.nan)
    t0 = time.perf_counter()
    status, step = run_closed_loop(config.packed(), config.scenario.segment_array(), n,
                                   config.dt, stride, rec, summ)
    wall = time.perf_counter() - t0
    return int(status), int(step), rec, summ, wall


def _nan_none(v):
    return None if (v is None or (isinstance(v, float) and math.isnan(v))) else float(v)


def _summaries(config: SimConfig, summ: np.ndarray):
    def g(name):
        return _nan_none(float(summ[S_INDEX[name]]))

    summary = {
        "scenario": config.scenario.name,
        "strategy": config.strategy,
        "compensator": config.compensator,
        "L_index_Ns": list(config.l_index),
        "free_motion_rms_error_mm": g("free_rms_mm"),
        "free_motion_max_error_mm": g("free_max_mm"),
        "peak_contact_momentum_Ns": g("peak_L"),
        "peak_estimated_momentum_Ns": g("peak_Lhat_contact"),
        "adjust_engaged_s": g("adjust_t"),
        "peak_force_N": g("peak_F"),
        "final_force_N": g("final_F"),
        "final_position_mm": [g("final_x_mm"), g("final_y_mm")],
        "observer_rms_error_Ns": g("obs_rms"),
        "free_motion_peak_estimated_momentum_Ns": g("free_peak_Lhat"),
        "steady_contact_error_mm": g("steady_err_mm"),
    }
    assert tuple(summary) == SUMMARY_KEYS
    free_peak = g("free_peak_Lhat")
    diagnostics = {
        "first_contact_s": g("first_contact_t"),
        "safe_stop_s": g("safe_stop_t"),
        "observer_peak_error_Ns": g("obs_peak"),
        "peak_estimated_over_L_index": g("peak_ratio"),
        "peak_estimated_momentum_all_Ns": g("peak_Lhat"),
        "free_motion_false_alarm_fraction": (None if free_peak is None
                                             else free_peak / min(config.l_index)),
        "free_motion_peak_estimated_force_N": g("free_peak_Fhat"),
        "final_speed_m_s": g("final_speed"),
        "dt_s": config.dt,
        "steps": config.n_steps,
    }
    return summary, diagnostics


def _fail_message(config: SimConfig, step: int, status: int = 1) -> str:
    if status == SINGULAR:
        return (f"operational inertia singular at t = {step * config.dt:.4f} s (step {step}): "
                "J M^-1 J^T has no inverse even after eq. 27, which only lifts its (2,2) "
                "entry (a pose singular along x, e.g. the arm stretched horizontally)")
    return (f"simulation diverged at t = {step * config.dt:.4f} s (step {step}); "
            f"the state became non-finite or too fast; try a smaller --dt")


#: Step-halving tolerance on the peak contact momentum (MODEL.md §6) [-].
STEP_HALVING_TOLERANCE = 0.01


def step_halving(config: SimConfig, peak_contact_momentum: float) -> dict:
    """Numerical convergence (MODEL.md §6): rerun at dt/2 and compare the peak contact momentum.

    Parameters
    ----------
    config : SimConfig
        The run that gave ``peak_contact_momentum``.
    peak_contact_momentum : float
        Its peak |L_c| [N*s].

    Returns
    -------
    dict
        ``dt_s`` [s], ``peak_contact_momentum_half_dt_Ns`` [N*s], ``relative_change`` [-]
        (|peak(dt/2) − peak(dt)| / peak(dt); None without contact), ``tolerance`` [-].
    """
    half = _one_summary(config.replace(dt=config.dt / 2))
    other = half["peak_contact_momentum_Ns"]
    rel = None
    if peak_contact_momentum and other is not None:
        rel = abs(other - peak_contact_momentum) / peak_contact_momentum
    return {"dt_s": config.dt, "peak_contact_momentum_half_dt_Ns": other,
            "relative_change": rel, "tolerance": STEP_HALVING_TOLERANCE}


def simulate(config: SimConfig | None = None, *, raise_on_failure: bool = True,
             check_step: bool = False, **overrides) -> SimResult:
    """Run one closed-loop simulation.

    Parameters
    ----------
    config : SimConfig, optional
        The run (default: the paper scenario with the paper's settings).
    raise_on_failure : bool
        Raise :class:`SimulationError` (naming the time) if the state diverges; otherwise
        return a result with ``success = False``.
    check_step : bool
        Also run at dt/2 and record :func:`step_halving` in ``diagnostics["step_halving"]``
        (doubles the cost: the half-step run records no signals).
    **overrides
        Fields of :class:`SimConfig` to replace (e.g. ``strategy="none"``).

    Returns
    -------
    SimResult
    """
    config = config or SimConfig()
    if overrides:
        config = config.replace(**overrides)
    status, step, rec, summ, wall = _run_arrays(config, record=True)
    success = status == OK
    message = "ok" if success else _fail_message(config, step, status)
    if not success and raise_on_failure:
        raise SimulationError(message)
    if not success:
        rec = rec[:, : step // config.stride + 1]
    signals = {}
    units = {}
    for name, _w, unit, _d in SIGNALS:
        c, w = SIGNAL_COLS[name]
        # views, no copies: a 2-vector signal is the (n, 2) transpose of its two rows
        signals[name] = rec[c] if w == 1 else rec[c:c + w].T
        units[name] = unit
    summary, diagnostics = _summaries(config, summ)
    diagnostics["wall_time_s"] = wall
    if check_step and success:
        diagnostics["step_halving"] = step_halving(config, summary["peak_contact_momentum_Ns"])
    return SimResult(t=signals["t"], signals=signals, units=units, summary=summary,
                     diagnostics=diagnostics, config=json_ready(config.to_dict()),
                     success=success, message=message)


def _one_summary(config: SimConfig) -> dict:
    status, step, _rec, summ, _wall = _run_arrays(config, record=False)
    summary, diagnostics = _summaries(config, summ)
    out = dict(summary)
    out["diagnostics"] = diagnostics
    out["success"] = status == OK
    out["message"] = "ok" if status == OK else _fail_message(config, step, status)
    return out


def simulate_batch(configs, workers: int | None = None) -> list[dict]:
    """Run many configurations in parallel (threads; the compiled core releases the GIL).

    Parameters
    ----------
    configs : iterable of SimConfig
        The runs.
    workers : int, optional
        Threads (default: the number of CPUs).

    Returns
    -------
    list of dict
        Per run, the JSON summary plus ``"diagnostics"``, ``"success"`` and ``"message"``;
        a diverged run is reported (``success`` False), not raised.
    """
    configs = list(configs)
    if not configs:
        return []
    workers = workers or os.cpu_count() or 1
    first = _one_summary(configs[0])   # in this thread: loads (or compiles) the core once
    if workers == 1 or len(configs) == 1:
        return [first] + [_one_summary(c) for c in configs[1:]]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return [first] + list(pool.map(_one_summary, configs[1:]))


def case_config(case: str, base: SimConfig | None = None, **overrides) -> SimConfig:
    """The configuration of a named comparison case (``config.CASES``: ``adjust``, ``none``,
    ``no-compensator``, ``safe-stop``) on top of ``base`` (default: the paper's settings)."""
    try:
        strategy, compensator = CASES[case]
    except KeyError:
        raise ParameterError(f"unknown case {case!r}; valid: {', '.join(CASES)}") from None
    return (base or SimConfig()).replace(strategy=strategy, compensator=compensator, **overrides)


def sweep(l_index, v_c, tissue_params, base: SimConfig | None = None,
          workers: int | None = None):
    """Sweep momentum limit, contact velocity and tissue parameters (one run per row).

    Parameters
    ----------
    l_index : array_like, shape (n,) or (n, 2)
        L_index per run [N*s] (a scalar applies to both axes).
    v_c : array_like, shape (n,)
        Contact (M-III approach) velocity per run [m/s].
    tissue_params : array_like, shape (n, 5)
        (γ1, γ2, γ3, c2, c3) per run [N/mm^3, N/mm^4, N/mm^4, N*s/mm, N*s/mm].
    base : SimConfig, optional
        Everything else (default: the paper's settings on ``paper-clamp``).
    workers : int, optional
        Threads.

    Returns
    -------
    pandas.DataFrame
        One row per run: the inputs and the scalar figures of merit.
    """
    import pandas as pd  # heavy (~0.25 s) and needed only here: not at import of sim

    base = base or SimConfig()
    vc = np.asarray(v_c, dtype=float).ravel()
    n = vc.size
    li = np.asarray(l_index, dtype=float)
    if li.ndim == 0:
        li = np.full((n, 2), float(li))
    elif li.ndim == 1 and li.size == n:
        li = np.column_stack([li, li])
    elif li.shape != (n, 2):
        raise ParameterError(f"l_index must be a scalar, shape ({n},) or ({n}, 2), "
                             f"got shape {li.shape}")
    tp = np.asarray(tissue_params, dtype=float)
    if tp.shape == (5,):
        tp = np.broadcast_to(tp, (n, 5))
    if tp.shape != (n, 5):
        raise ParameterError(f"tissue_params must have shape (5,) or ({n}, 5), got {tp.shape}")
    sc0 = base.scenario
    configs = []
    for i in range(n):
        sc = with_approach_speed(sc0, float(vc[i]))
        configs.append(base.replace(scenario=sc, l_index=(float(li[i, 0]), float(li[i, 1])),
                                    tissue=TissueParams.from_array(tp[i]),
                                    tissue_source="sweep"))
    rows = simulate_batch(configs, workers=workers)
    flat = []
    for i, r in enumerate(rows):
        d = {"L_index_x_Ns": li[i, 0], "L_index_y_Ns": li[i, 1], "v_c_m_s": vc[i]}
        d.update({f"tissue_{k}": v for k, v in zip(("gamma1", "gamma2", "gamma3", "c2", "c3"),
                                                    tp[i])})
        for k, v in r.items():
            if k in ("L_index_Ns", "diagnostics"):
                continue
            if k == "final_position_mm":
                d["final_x_mm"], d["final_y_mm"] = v
            else:
                d[k] = v
        d.update({f"diag_{k}": v for k, v in r["diagnostics"].items()})
        flat.append(d)
    return pd.DataFrame(flat)
