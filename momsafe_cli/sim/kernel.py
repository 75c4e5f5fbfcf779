"""The compiled closed-loop core: one numba loop composing the block functions (MODEL.md §3–6).

Everything here works on scalars (no per-step allocation); parameters arrive packed in one
float vector ``P`` (layout :data:`P_NAMES`), the scenario as a segment table.  The loop is a
digital controller at the step dt with zero-order hold, the arm integrated by Heun's method
with τ and F_ext held over the step (:func:`~momsafe_cli.robot.arm.heun_step_sc`), the
tissue advanced by ``tissue_step`` from the compression at the start to the one at the end of
the step.  The arm, the control blocks and the path are the functions of
:mod:`momsafe_cli.robot.arm`, :mod:`momsafe_cli.control` and :mod:`momsafe_cli.sim.scenario`:
nothing of the physics is written here.  ``nogil`` lets a thread pool run scenarios in
parallel.

Indices into ``P``, the record ``rec`` and the summary ``summ`` are the module constants
``P_*``, ``R_*`` and ``S_*`` built from the name tuples :data:`P_NAMES`, :data:`SIGNALS` and
:data:`S_NAMES` (numba compiles module-level integers in as constants).
"""

from __future__ import annotations

import hashlib
import inspect
import math
import sys
import types

import numpy as np
from numba import njit
from numba.core.registry import CPUDispatcher

from momsafe_cli.control.adjustment import adjustment_rate
from momsafe_cli.control.controller import (
    compensator_torque,
    momentum_reference,
    pseudo_derivative,
    reference_velocity,
    tracking_error,
)
from momsafe_cli.control.observer import observer_outputs, observer_rates
from momsafe_cli.robot.arm import (
    ARM_FIELDS,
    N_ARM,
    arm_constants,
    dkinetic_dtheta_sc,
    heun_step_sc,
    inverse_sym2,
    jacobian_apply,
    jacobian_transpose_apply,
    joint_acceleration_pose,
    pose_sc,
    project_inverse_inertia,
    regularise,
)
from momsafe_cli.sim.scenario import compression_mm, desired_from
from momsafe_cli.tissue.model import PARAM_NAMES as TISSUE_FIELDS
from momsafe_cli.tissue.model import tissue_step

#: Layout of the packed parameter vector: the arm (:data:`ARM_FIELDS`, first, so the arm's
#: functions get a slice), the gains, the limits, the tissue, the scenario and the strategy.
P_NAMES = ARM_FIELDS + (
    "kp_x", "kp_y", "kd_x", "kd_y", "k1_x", "k1_y", "k2_x", "k2_y", "gc", "alpha",
    "L_index_x", "L_index_y") + tuple(f"tissue_{n}" for n in TISSUE_FIELDS) + (
    "n1", "n2", "n3",
    "surface_x", "strategy", "compensator", "safe_stop_force", "safe_stop_armed_from",
    "free_motion_end", "theta1_0", "theta2_0")
P_INDEX = {n: i for i, n in enumerate(P_NAMES)}
N_P = len(P_NAMES)
P_ARM = P_INDEX[ARM_FIELDS[0]]
P_KP_X = P_INDEX["kp_x"]
P_KP_Y = P_INDEX["kp_y"]
P_KD_X = P_INDEX["kd_x"]
P_KD_Y = P_INDEX["kd_y"]
P_K1_X = P_INDEX["k1_x"]
P_K1_Y = P_INDEX["k1_y"]
P_K2_X = P_INDEX["k2_x"]
P_K2_Y = P_INDEX["k2_y"]
P_GC = P_INDEX["gc"]
P_ALPHA = P_INDEX["alpha"]
P_L_INDEX_X = P_INDEX["L_index_x"]
P_L_INDEX_Y = P_INDEX["L_index_y"]
P_TISSUE_GAMMA1 = P_INDEX["tissue_gamma1"]
P_TISSUE_GAMMA2 = P_INDEX["tissue_gamma2"]
P_TISSUE_GAMMA3 = P_INDEX["tissue_gamma3"]
P_TISSUE_C2 = P_INDEX["tissue_c2"]
P_TISSUE_C3 = P_INDEX["tissue_c3"]
P_N1 = P_INDEX["n1"]
P_N2 = P_INDEX["n2"]
P_N3 = P_INDEX["n3"]
P_SURFACE_X = P_INDEX["surface_x"]
P_STRATEGY = P_INDEX["strategy"]
P_COMPENSATOR = P_INDEX["compensator"]
P_SAFE_STOP_FORCE = P_INDEX["safe_stop_force"]
P_SAFE_STOP_ARMED_FROM = P_INDEX["safe_stop_armed_from"]
P_FREE_MOTION_END = P_INDEX["free_motion_end"]
P_THETA1_0 = P_INDEX["theta1_0"]
P_THETA2_0 = P_INDEX["theta2_0"]

STRATEGY_CODES = {"none": 0, "adjust": 1, "safe-stop": 2}
_ADJUST = STRATEGY_CODES["adjust"]
_SAFE_STOP = STRATEGY_CODES["safe-stop"]

#: Recorded signals: (name, width, unit, description).
SIGNALS = (
    ("t", 1, "s", "time"),
    ("theta", 2, "rad", "joint angles θ"),
    ("dtheta", 2, "rad/s", "joint velocities θ'"),
    ("x", 2, "m", "end-effector position"),
    ("x_d", 2, "m", "desired position (the frozen setpoint after a safe stop)"),
    ("x_adj", 2, "m", "adjustment offset"),
    ("F_ext", 2, "N", "force of the environment on the end effector"),
    ("L_ext", 2, "N*s", "true external momentum ∫F_ext dt"),
    ("L_hat", 2, "N*s", "observer estimate L̂_ext"),
    ("F_hat", 2, "N", "observer force estimate M̄ K1 x̃"),
    ("tau", 2, "N*m", "joint torque"),
    ("dx", 2, "m/s", "end-effector velocity"),
    ("delta", 1, "mm", "tissue compression"),
)
#: name -> (first row, width) of ``rec``.
SIGNAL_COLS = {}
_c = 0
for _name, _w, _u, _d in SIGNALS:
    SIGNAL_COLS[_name] = (_c, _w)
    _c += _w
N_SIG = _c
del _c, _name, _w, _u, _d
# First row of each signal in ``rec`` (a 2-vector's second component is the next row).
R_T = SIGNAL_COLS["t"][0]
R_THETA = SIGNAL_COLS["theta"][0]
R_DTHETA = SIGNAL_COLS["dtheta"][0]
R_X = SIGNAL_COLS["x"][0]
R_X_D = SIGNAL_COLS["x_d"][0]
R_X_ADJ = SIGNAL_COLS["x_adj"][0]
R_F_EXT = SIGNAL_COLS["F_ext"][0]
R_L_EXT = SIGNAL_COLS["L_ext"][0]
R_L_HAT = SIGNAL_COLS["L_hat"][0]
R_F_HAT = SIGNAL_COLS["F_hat"][0]
R_TAU = SIGNAL_COLS["tau"][0]
R_DX = SIGNAL_COLS["dx"][0]
R_DELTA = SIGNAL_COLS["delta"][0]

#: Summary slots written by the kernel (read by name in ``closed_loop._summaries``).
S_NAMES = ("free_rms_mm", "free_max_mm", "peak_L", "peak_Lhat_contact", "adjust_t",
           "peak_F", "final_F", "final_x_mm", "final_y_mm", "obs_rms", "free_peak_Lhat",
           "steady_err_mm", "first_contact_t", "safe_stop_t", "obs_peak", "peak_ratio",
           "final_speed", "peak_Lhat", "free_peak_Fhat")
S_INDEX = {n: i for i, n in enumerate(S_NAMES)}
N_S = len(S_NAMES)
S_FREE_RMS_MM = S_INDEX["free_rms_mm"]
S_FREE_MAX_MM = S_INDEX["free_max_mm"]
S_PEAK_L = S_INDEX["peak_L"]
S_PEAK_LHAT_CONTACT = S_INDEX["peak_Lhat_contact"]
S_ADJUST_T = S_INDEX["adjust_t"]
S_PEAK_F = S_INDEX["peak_F"]
S_FINAL_F = S_INDEX["final_F"]
S_FINAL_X_MM = S_INDEX["final_x_mm"]
S_FINAL_Y_MM = S_INDEX["final_y_mm"]
S_OBS_RMS = S_INDEX["obs_rms"]
S_FREE_PEAK_LHAT = S_INDEX["free_peak_Lhat"]
S_STEADY_ERR_MM = S_INDEX["steady_err_mm"]
S_FIRST_CONTACT_T = S_INDEX["first_contact_t"]
S_SAFE_STOP_T = S_INDEX["safe_stop_t"]
S_OBS_PEAK = S_INDEX["obs_peak"]
S_PEAK_RATIO = S_INDEX["peak_ratio"]
S_FINAL_SPEED = S_INDEX["final_speed"]
S_PEAK_LHAT = S_INDEX["peak_Lhat"]
S_FREE_PEAK_FHAT = S_INDEX["free_peak_Fhat"]

OK = 0
DIVERGED = 1
#: J M⁻¹ Jᵀ singular even after eq. 27 (which only lifts its (2,2) entry): a pose singular
#: along x, e.g. the arm stretched horizontally.
SINGULAR = 2
#: |θ'| beyond which a run counts as diverged [rad/s].
MAX_JOINT_SPEED = 1e3


@njit(cache=True, inline="always")
def _accumulate_error(sum_sq, peak_sq, dx, dy):
    """Running sum and peak of the squared norm of an error vector (for RMS and peak)."""
    e2 = dx * dx + dy * dy
    return sum_sq + e2, max(peak_sq, e2)


@njit(cache=True, nogil=True)
def run_closed_loop(P, seg, n, dt, stride, rec, summ):
    """Run n steps of dt [s]; write every ``stride``-th sample into ``rec``, figures into ``summ``.

    Parameters
    ----------
    P : numpy.ndarray
        Packed parameters, layout :data:`P_NAMES` (``SimConfig.packed``) [SI units; tissue in
        the Table I system: mm, N, s].
    seg : numpy.ndarray
        Segment table of the desired path (``ScenarioConfig.segment_array``) [s, m].
    n : int
        Steps [-].
    dt : float
        Control and integration step [s].
    stride : int
        Record every ``stride``-th step [-].
    rec : numpy.ndarray
        Output, shape (:data:`N_SIG`, n // stride + 1): the signals of :data:`SIGNALS`, one
        row per signal component (so each signal is a contiguous block).
    summ : numpy.ndarray
        Output, shape (:data:`N_S`,): the figures of :data:`S_NAMES` (MODEL.md §6).

    Returns
    -------
    status, step : int
        status :data:`OK`, :data:`DIVERGED` at ``step`` or :data:`SINGULAR` (M̄ singular at
        ``step``: a pose eq. 27 cannot regularise).
    """
    C = arm_constants(P[P_ARM:P_ARM + N_ARM])
    kpx, kpy, kdx, kdy = P[P_KP_X], P[P_KP_Y], P[P_KD_X], P[P_KD_Y]
    k1x, k1y, k2x, k2y = P[P_K1_X], P[P_K1_Y], P[P_K2_X], P[P_K2_Y]
    gc, alpha = P[P_GC], P[P_ALPHA]
    lix, liy = P[P_L_INDEX_X], P[P_L_INDEX_Y]
    ilix, iliy = 1.0 / lix, 1.0 / liy
    gam1, gam2, gam3 = P[P_TISSUE_GAMMA1], P[P_TISSUE_GAMMA2], P[P_TISSUE_GAMMA3]
    damp2, damp3 = P[P_TISSUE_C2], P[P_TISSUE_C3]
    n1, n2, n3 = P[P_N1], P[P_N2], P[P_N3]
    xs = P[P_SURFACE_X]
    strategy = int(P[P_STRATEGY])
    compensate = P[P_COMPENSATOR] != 0.0
    stop_force2 = P[P_SAFE_STOP_FORCE] * P[P_SAFE_STOP_FORCE]   # compare |F̂|², no sqrt
    stop_from, free_end = P[P_SAFE_STOP_ARMED_FROM], P[P_FREE_MOTION_END]
    th1, th2 = P[P_THETA1_0], P[P_THETA2_0]
    w1 = 0.0
    w2 = 0.0
    s1, c1 = math.sin(th1), math.cos(th1)
    s2, c2 = math.sin(th2), math.cos(th2)
    x, y = pose_sc(s1, c1, s2, c2, C)[:2]
    xh, yh = x, y                   # observer x̂(0) = x(0)
    ix = 0.0                        # ∫x̃ dt
    iy = 0.0
    iex = 0.0                       # ∫e dt
    iey = 0.0
    xadj = 0.0
    yadj = 0.0
    z1 = 0.0                        # pseudo-derivative states
    z2 = 0.0
    f2 = 0.0                        # tissue Maxwell branches
    f3 = 0.0
    dmm = compression_mm(x, xs)
    # the tissue at rest at the start compression: relaxed branches, only F1
    F = tissue_step(0.0, 0.0, dmm, dmm, dt, gam1, gam2, gam3, damp2, damp3, n1, n2, n3)[0]
    Lx = 0.0
    Ly = 0.0
    frozen = False
    fzx = 0.0
    fzy = 0.0
    iseg = 0
    # figures of merit (squared norms; roots taken at the end)
    free_ss = 0.0
    free_max = 0.0
    n_free = 0
    peak_L = 0.0
    peak_Lh_c = 0.0
    free_peak_Lh = 0.0
    free_peak_Fh = 0.0
    adjust_t = np.nan
    engaged_seen = False
    peak_F = 0.0
    obs_ss = 0.0
    obs_peak = 0.0
    first_contact = np.nan
    stop_t = np.nan
    peak_ratio = 0.0
    in_contact_seen = False
    status = OK
    last = n
    next_rec = 0
    row = -1
    ex = 0.0
    ey = 0.0
    vx = 0.0
    vy = 0.0
    for k in range(n + 1):
        t = k * dt
        # Heun's predictor angles depend only on the step-start state: their sin/cos can be
        # evaluated while the controller runs.
        pth1 = th1 + dt * w1
        pth2 = th2 + dt * w2
        ps1, pc1 = math.sin(pth1), math.cos(pth1)
        ps2, pc2 = math.sin(pth2), math.cos(pth2)
        x, y, j11, j12, j21, j22, m11, m12, m22, h, gr1, gr2 = pose_sc(s1, c1, s2, c2, C)
        if k > 0:
            # tissue: compression at the start and the end of the step just taken
            d1 = compression_mm(x, xs)
            if d1 > 0.0 or dmm > 0.0:
                F, f2, f3 = tissue_step(f2, f3, dmm, d1, dt, gam1, gam2, gam3, damp2, damp3,
                                        n1, n2, n3)
            dmm = d1
        vx, vy = jacobian_apply(j11, j12, j21, j22, w1, w2)
        n11, n12, n22 = inverse_sym2(m11, m12, m22)                   # M⁻¹
        a11, a12, a22 = project_inverse_inertia(n11, n12, n22, j11, j12, j21, j22)
        a11, a12, a22 = regularise(a11, a12, a22, alpha)             # eq. 27
        deta = a11 * a22 - a12 * a12
        if not deta > 1e-12 * (a11 * a11 + a22 * a22 + 1e-300):
            status = SINGULAR
            last = k
            break
        l11, l12, l22 = inverse_sym2(a11, a12, a22)                  # M̄
        # observer outputs (eq. 15) and the adjustment loop (eq. 18)
        lhx, lhy, fhx, fhy = observer_outputs(l11, l12, l22, x, y, xh, yh, ix, iy, k1x, k1y)
        rax = 0.0
        ray = 0.0
        engaged = False
        if strategy == _ADJUST:
            rax, ray, engaged = adjustment_rate(a11, a12, a22, lhx, lhy, lix, liy)
        if frozen:
            xd, yd, vxd, vyd = fzx, fzy, 0.0, 0.0
        else:
            xd, yd, vxd, vyd, iseg = desired_from(t, seg, iseg)
        ex, ey = tracking_error(xd, yd, xadj, yadj, x, y)
        vrx, vry = reference_velocity(vxd, vyd, rax, ray, ex, ey, iex, iey, kdx, kdy, kpx, kpy)
        px, py = momentum_reference(l11, l12, l22, vrx, vry, lhx, lhy, compensate)
        u1, u2 = jacobian_transpose_apply(j11, j12, j21, j22, px, py)   # Jᵀ p_ref
        if k == 0:
            z1 = u1                               # τ_ref(0) = 0
            z2 = u2
        tr1, tr2 = pseudo_derivative(u1, u2, z1, z2, gc)
        dk1, dk2 = dkinetic_dtheta_sc(h, w1, w2)
        tau1, tau2 = compensator_torque(tr1, tr2, dk1, dk2, gr1, gr2)
        fx = -F                                   # F_ext = (−F, 0) (MODEL.md §5)
        fy = 0.0
        # ---- figures of merit (state at t_k)
        if F > 0.0:
            if not in_contact_seen:
                in_contact_seen = True
                first_contact = t
            peak_F = max(peak_F, F)
        if t < free_end:
            err2 = ex * ex + ey * ey
            free_ss += err2
            n_free += 1
            free_max = max(free_max, err2)
        lh2 = lhx * lhx + lhy * lhy
        if in_contact_seen:
            # L_ext = 0 until the first contact: its peak needs no look before
            lsq = Lx * Lx + Ly * Ly
            peak_L = max(peak_L, lsq)
            peak_Lh_c = max(peak_Lh_c, lh2)
            r = max(abs(lhx) * ilix, abs(lhy) * iliy)
            peak_ratio = max(peak_ratio, r)
        else:
            free_peak_Lh = max(free_peak_Lh, lh2)
            fh2 = fhx * fhx + fhy * fhy
            free_peak_Fh = max(free_peak_Fh, fh2)
        if engaged and not engaged_seen:
            engaged_seen = True
            adjust_t = t
        obs_ss, obs_peak = _accumulate_error(obs_ss, obs_peak, lhx - Lx, lhy - Ly)
        if k == next_rec:
            next_rec += stride
            row += 1
            rec[R_T, row] = t
            rec[R_THETA, row] = th1
            rec[R_THETA + 1, row] = th2
            rec[R_DTHETA, row] = w1
            rec[R_DTHETA + 1, row] = w2
            rec[R_X, row] = x
            rec[R_X + 1, row] = y
            rec[R_X_D, row] = xd
            rec[R_X_D + 1, row] = yd
            rec[R_X_ADJ, row] = xadj
            rec[R_X_ADJ + 1, row] = yadj
            rec[R_F_EXT, row] = fx
            rec[R_F_EXT + 1, row] = fy
            rec[R_L_EXT, row] = Lx
            rec[R_L_EXT + 1, row] = Ly
            rec[R_L_HAT, row] = lhx
            rec[R_L_HAT + 1, row] = lhy
            rec[R_F_HAT, row] = fhx
            rec[R_F_HAT + 1, row] = fhy
            rec[R_TAU, row] = tau1
            rec[R_TAU + 1, row] = tau2
            rec[R_DX, row] = vx
            rec[R_DX + 1, row] = vy
            rec[R_DELTA, row] = compression_mm(x, xs)
        if k == n:
            break
        # safe-stop baseline: freeze the setpoint where the robot is (MODEL.md §4)
        if (strategy == _SAFE_STOP and not frozen and t >= stop_from
                and fhx * fhx + fhy * fhy > stop_force2):
            frozen = True
            fzx = x
            fzy = y
            stop_t = t
        # ---- advance one step: the arm (Heun), then the controller's and observer's states
        acc1, acc2 = joint_acceleration_pose(n11, n12, n22, j11, j12, j21, j22, h, gr1, gr2,
                                             w1, w2, tau1, tau2, fx, fy)
        th1, th2, w1, w2 = heun_step_sc(th1, th2, w1, w2, acc1, acc2, ps1, pc1, ps2, pc2,
                                        tau1, tau2, fx, fy, dt, C)
        # NaN fails both comparisons; a non-finite θ implies a non-finite θ' here
        if not (abs(w1) <= MAX_JOINT_SPEED and abs(w2) <= MAX_JOINT_SPEED):
            status = DIVERGED
            last = k + 1
            break
        s1, c1 = math.sin(th1), math.cos(th1)
        s2, c2 = math.sin(th2), math.cos(th2)
        xhd, yhd, exo, eyo = observer_rates(a11, a12, a22, px, py, x, y, xh, yh, ix, iy,
                                            k1x, k1y, k2x, k2y)
        xh += dt * xhd
        yh += dt * yhd
        ix += dt * exo
        iy += dt * eyo
        z1 += dt * tr1
        z2 += dt * tr2
        iex += dt * ex
        iey += dt * ey
        xadj += dt * rax
        yadj += dt * ray
        Lx += dt * fx
        Ly += dt * fy
    steps = last + 1
    summ[S_FREE_RMS_MM] = math.sqrt(free_ss / n_free) * 1000.0 if n_free > 0 else np.nan
    summ[S_FREE_MAX_MM] = math.sqrt(free_max) * 1000.0 if n_free > 0 else np.nan
    summ[S_PEAK_L] = math.sqrt(peak_L)
    summ[S_PEAK_LHAT_CONTACT] = math.sqrt(peak_Lh_c) if in_contact_seen else np.nan
    summ[S_ADJUST_T] = adjust_t
    summ[S_PEAK_F] = peak_F
    summ[S_FINAL_F] = F
    summ[S_FINAL_X_MM] = x * 1000.0
    summ[S_FINAL_Y_MM] = y * 1000.0
    summ[S_OBS_RMS] = math.sqrt(obs_ss / steps)
    summ[S_FREE_PEAK_LHAT] = math.sqrt(free_peak_Lh)
    summ[S_STEADY_ERR_MM] = ex * 1000.0 if F > 0.0 else np.nan
    summ[S_FIRST_CONTACT_T] = first_contact
    summ[S_SAFE_STOP_T] = stop_t
    summ[S_OBS_PEAK] = math.sqrt(obs_peak)
    summ[S_PEAK_RATIO] = peak_ratio
    summ[S_FINAL_SPEED] = math.sqrt(vx * vx + vy * vy)
    summ[S_PEAK_LHAT] = math.sqrt(max(free_peak_Lh, peak_Lh_c))
    summ[S_FREE_PEAK_FHAT] = math.sqrt(free_peak_Fh)
    return status, last


def _stamp_with_dependencies(dispatcher, modules) -> None:
    """Make the on-disk cache of ``dispatcher`` depend on the sources of ``modules`` too.

    numba invalidates a cached function only when its own source file changes, but the
    compiled loop embeds the block functions and ``tissue_step`` from other files.  The cache
    stamp is therefore replaced by (own stamp, sha256 of every dependency's source), so an edit
    anywhere in the model recompiles the loop instead of silently running stale code.
    """
    try:
        cache_file = dispatcher._cache._cache_file
        own = cache_file._source_stamp
    except AttributeError:  # another numba layout: keep numba's own rule
        return
    h = hashlib.sha256()
    for mod in modules:
        with open(inspect.getfile(mod), "rb") as fh:
            h.update(fh.read())
    cache_file._source_stamp = (own, h.hexdigest())


def _dependencies(dispatcher=None) -> tuple:
    """Every module whose compiled functions ``dispatcher`` (default: :func:`run_closed_loop`)
    embeds, other than its own: the compiled functions its code names, followed recursively
    (through module attributes too), so a new block function can never be left out."""
    dispatcher = dispatcher or run_closed_loop
    own = dispatcher.py_func.__module__
    seen = set()
    modules = {}
    todo = [dispatcher]
    while todo:
        d = todo.pop()
        if d in seen:
            continue
        seen.add(d)
        py = d.py_func
        modules[py.__module__] = sys.modules[py.__module__]
        names = py.__code__.co_names
        for name in names:
            v = py.__globals__.get(name)
            if isinstance(v, types.ModuleType):
                todo.extend(a for a in (getattr(v, n, None) for n in names)
                            if isinstance(a, CPUDispatcher))
            elif isinstance(v, CPUDispatcher):
                todo.append(v)
    modules.pop(own)
    return tuple(modules[m] for m in sorted(modules))


_stamp_with_dependencies(run_closed_loop, _dependencies())
