"""Run the closed loop: :func:`simulate` (one run, a :class:`SimResult`) and
:func:`simulate_batch` / :func:`sweep` (many runs in parallel, summaries only).

The loop itself is :func:`momsafe_cli.sim.kernel.run_closed_loop` (numba, cached on disk).
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from momsafe_cli.criteria import get_region
from momsafe_cli.errors import ParameterError, SimulationError, quote
from momsafe_cli.jsonsafe import finite_or_none
from momsafe_cli.sim import slots
from momsafe_cli.sim.chain_kernel import run_chain_arrays, run_chain_steps
from momsafe_cli.sim.chain_run import dims_of, robot_chain
from momsafe_cli.sim.config import CASES, MAX_RECORDED_SAMPLES, SimConfig
from momsafe_cli.sim.contact_end import MAX_CLASSIFY_RECORD_DT, contact_end
from momsafe_cli.sim.kernel import (
    DIVERGE_REASONS,
    N_S,
    N_SIG,
    OK,
    S_INDEX,
    SIGNAL_COLS,
    SIGNALS,
    X_INDEX,
    X_STEP,
    run_closed_loop,
    run_steps,
)
from momsafe_cli.sim.result import SUMMARY_KEYS, SimResult, json_ready
from momsafe_cli.sim.scenario import with_approach_speed
from momsafe_cli.tissue.model import TissueParams

#: What a fresh install's first run says before the compiled core is built (measured: 26 s
#: wall, 15 s CPU, on a shared two-core machine; ``momsafe_cli.sim.kernel``, cached on disk).
COMPILE_NOTICE = ("momsafe: compiling the simulation core for its first use (about 30 s, "
                  "once: it is cached on disk for every later run)")
#: The same for the loop over a URDF chain (``momsafe_cli.sim.chain_kernel``; measured: about
#: 50 s on a shared two-core machine).
CHAIN_COMPILE_NOTICE = ("momsafe: compiling the simulation core for URDF arms for its first "
                        "use (about 50 s, once: it is cached on disk for every later run)")
_compile_checked = threading.Event()
_chain_compile_checked = threading.Event()


def announce_compile(chain: bool = False) -> None:
    """Say on stderr, once per process, that the compiled core (``chain``: the loop over a
    URDF chain) is about to be built, when its on-disk cache holds nothing this process can
    load (a fresh install, or a changed model source: ``kernel._stamp_with_dependencies``).
    Silent with ``-q`` (momsafe's loggers above WARNING) and when the cache cannot be
    inspected (another numba layout)."""
    checked = _chain_compile_checked if chain else _compile_checked
    if checked.is_set():
        return
    checked.set()
    if logging.getLogger("momsafe_cli").getEffectiveLevel() > logging.WARNING:
        return
    dispatchers: tuple[Any, ...] = (run_chain_steps,) if chain else (run_closed_loop,
                                                                     run_steps)
    try:
        cold = any(not d.signatures and not d._cache._cache_file._load_index()
                   for d in dispatchers)
    except Exception:  # noqa: BLE001 - numba internals: never fail a run over a notice
        return
    if cold:
        print(CHAIN_COMPILE_NOTICE if chain else COMPILE_NOTICE, file=sys.stderr, flush=True)


def classify_stride(config: SimConfig) -> int:
    """The recording stride the contact's end is classified from (docs/model.md §5.6): the
    run's own, or its largest divisor that records at most every
    :data:`~momsafe_cli.sim.contact_end.MAX_CLASSIFY_RECORD_DT` (the signals a run returns are
    every ``config.stride``-th of these); the run's own where the finer record would exceed
    :data:`~momsafe_cli.sim.config.MAX_RECORDED_SAMPLES` (the end then comes out
    ``unresolved`` if that is too sparse)."""
    own = config.stride
    limit = max(1, int(MAX_CLASSIFY_RECORD_DT / config.dt * (1.0 + 1e-9)))
    fine = max(d for d in range(1, min(own, limit) + 1) if own % d == 0)
    return fine if config.n_steps // fine + 1 <= MAX_RECORDED_SAMPLES else own


def _run_arrays(config: SimConfig, stride: int, state: np.ndarray | None = None):
    if config.robot is not None:   # the loop over the robot's URDF chain
        if state is not None:
            raise ParameterError("a run over a URDF chain cannot resume from a snapshot")
        announce_compile(chain=True)
        return run_chain_arrays(config, stride)
    announce_compile()
    n = config.n_steps
    rec = np.zeros((N_SIG, n // stride + 1))
    summ = np.full(N_S, np.nan)
    encoder_noise, torque_noise = config.nonideal.noise(n)
    t0 = time.perf_counter()
    if state is None:
        status, step = run_closed_loop(config.packed(), config.scenario.segment_array(), n,
                                       config.dt, stride, rec, summ, encoder_noise,
                                       torque_noise)
    else:  # resumed from a snapshot: the kernel reads it, never writes it (no pause)
        # the record cursor of a snapshot taken without recording: the next multiple of the
        # stride (the cursor changes what is recorded, never the run)
        state = state.copy()
        first = -(-int(state[X_STEP]) // stride) * stride
        state[X_INDEX["next_rec"]] = first
        state[X_INDEX["row"]] = first // stride - 1
        status, step = run_steps(config.packed(), config.scenario.segment_array(), n,
                                 config.dt, stride, rec, summ, encoder_noise, torque_noise,
                                 n + 1, state)
        # the unrecorded samples before it: taken before the first environment force, so
        # the force is 0 there (the contact's end over a short run reads them)
        rec[SIGNAL_COLS["t"][0], :first // stride] = np.arange(first // stride) * stride * config.dt
    wall = time.perf_counter() - t0
    if status != OK:
        rec = rec[:, : (int(step) - 1) // stride + 1]   # the samples recorded before
    return int(status), int(step), rec, summ, wall


def _layout(config: SimConfig) -> tuple[dict, dict, tuple]:
    """The run's record rows (signal -> (first row, width)), summary indices (name -> index)
    and task axis labels: the 2R kernel's, or the chain loop's at the robot's dimensions."""
    if config.robot is None:
        return SIGNAL_COLS, S_INDEX, ("x", "y")
    dims = dims_of(robot_chain(str(config.robot)), config)
    names = slots.names(slots.CHAIN_SUMMARY_SLOTS, dims)
    return (slots.columns(slots.SIGNAL_SLOTS, dims), {n: i for i, n in enumerate(names)},
            dims.labels(slots.TASK))


def _contact_end(rec: np.ndarray, cols: dict = SIGNAL_COLS) -> dict:
    """:func:`~momsafe_cli.sim.contact_end.contact_end` of a record (a resumed run does not
    record the samples before its snapshot, at the first contact: its last second it does)."""
    c, w = cols["F_contact"]
    return contact_end(rec[cols["t"][0]], np.sqrt((rec[c:c + w] ** 2).sum(axis=0)))


#: Final contact force below which the human is no longer clamped [N] (docs/model.md §5.6).
ESCAPE_FORCE = 0.5
#: Largest final penetration, as a fraction of the clamp's commanded compression, of an arm at
#: rest under ESCAPE_FORCE that has withdrawn: backed at least half-way out, it releases the
#: human rather than holds them (docs/model.md §5.6) [-].
ESCAPE_DEPTH_FRACTION = 0.5
#: Final end-effector speed [m/s] and joint speed [rad/s] below which the arm is at rest.
REST_SPEED = 0.005
REST_JOINT_SPEED = 0.05
#: Outcomes of a run (docs/model.md §5.6; ``pinned``: at rest under ESCAPE_FORCE but still in
#: contact and not withdrawn, as in a tissue that relaxed under the arm; ``moving``: under
#: ESCAPE_FORCE, but the arm has not come to rest within the run: lengthen it).
OUTCOMES = ("escaped", "pinned", "clamped", "chattering", "diverged", "moving")


def outcome(status: int, final_force: float | None, final_speed: float | None,
            final_joint_speed: float | None, depth_fraction: float | None = None,
            contact_end: str | None = None) -> str:
    """The outcome of a run (docs/model.md §5.6).

    Parameters
    ----------
    status : int
        The kernel's status (``OK`` or why it stopped).
    final_force : float or None
        Final contact force [N] (exactly 0 once the contact has ended: the arm left the
        environment, or a recovering tissue came off it).
    final_speed : float or None
        Final end-effector speed [m/s].
    final_joint_speed : float or None
        Final largest joint speed [rad/s].
    depth_fraction : float or None
        Final penetration past the undeformed surface over the commanded compression [-]
        (:func:`depth_fraction`; None where it is not known, as for a limb contact: then any
        force left means the contact goes on).
    contact_end : str or None
        How the contact ended over the last second
        (:func:`~momsafe_cli.sim.contact_end.contact_end`): ``chattering`` makes the outcome
        ``chattering`` (the contact breaks and re-makes to the end: neither a clamp at a
        force nor a release).

    Returns
    -------
    str
        One of :data:`OUTCOMES`.
    """
    if status != OK:
        return "diverged"
    if contact_end == "chattering":
        return "chattering"
    if final_force is not None and final_force >= ESCAPE_FORCE:
        return "clamped"
    if not (final_speed is not None and final_speed < REST_SPEED
            and final_joint_speed is not None and final_joint_speed < REST_JOINT_SPEED):
        return "moving"
    if not final_force or (depth_fraction is not None
                           and depth_fraction <= ESCAPE_DEPTH_FRACTION):
        return "escaped"
    return "pinned"


def final_depth_mm(config: SimConfig, final_position_mm) -> float | None:
    """Final penetration of the end effector past the undeformed plane [mm], from the run's
    final position: (x − s)·u (docs/model.md §5.1).  None where the final position does not
    give it: a limb contact (on either link) or a free human (whose surface moved)."""
    sc = config.scenario
    if sc.geometry != "plane" or sc.human != "clamped" or None in final_position_mm:
        return None
    return _plane_depth_mm(sc, [v / 1000.0 for v in final_position_mm])


def commanded_depth_mm(config: SimConfig) -> float | None:
    """The clamp's commanded compression [mm]: the penetration of the path's last point past
    the plane (32.4 mm in ``paper-clamp``); None as for :func:`final_depth_mm`."""
    sc = config.scenario
    if sc.geometry != "plane" or sc.human != "clamped" or not sc.segments:
        return None
    return _plane_depth_mm(sc, sc.segments[-1].end)


def _plane_depth_mm(sc, point_m) -> float:
    return 1000.0 * ((point_m[0] - sc.surface_x) * sc.normal[0]
                     + (point_m[1] - sc.surface_y) * sc.normal[1])


def depth_fraction(depth_mm: float | None, commanded_mm: float | None) -> float | None:
    """Final penetration over the commanded compression [-] (None if either is unknown or the
    path commands none)."""
    if depth_mm is None or commanded_mm is None or commanded_mm <= 0.0:
        return None
    return depth_mm / commanded_mm


def _outcome_reason(result: str, reason, final_force, depth, commanded) -> str:
    """Why a run diverged (``reason``, the kernel's code), or where a pinned arm rests;
    empty for the other outcomes."""
    if result == "diverged":
        return DIVERGE_REASONS.get(int(reason or 0), "")
    if result == "pinned":
        where = ("in contact" if depth is None or commanded is None else
                 f"{depth:.3g} mm inside (of {commanded:.3g} mm commanded)")
        return (f"at rest {where} with a final force of {final_force:.3g} N: the force "
                "relaxed, the arm did not withdraw")
    return ""


def force_limit(config: SimConfig) -> float:
    """Peak contact force allowed [N]: the body region's F_max, twice that for the transient
    contact of a free human (ISO/TS 15066; a clamp is quasi-static)."""
    f_max = get_region(config.region).f_max
    return 2.0 * f_max if config.scenario.human == "free" else f_max


def _summaries(config: SimConfig, summ: np.ndarray, status: int, end: dict,
               index: dict = S_INDEX, axes: tuple = ("x", "y")):
    def g(name):
        return finite_or_none(summ[index[name]])

    li = config.l_index
    peak_axes = [g(f"peak_Lc_{a}") for a in axes]
    peak = g("peak_L")
    f_lim = force_limit(config)
    final_position = [g(f"final_{a}_mm") for a in axes]
    depth = final_depth_mm(config, final_position)
    commanded = commanded_depth_mm(config)
    result = outcome(status, g("final_F"), g("final_speed"), g("final_joint_speed"),
                     depth_fraction(depth, commanded), end["contact_end"])
    engaged = {"adjust": g("adjust_t"), "safe-stop": g("safe_stop_t"),
               "bounded": g("bounded_t")}.get(config.strategy)
    summary = {
        "scenario": config.scenario.name,
        "strategy": config.strategy,
        "compensator": config.compensator,
        "L_index_Ns": list(li),
        "free_motion_rms_error_mm": g("free_rms_mm"),
        "free_motion_max_error_mm": g("free_max_mm"),
        "peak_contact_momentum_Ns": peak,
        "peak_estimated_momentum_Ns": g("peak_Lhat_contact"),
        "adjust_engaged_s": g("adjust_t"),
        "peak_force_N": g("peak_F"),
        # the mean over the last second (docs/model.md §6); the last step's force is
        # diagnostics.end_force_N
        "final_force_N": finite_or_none(end["final_force_N"]),
        "final_force_range_N": [finite_or_none(v) for v in end["final_force_range_N"]],
        "contact_end": end["contact_end"],
        "contact_share": finite_or_none(end["contact_share"]),
        "chatter_frequency_Hz": finite_or_none(end["chatter_frequency_Hz"]),
        "oscillation_frequency_Hz": finite_or_none(end["oscillation_frequency_Hz"]),
        "final_position_mm": final_position,
        "observer_rms_error_Ns": g("obs_rms"),
        "free_motion_peak_estimated_momentum_Ns": g("free_peak_Lhat"),
        "steady_contact_error_mm": g("steady_err_mm"),
        "outcome": result,
        "outcome_reason": _outcome_reason(result, g("diverge_reason"), g("final_F"), depth,
                                          commanded),
        "end_s": g("end_t"),
        "first_contact_s": g("first_contact_t"),
        "engaged_s": engaged,
        "peak_contact_momentum_per_axis_Ns": peak_axes,
        "criterion_met": bool(peak is not None and result != "diverged"
                              and peak_axes[0] <= li[0] and peak_axes[1] <= li[1]
                              and peak <= min(li)),
        "force_limit_N": f_lim,
        "force_criterion_met": bool(result != "diverged" and (g("peak_F") or 0.0) <= f_lim),
        "max_retreat_mm": g("max_retreat_mm"),
        "environment": config.scenario.environment,
        "tissue_scale": config.tissue_scale,
        "body_region": config.region,
        "dt_s": config.dt,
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
        "final_joint_speed_rad_s": g("final_joint_speed"),
        "final_depth_mm": depth,
        "commanded_depth_mm": commanded,
        "peak_external_momentum_Ns": g("peak_L_ext"),
        "human_final_velocity_m_s": g("human_velocity"),
        "observer": config.observer_name,
        # the first contact the contact monitor detected (docs/model.md §9.1; null for the
        # paper's observer with the paper's strategies, which run no monitor)
        "contact_detected_s": g("detect_t"),
        "bounded_triggered_s": g("bounded_t"),
        "peak_momentum_bound_Ns": g("peak_bound"),
        "dt_s": config.dt,
        "steps": config.n_steps,
        "end_force_N": g("final_F"),
        "contact_end_window_s": end["window_s"],
        "contact_end_record_dt_s": end["record_dt_s"],
        "step_rule": config.step_rule(),
    }
    if config.robot is not None:   # the figures only a chain gives
        summary["robot"] = str(config.robot)
        summary["effective_mass_kg"] = g("effective_mass_kg")
    return summary, diagnostics


#: A figure is converged when halving the step changes it by less than this [-]
#: (docs/model.md §6).
STEP_HALVING_TOLERANCE = 0.02
#: The figures step halving compares, and the scale a change is relative to below which it is
#: absolute [their unit]: a final force under the escape force is compared against it (a
#: released contact's 0 against 1e-3 N is no 100 % change).
HALVING_FIGURES = {"peak_contact_momentum_Ns": 0.0, "peak_force_N": 0.0,
                   "final_force_N": ESCAPE_FORCE}


def relative_change(value, half, floor: float = 0.0) -> float | None:
    """|half − value| / max(|value|, floor) [-]: 0 when both are 0, None when either is
    unknown or the scale is 0 with a change."""
    if value is None or half is None:
        return None
    scale = max(abs(value), floor)
    if scale == 0.0:
        return 0.0 if half == value else None
    return abs(half - value) / scale


def step_halving(config: SimConfig, summary: dict) -> dict:
    """Numerical convergence (docs/model.md §6): rerun at dt/2 and compare the figures of
    :data:`HALVING_FIGURES`.

    Parameters
    ----------
    config : SimConfig
        The run that gave ``summary``.
    summary : dict
        Its summary (``peak_contact_momentum_Ns`` [N*s], ``peak_force_N``,
        ``final_force_N`` [N], ``outcome``).

    Returns
    -------
    dict
        ``dt_s`` [s]; ``figures``: per figure its value, the value at dt/2, the relative
        change (:func:`relative_change`) and ``converged`` (a change < ``tolerance``);
        ``converged`` overall (every figure converged and the same outcome at dt/2);
        ``peak_contact_momentum_half_dt_Ns`` and ``relative_change`` (the peak momentum's,
        as before), ``tolerance`` [-], ``half_dt_outcome``, ``half_dt_end_s``.
    """
    half = summary_of(config.replace(dt=config.dt / 2))
    figures = {}
    for name, floor in HALVING_FIGURES.items():
        rel = relative_change(summary[name], half[name], floor)
        figures[name] = {"value": summary[name], "half_dt": half[name], "relative_change": rel,
                         "converged": rel is not None and rel < STEP_HALVING_TOLERANCE}
    if summary["peak_contact_momentum_Ns"] is None and half["peak_contact_momentum_Ns"] is None:
        for fig in figures.values():   # no contact at either step: nothing to converge
            fig["converged"] = fig["value"] == fig["half_dt"]
    same_outcome = half["outcome"] == summary["outcome"]
    return {"dt_s": config.dt, "figures": figures,
            "converged": same_outcome and all(f["converged"] for f in figures.values()),
            "same_outcome": same_outcome,
            "peak_contact_momentum_half_dt_Ns": half["peak_contact_momentum_Ns"],
            "relative_change": figures["peak_contact_momentum_Ns"]["relative_change"],
            "tolerance": STEP_HALVING_TOLERANCE,
            "half_dt_outcome": half["outcome"], "half_dt_end_s": half["end_s"]}


def flagged(text: str, halving: dict | None, figure: str) -> str:
    """``text`` (a figure as printed) as the docs' tables print it (docs/model.md §6): as is
    when step halving left ``figure`` within the tolerance, else marked with the change, e.g.
    ``"142.7 (unconverged: 22.5 % at dt/2)"``; as is without a check."""
    if halving is None or halving["figures"][figure]["converged"]:
        return text
    rel = halving["figures"][figure]["relative_change"]
    change = "no value" if rel is None else f"{100.0 * rel:.3g} %"
    return f"{text} (unconverged: {change} at dt/2)"


def contact_end_text(summary: dict) -> str:
    """How the contact ended, in words: ``settled``, ``released``, ``chattering 44 Hz, 64 %
    in contact``, ``unsettled, 57 Hz`` (docs/model.md §5.6)."""
    end = summary["contact_end"]
    if end == "chattering":
        hz = summary["chatter_frequency_Hz"]
        return (f"chattering {'' if hz is None else f'{hz:.0f} Hz, '}"
                f"{100.0 * summary['contact_share']:.0f} % in contact")
    if end == "unsettled" and summary["oscillation_frequency_Hz"] is not None:
        return f"unsettled, {summary['oscillation_frequency_Hz']:.0f} Hz"
    return end


def _divergence_message(summary: dict, halving: dict | None) -> str:
    """Why and when a run diverged; whether the step is to blame only if it was checked."""
    msg = f"diverged at t = {summary['end_s']:.4f} s: {summary['outcome_reason']}"
    if halving is None:
        return msg
    if halving["half_dt_outcome"] == "diverged":
        return (msg + f"; at dt/2 it diverges too (t = {halving['half_dt_end_s']:.4f} s): not "
                "a step-size problem")
    return msg + "; at dt/2 it does not diverge: the step matters, try a smaller --dt"


def simulate(config: SimConfig | None = None, *, raise_on_failure: bool = False,
             check_step: bool = False, **overrides) -> SimResult:
    """Run one closed-loop simulation.

    A run that diverges is a result like any other (``summary["outcome"] == "diverged"``, its
    signals up to that time, ``success`` False): divergence is an outcome, not a crash.

    Parameters
    ----------
    config : SimConfig, optional
        The run (default: the paper scenario with the paper's settings).
    raise_on_failure : bool
        Raise :class:`SimulationError` (naming the time and the reason) if the run diverges.
    check_step : bool
        Also run at dt/2 and record :func:`step_halving` in ``diagnostics["step_halving"]``
        (doubles the cost: the half-step run records no signals); for a diverged run it tells
        whether the step is to blame.
    **overrides
        Fields of :class:`SimConfig` to replace (e.g. ``strategy="none"``).

    Returns
    -------
    SimResult
    """
    config = config or SimConfig()
    if overrides:
        config = config.replace(**overrides)
    fine = classify_stride(config)
    status, _step, rec, summ, wall = _run_arrays(config, fine)
    success = status == OK
    cols, index, axes = _layout(config)
    summary, diagnostics = _summaries(config, summ, status, _contact_end(rec, cols), index,
                                      axes)
    if config.stride != fine:   # the run's own spacing
        rec = np.ascontiguousarray(rec[:, ::config.stride // fine])
    diagnostics["wall_time_s"] = wall
    if check_step:
        diagnostics["step_halving"] = step_halving(config, summary)
    message = "ok" if success else _divergence_message(summary,
                                                       diagnostics.get("step_halving"))
    if not success and raise_on_failure:
        raise SimulationError(message)
    signals = {}
    units = {}
    for name, _w, unit, _d in SIGNALS:
        c, w = cols[name]
        # views, no copies: a 2-vector signal is the (n, 2) transpose of its two rows
        signals[name] = rec[c] if w == 1 else rec[c:c + w].T
        units[name] = unit
    return SimResult(t=signals["t"], signals=signals, units=units, summary=summary,
                     diagnostics=diagnostics, config=json_ready(config.to_dict()),
                     success=success, message=message)


def summary_of(config: SimConfig, state: np.ndarray | None = None) -> dict:
    """One run's JSON summary plus ``"diagnostics"``, ``"success"`` and ``"message"`` (the
    signals are recorded only to classify the contact's end, and not returned), from the
    start or resumed from ``state``, a kernel snapshot of this run taken with no signals
    recorded (:func:`~momsafe_cli.sim.kernel.run_steps`; the same result bitwise)."""
    status, _step, rec, summ, _wall = _run_arrays(config, classify_stride(config), state=state)
    cols, index, axes = _layout(config)
    summary, diagnostics = _summaries(config, summ, status, _contact_end(rec, cols), index,
                                      axes)
    out = dict(summary)
    out["diagnostics"] = diagnostics
    out["success"] = status == OK
    out["message"] = "ok" if status == OK else _divergence_message(summary, None)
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
    first = summary_of(configs[0])   # in this thread: loads (or compiles) the core once
    if workers == 1 or len(configs) == 1:
        return [first] + [summary_of(c) for c in configs[1:]]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return [first] + list(pool.map(summary_of, configs[1:]))


def case_config(case: str, base: SimConfig | None = None, **overrides) -> SimConfig:
    """The configuration of a named comparison case (``config.CASES``: ``adjust``, ``none``,
    ``no-compensator``, ``safe-stop``) on top of ``base`` (default: the paper's settings)."""
    try:
        strategy, compensator = CASES[case]
    except KeyError:
        raise ParameterError(f"unknown case {quote(case)}; valid: {', '.join(CASES)}") from None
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
            elif k == "final_force_range_N":
                d["final_force_min_N"], d["final_force_max_N"] = v
            else:
                d[k] = v
        # one column per scalar (the step rule and the contact's window are in the run files)
        d.update({f"diag_{k}": v for k, v in r["diagnostics"].items()
                  if not isinstance(v, (dict, list))})
        flat.append(d)
    return pd.DataFrame(flat)
