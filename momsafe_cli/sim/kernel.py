"""The compiled closed-loop core: one numba loop composing the block functions (docs/model.md §7).

Each step is a sequence of block calls: the plant's pose (:mod:`momsafe_cli.robot.arm`), the
contact geometry and the environment's force (:mod:`momsafe_cli.sim.contact`,
:mod:`momsafe_cli.sim.environment`), what the controller reads (the encoder,
:mod:`momsafe_cli.sim.nonideal`), the observer, the contact monitor and the strategy
(:mod:`momsafe_cli.control`), the desired path (:mod:`momsafe_cli.sim.scenario`), the control
law, the torque that reaches the joints (delay, noise) and the environment's load on the arm,
then the figures of merit, the record, and the advance: the arm by Heun's method with τ and
F_ext held over the step (:func:`~momsafe_cli.robot.arm.heun_step_sc`, joint friction
included), the controller's and observer's states by forward Euler, a free human by its own
step.  The loop is a digital controller at the step dt with zero-order hold; no per-step
allocation; ``nogil`` lets a thread pool run scenarios in parallel.

The layouts are declared once, in :mod:`momsafe_cli.sim.slots`: the packed parameters ``P``,
the record ``rec``, the summary ``summ`` and the loop state.  The kernel reads ``P``, ``rec``
and ``summ`` through the index constants ``P_*``, ``R_*``, ``S_*`` of a block generated from
those tables (numba compiles module-level integers in as constants; checked at import).  The
loop state is one record ``st`` of the declared state slots (``st.th1``, ``st.detected``, ...,
:data:`~momsafe_cli.sim.slots.STATE_DTYPE`) over a flat float array, the torque delay buffer
after it: that array is the state snapshot, so nothing is packed or unpacked by name.

:func:`run_steps` can pause at a step (a fixed one, or the first whose pose penetrates the
environment) with the whole loop state in a snapshot, and resume from such a snapshot,
bitwise as if it had never stopped; :func:`run_closed_loop` is the plain run from the start.
Robustness maps use it to run the motion before contact once for cells that share it
(momsafe_cli/maps/snapshot.py).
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
from momsafe_cli.control.bounded import (
    integral_handover,
    momentum_bound,
    retreat_direction,
    retreat_goal,
    retreat_length,
    retreat_rate,
)
from momsafe_cli.control.controller import (
    compensator_torque,
    momentum_reference,
    pseudo_derivative,
    reference_velocity,
    tracking_error,
)
from momsafe_cli.control.observer import (
    lag_corrected_momentum,
    observer_outputs,
    observer_rates,
)
from momsafe_cli.control.residual import (
    contact_monitor,
    fit_weight,
    floored_transpose_solve,
    generalized_momentum,
    inverse_transpose_bound,
    lag_free_impulse,
    model_corrected_residual,
    model_scale_rates,
    residual_output,
    residual_rate,
    torque_filter_rate,
)
from momsafe_cli.robot.arm import (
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
from momsafe_cli.sim import slots
from momsafe_cli.sim.contact import PLANE, arm_contact, contact_load
from momsafe_cli.sim.environment import environment_force, free_human_step
from momsafe_cli.sim.nonideal import applied_torque, encoder_reading, friction_torque
from momsafe_cli.sim.scenario import desired_from
from momsafe_cli.sim.slots import (  # noqa: F401  (the layouts, re-exported by name)
    OBSERVER_CODES,
    P_INDEX,
    P_NAMES,
    S_INDEX,
    S_NAMES,
    SIGNAL_COLS,
    SIGNALS,
    STATE_BOOLS,
    STATE_DTYPE,
    STATE_FLOATS,
    STATE_INTS,
    STATE_NAMES,
    STRATEGY_CODES,
    X_INDEX,
    check_constants,
)
from momsafe_cli.tissue.model import PARAM_NAMES as TISSUE_FIELDS

#: The layouts of ``P``, ``rec``, ``summ`` and a state snapshot are the tables of
#: :mod:`momsafe_cli.sim.slots`; their index constants are the generated block below (numba
#: compiles module-level integers in as constants), checked against the tables at import.
# ---- BEGIN generated from sim/slots.py (python -m momsafe_cli.sim.slots --write)
P_ARM = 0
P_KP_X = 9
P_KP_Y = 10
P_KD_X = 11
P_KD_Y = 12
P_K1_X = 13
P_K1_Y = 14
P_K2_X = 15
P_K2_Y = 16
P_GC = 17
P_ALPHA = 18
P_L_INDEX_X = 19
P_L_INDEX_Y = 20
P_TISSUE_GAMMA1 = 21
P_TISSUE_GAMMA2 = 22
P_TISSUE_GAMMA3 = 23
P_TISSUE_C2 = 24
P_TISSUE_C3 = 25
P_N1 = 26
P_N2 = 27
P_N3 = 28
P_SURFACE_X = 29
P_STRATEGY = 30
P_COMPENSATOR = 31
P_SAFE_STOP_FORCE = 32
P_SAFE_STOP_ARMED_FROM = 33
P_FREE_MOTION_END = 34
P_THETA1_0 = 35
P_THETA2_0 = 36
P_CTRL = 37
P_CTRL_EXACT = 46
P_GEOMETRY = 47
P_SURFACE_Y = 48
P_NORMAL_X = 49
P_NORMAL_Y = 50
P_LIMB_CX = 51
P_LIMB_CY = 52
P_LIMB_R = 53
P_ENVIRONMENT = 54
P_ENV_K = 55
P_ENV_C = 56
P_HUMAN_FREE = 57
P_HUMAN_MASS = 58
P_ENCODER_RESOLUTION = 59
P_FRICTION_COULOMB = 60
P_FRICTION_VISCOUS = 61
P_DELAY = 62
P_MAX_JOINT_SPEED = 63
P_REACH = 64
P_OBSERVER = 65
P_KO_1 = 66
P_KO_2 = 67
P_CONTACT_ON = 68
P_CONTACT_OFF = 69
P_MODEL_UNCERTAINTY = 70
P_FIT_WINDOW = 71
P_SINGULAR_FLOOR = 72
P_REACTION_TIME = 73
P_RETREAT_SPEED = 74
P_RETREAT_CLEARANCE = 75
P_RETREAT_BRAKE_TIME = 76
P_MAX_RETREAT = 77
N_P = 78
R_T = 0
R_THETA = 1
R_DTHETA = 3
R_X = 5
R_X_D = 7
R_X_ADJ = 9
R_F_EXT = 11
R_L_EXT = 13
R_L_HAT = 15
R_F_HAT = 17
R_TAU = 19
R_DX = 21
R_DELTA = 23
R_CONTACT_POINT = 24
R_F_CONTACT = 26
R_TAU_EXT = 28
R_L_CONTACT = 30
R_HUMAN_SHIFT = 32
R_TAU_HAT = 33
R_L_BOUND = 35
N_SIG = 36
S_FREE_RMS_MM = 0
S_FREE_MAX_MM = 1
S_PEAK_L = 2
S_PEAK_LHAT_CONTACT = 3
S_ADJUST_T = 4
S_PEAK_F = 5
S_FINAL_F = 6
S_FINAL_X_MM = 7
S_FINAL_Y_MM = 8
S_OBS_RMS = 9
S_FREE_PEAK_LHAT = 10
S_STEADY_ERR_MM = 11
S_FIRST_CONTACT_T = 12
S_SAFE_STOP_T = 13
S_OBS_PEAK = 14
S_PEAK_RATIO = 15
S_FINAL_SPEED = 16
S_PEAK_LHAT = 17
S_FREE_PEAK_FHAT = 18
S_PEAK_L_EXT = 19
S_PEAK_LC_X = 20
S_PEAK_LC_Y = 21
S_MAX_RETREAT_MM = 22
S_FINAL_JOINT_SPEED = 23
S_DIVERGE_REASON = 24
S_END_T = 25
S_HUMAN_VELOCITY = 26
S_BOUNDED_T = 27
S_DETECT_T = 28
S_PEAK_BOUND = 29
N_S = 30
X_STEP = 0
X_FLOATS = 1
N_X_FLOAT = 98
X_INTS = 99
N_X_INT = 8
X_BOOLS = 107
N_X_BOOL = 8
N_STATE = 115
# ---- END generated
check_constants(globals())
X_PEAK_ABS_LHX = X_INDEX["peak_abs_lhx"]
X_PEAK_ABS_LHY = X_INDEX["peak_abs_lhy"]
X_PEAK_DETECTED_BOUND = X_INDEX["peak_detected_bound"]

_ADJUST = STRATEGY_CODES["adjust"]
_SAFE_STOP = STRATEGY_CODES["safe-stop"]
_BOUNDED = STRATEGY_CODES["bounded"]
_RESIDUAL = OBSERVER_CODES["residual"]

OK = 0
DIVERGED = 1
#: J M⁻¹ Jᵀ singular even after eq. 27 (which only lifts its (2,2) entry): a pose singular
#: along x, e.g. the arm stretched horizontally.
SINGULAR = 2
#: Why a run diverged (summary slot ``diverge_reason``; docs/model.md §5.6).
REASON_NON_FINITE = 1
REASON_JOINT_SPEED = 2
REASON_WORKSPACE = 3
REASON_ELBOW_FLIP = 4
REASON_SINGULAR = 5
DIVERGE_REASONS = {
    REASON_NON_FINITE: "the state became non-finite",
    REASON_JOINT_SPEED: "a joint speed passed the bound",
    REASON_WORKSPACE: "the setpoint x_d - x_adj left the arm's workspace",
    REASON_ELBOW_FLIP: "the elbow flipped (sin θ2 changed sign after leaving the start)",
    REASON_SINGULAR: "J M^-1 J^T is singular even after eq. 27 (which only lifts its (2,2) "
                     "entry): a pose singular along x",
}
#: |sin θ2| that arms the elbow-flip test (the arm has left the singular start) and that the
#: opposite sign must pass to count as a flip [-] (about 5.7°).
ELBOW_FLIP_SIN = 0.1
#: ``k_stop`` of :func:`run_steps` that pauses at the first step whose pose penetrates the
#: environment, before any environment force acts.
STOP_AT_CONTACT = -1
#: Status of a run paused at ``k_stop`` (its state written into ``state``).
PAUSED = 3
#: Packed parameters the loop reads only while an environment force acts, i.e. never before
#: the first penetration: the tissue law (through ``environment_force``), the spring / rigid
#: law and the free human's mass (its velocity changes by F dt / m_H, F = 0 before contact).
CONTACT_PHASE_SLOTS = tuple(P_INDEX[n] for n in (
    *(f"tissue_{n}" for n in TISSUE_FIELDS), "n1", "n2", "n3", "env_k", "env_c",
    "human_mass"))
#: L_index: read before contact only by the decisions :func:`prefix_holds` checks.
L_INDEX_SLOTS = (P_L_INDEX_X, P_L_INDEX_Y)


def state_size(P) -> int:
    """Length of a state snapshot of the run packed in ``P`` [-] (the slots of
    :data:`STATE_NAMES`, then the torque delay buffer, 2 per step of delay + 1)."""
    return N_STATE + 2 * (int(P[P_DELAY]) + 1)


def prefix_holds(state, P) -> bool:
    """Whether a prefix run with L_index = ∞ (``state``, paused by :func:`run_steps`) is also
    the prefix of the run of ``P`` with its own L_index: no decision that depends on L_index
    was reached in it.

    The adjustment loop (eq. 18; docs/model.md §4) engages when |L̂_i| > L_index,i: the phantom
    momentum of the start pose (several N·s) does so for a small L_index; the bounded strategy
    (docs/model.md §9.2) triggers when its bound Λ >= min L_index while a contact is detected.
    The other strategies read L_index only in contact.
    """
    strategy = int(P[P_STRATEGY])
    lix, liy = P[P_L_INDEX_X], P[P_L_INDEX_Y]
    if strategy == _ADJUST:
        return bool(state[X_PEAK_ABS_LHX] <= lix and state[X_PEAK_ABS_LHY] <= liy)
    if strategy == _BOUNDED:
        return bool(state[X_PEAK_DETECTED_BOUND] < min(lix, liy))
    return True


@njit(cache=True, inline="always")
def _accumulate_error(sum_sq, peak_sq, dx, dy):
    """Running sum and peak of the squared norm of an error vector (for RMS and peak)."""
    e2 = dx * dx + dy * dy
    return sum_sq + e2, max(peak_sq, e2)


@njit(cache=True, inline="always")
def _figures_of_merit(st, t, free_end, lhx, lhy, fhx, fhy, ilix, iliy, engaged, bounded):
    """Accumulate the figures of merit of docs/model.md §6 in the loop state ``st`` at t [s]
    (squared norms and sums; :func:`_summarise` takes the roots), from L̂_ext [N*s], F̂ [N],
    1/L_index [1/(N*s)], whether the adjustment is engaged and whether the strategy is
    ``bounded``."""
    if st.F > 0.0:
        if not st.in_contact_seen:
            st.in_contact_seen = True
            st.first_contact = t
            st.fcx = st.x
            st.fcy = st.y
            st.fnx = st.nx
            st.fny = st.ny
        st.peak_F = max(st.peak_F, st.F)
    if t < free_end:
        err2 = st.ex * st.ex + st.ey * st.ey
        st.free_ss += err2
        st.n_free += 1
        st.free_max = max(st.free_max, err2)
    lh2 = lhx * lhx + lhy * lhy
    if st.in_contact_seen:
        # the momenta are 0 until the first contact: their peaks need no look before
        st.peak_L = max(st.peak_L, st.Lcx * st.Lcx + st.Lcy * st.Lcy)
        st.peak_Lext = max(st.peak_Lext, st.Lx * st.Lx + st.Ly * st.Ly)
        st.peak_lcx = max(st.peak_lcx, abs(st.Lcx))
        st.peak_lcy = max(st.peak_lcy, abs(st.Lcy))
        st.peak_Lh_c = max(st.peak_Lh_c, lh2)
        r = max(abs(lhx) * ilix, abs(lhy) * iliy)
        st.peak_ratio = max(st.peak_ratio, r)
        st.retreat = max(st.retreat, (st.fcx - st.x) * st.fnx + (st.fcy - st.y) * st.fny)
    else:
        st.free_peak_Lh = max(st.free_peak_Lh, lh2)
        fh2 = fhx * fhx + fhy * fhy
        st.free_peak_Fh = max(st.free_peak_Fh, fh2)
    if engaged and not st.engaged_seen:
        st.engaged_seen = True
        st.adjust_t = t
    if bounded:
        st.peak_bound = max(st.peak_bound, st.bound)
    st.obs_ss, st.obs_peak = _accumulate_error(st.obs_ss, st.obs_peak, lhx - st.Lx,
                                               lhy - st.Ly)


@njit(cache=True, inline="always")
def _record(st, rec, t, xd, yd, fx, fy, lhx, lhy, fhx, fhy, tau1, tau2, fcx, fcy, te1, te2,
            tau_hat1, tau_hat2):
    """Write the next column of ``rec`` (the signals of :data:`SIGNALS` at t [s]) from the loop
    state ``st`` and the step's x_d [m], F_ext [N], L̂_ext [N*s], F̂ [N], τ [N*m], the contact
    force [N] and its τ_ext [N*m], and the joint-space estimate of τ_ext [N*m]."""
    st.row += 1
    row = int(st.row)
    rec[R_T, row] = t
    rec[R_THETA, row] = st.th1
    rec[R_THETA + 1, row] = st.th2
    rec[R_DTHETA, row] = st.w1
    rec[R_DTHETA + 1, row] = st.w2
    rec[R_X, row] = st.x
    rec[R_X + 1, row] = st.y
    rec[R_X_D, row] = xd
    rec[R_X_D + 1, row] = yd
    rec[R_X_ADJ, row] = st.xadj
    rec[R_X_ADJ + 1, row] = st.yadj
    rec[R_F_EXT, row] = fx
    rec[R_F_EXT + 1, row] = fy
    rec[R_L_EXT, row] = st.Lx
    rec[R_L_EXT + 1, row] = st.Ly
    rec[R_L_HAT, row] = lhx
    rec[R_L_HAT + 1, row] = lhy
    rec[R_F_HAT, row] = fhx
    rec[R_F_HAT + 1, row] = fhy
    rec[R_TAU, row] = tau1
    rec[R_TAU + 1, row] = tau2
    rec[R_DX, row] = st.vx
    rec[R_DX + 1, row] = st.vy
    rec[R_DELTA, row] = max(st.pen, 0.0) * 1000.0
    rec[R_CONTACT_POINT, row] = st.qx
    rec[R_CONTACT_POINT + 1, row] = st.qy
    rec[R_F_CONTACT, row] = fcx
    rec[R_F_CONTACT + 1, row] = fcy
    rec[R_TAU_EXT, row] = te1
    rec[R_TAU_EXT + 1, row] = te2
    rec[R_L_CONTACT, row] = st.Lcx
    rec[R_L_CONTACT + 1, row] = st.Lcy
    rec[R_HUMAN_SHIFT, row] = st.shift
    rec[R_TAU_HAT, row] = tau_hat1
    rec[R_TAU_HAT + 1, row] = tau_hat2
    rec[R_L_BOUND, row] = st.bound


@njit(cache=True, inline="always")
def _summarise(st, summ, dt, bounded):
    """Write the figures of :data:`S_NAMES` into ``summ`` from the final loop state ``st``
    (the run's step dt [s]; whether the strategy is ``bounded``)."""
    steps = st.last + 1
    summ[S_FREE_RMS_MM] = (math.sqrt(st.free_ss / st.n_free) * 1000.0 if st.n_free > 0
                           else np.nan)
    summ[S_FREE_MAX_MM] = math.sqrt(st.free_max) * 1000.0 if st.n_free > 0 else np.nan
    summ[S_PEAK_L] = math.sqrt(st.peak_L)
    summ[S_PEAK_LHAT_CONTACT] = math.sqrt(st.peak_Lh_c) if st.in_contact_seen else np.nan
    summ[S_ADJUST_T] = st.adjust_t
    summ[S_PEAK_F] = st.peak_F
    summ[S_FINAL_F] = st.F
    summ[S_FINAL_X_MM] = st.x * 1000.0
    summ[S_FINAL_Y_MM] = st.y * 1000.0
    summ[S_OBS_RMS] = math.sqrt(st.obs_ss / steps)
    summ[S_FREE_PEAK_LHAT] = math.sqrt(st.free_peak_Lh)
    summ[S_STEADY_ERR_MM] = st.ex * 1000.0 if st.F > 0.0 else np.nan
    summ[S_FIRST_CONTACT_T] = st.first_contact
    summ[S_SAFE_STOP_T] = st.stop_t
    summ[S_OBS_PEAK] = math.sqrt(st.obs_peak)
    summ[S_PEAK_RATIO] = st.peak_ratio
    summ[S_FINAL_SPEED] = math.sqrt(st.vx * st.vx + st.vy * st.vy)
    summ[S_PEAK_LHAT] = math.sqrt(max(st.free_peak_Lh, st.peak_Lh_c))
    summ[S_FREE_PEAK_FHAT] = math.sqrt(st.free_peak_Fh)
    summ[S_PEAK_L_EXT] = math.sqrt(st.peak_Lext)
    summ[S_PEAK_LC_X] = st.peak_lcx
    summ[S_PEAK_LC_Y] = st.peak_lcy
    summ[S_MAX_RETREAT_MM] = st.retreat * 1000.0 if st.in_contact_seen else np.nan
    summ[S_FINAL_JOINT_SPEED] = max(abs(st.w1), abs(st.w2))
    summ[S_DIVERGE_REASON] = st.reason
    summ[S_END_T] = st.last * dt
    summ[S_HUMAN_VELOCITY] = st.vh
    summ[S_BOUNDED_T] = st.bounded_t
    summ[S_DETECT_T] = st.detect_t
    summ[S_PEAK_BOUND] = st.peak_bound if bounded else np.nan


@njit(cache=True, nogil=True)
def run_closed_loop(P, seg, n, dt, stride, rec, summ, encoder_noise, torque_noise):
    """Run n steps of dt [s]; write every ``stride``-th sample into ``rec``, figures into ``summ``.

    The whole run from the start: :func:`run_steps` with no snapshot (same parameters, same
    returns; it never pauses).
    """
    return run_steps(P, seg, n, dt, stride, rec, summ, encoder_noise, torque_noise, n + 1,
                     np.empty(0))


@njit(cache=True, nogil=True)
def run_steps(P, seg, n, dt, stride, rec, summ, encoder_noise, torque_noise, k_stop, state):
    """Run steps k..n of dt [s] (k = 0, or a snapshot's step); write every ``stride``-th
    sample into ``rec``, figures into ``summ``; or pause at ``k_stop`` with a snapshot.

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
        Output, shape (:data:`N_S`,): the figures of :data:`S_NAMES` (docs/model.md §6).
    encoder_noise, torque_noise : numpy.ndarray
        Shape (n + 1, 2): white noise added per step to the joint angles the controller reads
        [rad] and to the applied torque [N*m]; shape (0, 2) for none.
    k_stop : int
        Pause at the top of step ``k_stop`` [-] (0..n; > n: never), or at
        :data:`STOP_AT_CONTACT`: at the first step whose pose penetrates the environment
        (before any environment force acts; at step 0 if the start pose does).  Pausing writes
        the loop state into ``state`` and no summary.
    state : numpy.ndarray
        Snapshot, :func:`state_size` long (the state slots of :data:`STATE_NAMES`, then the
        delay buffer), or empty (run from the start, never pause).  In: a snapshot with step k > 0
        resumes there (same ``P`` up to what the snapshot's taker vouches for, same ``seg``,
        ``n``, ``dt``, ``stride``, noise; ``rec`` holds the earlier samples, or none);
        step 0 runs from the start.  Out: the snapshot at the pause.  Resuming a snapshot of
        step k gives bitwise the run from the start.

    Returns
    -------
    status, step : int
        status :data:`OK`, :data:`DIVERGED` at ``step`` (why: summary slot
        ``diverge_reason``), :data:`SINGULAR` at ``step`` or :data:`PAUSED` at ``step``.
    """
    C = arm_constants(P[P_ARM:P_ARM + N_ARM])          # the plant
    Cc = arm_constants(P[P_CTRL:P_CTRL + N_ARM])       # the controller's model of it
    kpx, kpy, kdx, kdy = P[P_KP_X], P[P_KP_Y], P[P_KD_X], P[P_KD_Y]
    k1x, k1y, k2x, k2y = P[P_K1_X], P[P_K1_Y], P[P_K2_X], P[P_K2_Y]
    gc, alpha = P[P_GC], P[P_ALPHA]
    lix, liy = P[P_L_INDEX_X], P[P_L_INDEX_Y]
    ilix, iliy = 1.0 / lix, 1.0 / liy
    E = (P[P_TISSUE_GAMMA1], P[P_TISSUE_GAMMA2], P[P_TISSUE_GAMMA3], P[P_TISSUE_C2],
         P[P_TISSUE_C3], P[P_N1], P[P_N2], P[P_N3], P[P_ENV_K], P[P_ENV_C])
    env = int(P[P_ENVIRONMENT])
    geometry = int(P[P_GEOMETRY])
    sx, sy = P[P_SURFACE_X], P[P_SURFACE_Y]
    ux, uy = P[P_NORMAL_X], P[P_NORMAL_Y]
    lcx, lcy, lr = P[P_LIMB_CX], P[P_LIMB_CY], P[P_LIMB_R]
    human_free = P[P_HUMAN_FREE] != 0.0
    inv_mh = 1.0 / P[P_HUMAN_MASS] if human_free else 0.0
    strategy = int(P[P_STRATEGY])
    compensate = P[P_COMPENSATOR] != 0.0
    stop_force2 = P[P_SAFE_STOP_FORCE] * P[P_SAFE_STOP_FORCE]   # compare |F̂|², no sqrt
    stop_from, free_end = P[P_SAFE_STOP_ARMED_FROM], P[P_FREE_MOTION_END]
    exact_view = P[P_CTRL_EXACT] != 0.0
    resolution = P[P_ENCODER_RESOLUTION]
    fric_c, fric_v = P[P_FRICTION_COULOMB], P[P_FRICTION_VISCOUS]
    delay = int(P[P_DELAY])
    wmax, reach2 = P[P_MAX_JOINT_SPEED], P[P_REACH] * P[P_REACH]
    residual = int(P[P_OBSERVER]) == _RESIDUAL
    bounded = strategy == _BOUNDED
    ko1, ko2 = P[P_KO_1], P[P_KO_2]
    c_on, c_off, lam = P[P_CONTACT_ON], P[P_CONTACT_OFF], P[P_SINGULAR_FLOOR]
    m_eps, fit_window = P[P_MODEL_UNCERTAINTY], P[P_FIT_WINDOW]
    t_react, v_ret = P[P_REACTION_TIME], P[P_RETREAT_SPEED]
    clearance, t_brake = P[P_RETREAT_CLEARANCE], P[P_RETREAT_BRAKE_TIME]
    r_cap = P[P_MAX_RETREAT]
    monitor = residual or bounded
    l_lim = min(lix, liy)
    if state.shape[0] > 0 and (state.shape[0] != N_STATE + 2 * (delay + 1)
                               or state[X_STEP] < 0 or state[X_STEP] > n):
        raise ValueError("run_steps: state is not a snapshot of this run (length, step)")
    if state.shape[0] == 0 and k_stop <= n:
        raise ValueError("run_steps: pausing needs a state array (state_size)")
    k0 = int(state[X_STEP]) if state.shape[0] > 0 else 0
    # The loop state: the record of slots.STATE_DTYPE over a working copy of the snapshot, or
    # of the declared start values (slots.STATE_INITIAL); the torque delay buffer after it.
    mem = np.zeros(N_STATE + 2 * (delay + 1))
    if k0 > 0:                      # resume: the loop state of the snapshot
        mem[:] = state
    else:
        mem[:N_STATE] = slots.STATE_INITIAL
    st = mem[:N_STATE].view(slots.STATE_DTYPE)[0]
    tau_buf = mem[N_STATE:].reshape((delay + 1, 2))
    if k0 == 0:                     # the start pose, at rest
        st.th1, st.th2 = P[P_THETA1_0], P[P_THETA2_0]
        st.s1, st.c1 = math.sin(st.th1), math.cos(st.th1)
        st.s2, st.c2 = math.sin(st.th2), math.cos(st.th2)
        st.x, st.y = pose_sc(st.s1, st.c1, st.s2, st.c2, C)[:2]
        st.xh, st.yh = st.x, st.y   # observer x̂(0) = x(0)
        st.pen, st.link, st.s_on, st.qx, st.qy, st.nx, st.ny = arm_contact(
            geometry, st.x, st.y, st.s1, st.c1, st.s2, st.c2, C, sx, sy, ux, uy, lcx, lcy, lr,
            st.shift)
        # the environment at rest at the start penetration: relaxed branches
        if st.pen > 0.0:
            st.F = environment_force(env, 0.0, 0.0, st.pen, st.pen, dt, E)[0]
        st.fnx, st.fny = ux, uy
        st.last = n
        if k_stop == STOP_AT_CONTACT and st.pen > 0.0:
            k_stop = 0              # the start pose penetrates: F(0) already reads the law
    paused = False
    pause_k = 0
    for k in range(k0, n + 1):
        t = k * dt
        if k == k_stop:
            paused = True
            pause_k = k
            break
        # Heun's predictor angles depend only on the step-start state: their sin/cos can be
        # evaluated while the controller runs.
        pth1 = st.th1 + dt * st.w1
        pth2 = st.th2 + dt * st.w2
        ps1, pc1 = math.sin(pth1), math.cos(pth1)
        ps2, pc2 = math.sin(pth2), math.cos(pth2)
        (st.x, st.y, j11, j12, j21, j22, m11, m12, m22, h, gr1,
         gr2) = pose_sc(st.s1, st.c1, st.s2, st.c2, C)
        if k > 0:
            # contact: penetration at the start and the end of the step just taken
            pen1, st.link, st.s_on, st.qx, st.qy, st.nx, st.ny = arm_contact(
                geometry, st.x, st.y, st.s1, st.c1, st.s2, st.c2, C, sx, sy, ux, uy, lcx, lcy,
                lr, st.shift)
            if pen1 > 0.0 and k_stop == STOP_AT_CONTACT:
                # the first force is next: pause at the top of step k (what step k changed
                # so far, the pose and the contact geometry, it recomputes on resuming)
                paused = True
                pause_k = k
                break
            if pen1 > 0.0 or st.pen > 0.0:
                st.F, st.f2, st.f3 = environment_force(env, st.f2, st.f3, st.pen, pen1, dt, E)
            st.pen = pen1
        n11, n12, n22 = inverse_sym2(m11, m12, m22)                   # M⁻¹ of the plant
        st.vx, st.vy = jacobian_apply(j11, j12, j21, j22, st.w1, st.w2)
        # what the controller sees: measured angles through its model of the arm
        if exact_view:
            xm, ym, jm11, jm12, jm21, jm22 = st.x, st.y, j11, j12, j21, j22
            mn11, mn12, mn22, hm, gm1, gm2 = n11, n12, n22, h, gr1, gr2
            mm11, mm12, mm22 = m11, m12, m22
        else:
            t1m, t2m = encoder_reading(st.th1, st.th2, encoder_noise, k, resolution)
            (xm, ym, jm11, jm12, jm21, jm22, mm11, mm12, mm22, hm, gm1,
             gm2) = pose_sc(math.sin(t1m), math.cos(t1m), math.sin(t2m), math.cos(t2m), Cc)
            mn11, mn12, mn22 = inverse_sym2(mm11, mm12, mm22)
        a11, a12, a22 = project_inverse_inertia(mn11, mn12, mn22, jm11, jm12, jm21, jm22)
        a11, a12, a22 = regularise(a11, a12, a22, alpha)             # eq. 27
        deta = a11 * a22 - a12 * a12
        if not deta > 1e-12 * (a11 * a11 + a22 * a22 + 1e-300):
            st.status = SINGULAR
            st.reason = REASON_SINGULAR
            st.last = k
            break
        l11, l12, l22 = inverse_sym2(a11, a12, a22)                  # M̄
        # observer outputs: the paper's (eq. 15) or the residual observer's (§9.1)
        if residual:
            pg1, pg2 = generalized_momentum(mm11, mm12, mm22, st.w1, st.w2)
            if k == 0:
                st.p01 = pg1
                st.p02 = pg2
            ro1, ro2 = residual_output(pg1, pg2, st.p01, st.p02, st.oi1, st.oi2, ko1, ko2)
            st.rr1, st.rr2 = model_corrected_residual(ro1, ro2, st.fs1, st.fs2, st.tf1, st.tf2,
                                                      m_eps)
            st.was_detected = st.detected
            st.detected = contact_monitor(st.detected, st.rr1, st.rr2, c_on, c_off)
            st.hx1, st.hx2 = lag_free_impulse(st.hh1, st.hh2, st.rr1, st.rr2, ko1, ko2,
                                              st.detected)
            lhx, lhy = floored_transpose_solve(jm11, jm12, jm21, jm22, lam, st.hx1, st.hx2)
            fhx, fhy = floored_transpose_solve(jm11, jm12, jm21, jm22, lam, st.rr1, st.rr2)
        else:
            lhx, lhy, fhx, fhy = observer_outputs(l11, l12, l22, xm, ym, st.xh, st.yh, st.ix,
                                                  st.iy, k1x, k1y)
            if bounded:   # the paper's estimates in joint space, lag-corrected by eq. 17
                st.rr1, st.rr2 = jacobian_transpose_apply(jm11, jm12, jm21, jm22, fhx, fhy)
                lfx, lfy = lag_corrected_momentum(lhx, lhy, fhx, fhy, k1x, k1y, k2x, k2y)
                st.hx1, st.hx2 = jacobian_transpose_apply(jm11, jm12, jm21, jm22, lfx, lfy)
                st.was_detected = st.detected
                st.detected = contact_monitor(st.detected, st.rr1, st.rr2, c_on, c_off)
        if monitor and not st.detected and st.rr1 * st.rr1 + st.rr2 * st.rr2 < c_off * c_off:
            st.xq = xm
            st.yq = ym
        if monitor and st.detected and not st.was_detected:
            st.xqd = st.xq
            st.yqd = st.yq
            st.vdx, st.vdy = jacobian_apply(jm11, jm12, jm21, jm22, st.w1, st.w2)
            st.wx, st.wy = retreat_direction(st.vdx, st.vdy, fhx, fhy)
            if not st.detected_ever:
                st.detected_ever = True
                st.detect_t = t
        # the strategy: the adjustment loop (eq. 18) or the bounded trigger (§9.2)
        rax = 0.0
        ray = 0.0
        engaged = False
        comp_on = compensate
        if strategy == _ADJUST:
            rax, ray, engaged = adjustment_rate(a11, a12, a22, lhx, lhy, lix, liy)
            st.peak_abs_lhx = max(st.peak_abs_lhx, abs(lhx))
            st.peak_abs_lhy = max(st.peak_abs_lhy, abs(lhy))
        elif bounded:
            comp_on = compensate and not st.detected_ever
            depth = retreat_length(xm, ym, st.xqd, st.yqd, st.wx, st.wy, 0.0, r_cap)
            st.bound, st.horizon = momentum_bound(
                inverse_transpose_bound(jm11, jm12, jm21, jm22, lam), st.hx1, st.hx2, st.rr1,
                st.rr2, depth, t_react, v_ret)
            if st.detected and st.bound > st.peak_detected_bound:
                st.peak_detected_bound = st.bound
            if st.detected and not st.triggered and st.bound >= l_lim:
                st.triggered = True
                st.bounded_t = t
                st.xtr = xm                       # the setpoint restarts at the arm, ∫e
                st.ytr = ym                       # takes over K_d e (p_ref continuous)
                xo, yo, _vo, _wo, _io = desired_from(t, seg, int(st.iseg))
                eox, eoy = tracking_error(xo, yo, st.xadj, st.yadj, xm, ym)
                st.iex, st.iey = integral_handover(st.iex, st.iey, eox, eoy, kdx, kdy, kpx,
                                                   kpy)
                st.goal = retreat_length(xm, ym, st.xqd, st.yqd, st.wx, st.wy, clearance,
                                         r_cap)
        if st.frozen:
            xd, yd, vxd, vyd = st.fzx, st.fzy, 0.0, 0.0
        elif st.triggered:                        # the bounded retreat (§9.3)
            st.goal = retreat_goal(st.sr, st.goal, st.detected, clearance, r_cap)
            st.dsr = retreat_rate(st.sr, st.goal, v_ret, t_brake)
            xd, yd = st.xtr + st.wx * st.sr, st.ytr + st.wy * st.sr
            vxd, vyd = st.wx * st.dsr, st.wy * st.dsr
        else:
            xd, yd, vxd, vyd, st.iseg = desired_from(t, seg, int(st.iseg))
        st.ex, st.ey = tracking_error(xd, yd, st.xadj, st.yadj, xm, ym)
        vrx, vry = reference_velocity(vxd, vyd, rax, ray, st.ex, st.ey, st.iex, st.iey, kdx,
                                      kdy, kpx, kpy)
        px, py = momentum_reference(l11, l12, l22, vrx, vry, lhx, lhy, comp_on)
        u1, u2 = jacobian_transpose_apply(jm11, jm12, jm21, jm22, px, py)   # Jᵀ p_ref
        if k == 0:
            st.z1 = u1                            # τ_ref(0) = 0
            st.z2 = u2
        tr1, tr2 = pseudo_derivative(u1, u2, st.z1, st.z2, gc)
        dk1, dk2 = dkinetic_dtheta_sc(hm, st.w1, st.w2)
        tau1, tau2 = compensator_torque(tr1, tr2, dk1, dk2, gm1, gm2)
        tc1 = tau1                                # commanded (what the residual observer uses)
        tc2 = tau2
        tau1, tau2 = applied_torque(tau1, tau2, tau_buf, k, delay, torque_noise)
        # the environment's load: at the contact point, in the joints, at the end effector
        fcon_x, fcon_y, te1, te2, fx, fy = contact_load(
            geometry, st.F, st.nx, st.ny, st.link, st.s_on, st.s1, st.c1, st.s2, st.c2, C, j11,
            j12, j21, j22)
        _figures_of_merit(st, t, free_end, lhx, lhy, fhx, fhy, ilix, iliy, engaged, bounded)
        if k == st.next_rec:
            st.next_rec += stride
            if residual or bounded:
                tau_hat1, tau_hat2 = st.rr1, st.rr2
            else:
                tau_hat1, tau_hat2 = jacobian_transpose_apply(jm11, jm12, jm21, jm22, fhx, fhy)
            _record(st, rec, t, xd, yd, fx, fy, lhx, lhy, fhx, fhy, tau1, tau2, fcon_x, fcon_y,
                    te1, te2, tau_hat1, tau_hat2)
        if k == n:
            break
        # safe-stop baseline: freeze the setpoint where the robot is (docs/model.md §4)
        if (strategy == _SAFE_STOP and not st.frozen and t >= stop_from
                and fhx * fhx + fhy * fhy > stop_force2):
            st.frozen = True
            st.fzx = xm
            st.fzy = ym
            st.stop_t = t
        # ---- advance one step: the arm (Heun), then the controller's and observer's states
        ta1 = tau1
        ta2 = tau2
        if geometry != PLANE:                     # the link contact's torque, held
            ta1 += te1
            ta2 += te2
        if fric_c != 0.0 or fric_v != 0.0:        # joint friction of the plant, held
            fr1, fr2 = friction_torque(st.w1, st.w2, fric_c, fric_v)
            ta1 -= fr1
            ta2 -= fr2
        pfx = fx if geometry == PLANE else 0.0
        pfy = fy if geometry == PLANE else 0.0
        acc1, acc2 = joint_acceleration_pose(n11, n12, n22, j11, j12, j21, j22, h, gr1, gr2,
                                             st.w1, st.w2, ta1, ta2, pfx, pfy)
        st.th1, st.th2, st.w1, st.w2 = heun_step_sc(st.th1, st.th2, st.w1, st.w2, acc1, acc2,
                                                    ps1, pc1, ps2, pc2, ta1, ta2, pfx, pfy, dt, C)
        # NaN fails both comparisons; a non-finite θ implies a non-finite θ' here
        if not (abs(st.w1) <= wmax and abs(st.w2) <= wmax):
            st.status = DIVERGED
            st.reason = (REASON_JOINT_SPEED if math.isfinite(st.w1) and math.isfinite(st.w2)
                         else REASON_NON_FINITE)
            st.last = k + 1
            break
        st.s1, st.c1 = math.sin(st.th1), math.cos(st.th1)
        st.s2, st.c2 = math.sin(st.th2), math.cos(st.th2)
        if st.flip_armed:
            if st.s2 * st.flip_sign < -ELBOW_FLIP_SIN:
                st.status = DIVERGED
                st.reason = REASON_ELBOW_FLIP
                st.last = k + 1
                break
        elif abs(st.s2) > ELBOW_FLIP_SIN:
            st.flip_armed = True
            st.flip_sign = 1.0 if st.s2 > 0.0 else -1.0
        if residual:
            oq1, oq2 = residual_rate(tc1, tc2, dk1, dk2, gm1, gm2, ro1, ro2)
            st.oi1 += dt * oq1
            st.oi2 += dt * oq2
            if not st.detected:                   # the free-motion fit r ≈ ε̂ τ_f
                fw = dt * fit_weight(st.rr1, st.rr2, c_on, c_off)
                fq1, fq2 = model_scale_rates(st.fs1, st.fs2, ro1, ro2, st.tf1, st.tf2,
                                             fit_window)
                st.fs1 += fw * fq1
                st.fs2 += fw * fq2
            if st.detected:                       # integrate only in contact (§9.1)
                st.hh1 += dt * st.rr1
                st.hh2 += dt * st.rr2
        else:
            xhd, yhd, exo, eyo = observer_rates(a11, a12, a22, px, py, xm, ym, st.xh, st.yh,
                                                st.ix, st.iy, k1x, k1y, k2x, k2y)
            st.xh += dt * xhd
            st.yh += dt * yhd
            st.ix += dt * exo
            st.iy += dt * eyo
        if monitor:                               # after the fit: it pairs r and τ_f at t_k
            ft1, ft2 = torque_filter_rate(st.tf1, st.tf2, tc1, tc2, ko1, ko2)
            st.tf1 += dt * ft1
            st.tf2 += dt * ft2
            if st.triggered:
                st.sr += dt * st.dsr
        st.z1 += dt * tr1
        st.z2 += dt * tr2
        st.iex += dt * st.ex
        st.iey += dt * st.ey
        st.xadj += dt * rax
        st.yadj += dt * ray
        st.Lx += dt * fx
        st.Ly += dt * fy
        st.Lcx += dt * fcon_x
        st.Lcy += dt * fcon_y
        if human_free:
            st.shift, st.vh = free_human_step(st.shift, st.vh, st.F, st.nx, st.ny, ux, uy,
                                              inv_mh, dt)
        sdx = xd - st.xadj
        sdy = yd - st.yadj
        if sdx * sdx + sdy * sdy > reach2:
            st.status = DIVERGED
            st.reason = REASON_WORKSPACE
            st.last = k + 1
            break
    if paused:
        st.step = pause_k
        state[:] = mem
        return PAUSED, pause_k
    _summarise(st, summ, dt, bounded)
    return int(st.status), int(st.last)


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
    (through module attributes too), so a new block function can never be left out; and every
    momsafe module whose attributes the compiled code reads (numba freezes them in: the slot
    tables' state record and start values)."""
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
                if v.__name__.startswith("momsafe_cli."):
                    modules[v.__name__] = v
                todo.extend(a for a in (getattr(v, n, None) for n in names)
                            if isinstance(a, CPUDispatcher))
            elif isinstance(v, CPUDispatcher):
                todo.append(v)
    modules.pop(own)
    return tuple(modules[m] for m in sorted(modules))


_stamp_with_dependencies(run_closed_loop, _dependencies(run_closed_loop))
_stamp_with_dependencies(run_steps, _dependencies(run_steps))
