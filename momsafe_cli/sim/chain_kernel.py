"""The closed loop over a generic serial chain: one numba loop composing the n-joint blocks
(docs/model.md §12).

The same loop as the closed-form 2R kernel (:mod:`momsafe_cli.sim.kernel`, docs/model.md §7.1)
over any arm read from its URDF (:mod:`momsafe_cli.robot.chain`) and an m-axis task (m = 2:
the planar 2R's plane; m = 3: a spatial arm's tool point): a digital controller at the step dt
with zero-order hold; the arm advanced by Heun's method with τ and the environment's force held
over the step (a plane contact's force held in task space and mapped by the Jacobian of each
evaluation, as the 2R does), the controller's and observer's states by forward Euler, the
tissue by its own step (``environment_force``).  Each step is a sequence of block calls: the
chain's pose, M, h, g, Cᵀq̇ and tool Jacobian (:mod:`momsafe_cli.robot.chain`), the task-space
quantities (:mod:`momsafe_cli.control.task`), the controller, observers, monitor and
strategies over vectors (:mod:`momsafe_cli.control.vector`), the environment's force
(:mod:`momsafe_cli.sim.environment`) and the desired path (:mod:`momsafe_cli.sim.scenario`).

The layouts are the tables of :mod:`momsafe_cli.sim.slots` at the robot's dimensions
(:class:`~momsafe_cli.sim.slots.Dims`): the packed parameters ``P``, the record ``rec``, the
summary ``summ`` and the loop state ``st``, each read through the start of every slot
(:func:`~momsafe_cli.sim.slots.offsets`, passed in as arrays; the slot's position in its table
is a module constant here).  The state is one flat float array in the declared order, each
vector slot a view of it, so nothing is allocated per step.

What the generic loop does not do yet (:func:`momsafe_cli.sim.chain_run.check_supported`
refuses it with one line): the non-idealities (encoder, delay, torque noise, friction, model
error), a free human, the 2R's circle (limb) geometry and pausing at a snapshot.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from momsafe_cli.control import task, vector
from momsafe_cli.control.bounded import retreat_goal, retreat_rate
from momsafe_cli.control.residual import FIT_FLOOR, model_scale
from momsafe_cli.control.task import make_task_workspace
from momsafe_cli.errors import ParameterError
from momsafe_cli.robot.chain import (
    bias_torque,
    cholesky,
    cholesky_solve,
    coriolis_transpose,
    gravity_torque,
    mass_matrix,
    point_jacobian,
    point_position,
    update_pose,
)
from momsafe_cli.sim import chain_run, slots
from momsafe_cli.sim.contact import CAPSULE
from momsafe_cli.sim.contact3d import capsule_contact
from momsafe_cli.sim.environment import environment_force
from momsafe_cli.sim.scenario import desired_from, desired_from3
from momsafe_cli.sim.slots import (
    CHAIN_PARAM_SLOTS,
    CHAIN_SUMMARY_SLOTS,
    JOINTS,
    OBSERVER_CODES,
    SIGNAL_SLOTS,
    STATE_SLOTS,
    STRATEGY_CODES,
    TASK,
    slot_index,
)

OK = 0
DIVERGED = 1
SINGULAR = 2
REASON_NON_FINITE = 1
REASON_JOINT_SPEED = 2
REASON_WORKSPACE = 3
REASON_SINGULAR = 5

_ADJUST = STRATEGY_CODES["adjust"]
_SAFE_STOP = STRATEGY_CODES["safe-stop"]
_BOUNDED = STRATEGY_CODES["bounded"]
_RESIDUAL = OBSERVER_CODES["residual"]


def _pi(name, width=1):
    return slot_index(CHAIN_PARAM_SLOTS, name, width)


def _xi(name, width=1):
    return slot_index(STATE_SLOTS, name, width)


def _ri(name):
    return next(k for k, s in enumerate(SIGNAL_SLOTS) if s.name == name)


def _si(name):
    return next(k for k, s in enumerate(CHAIN_SUMMARY_SLOTS) if s.name == name)


# positions of the slots in their tables (numba compiles module-level integers in)
PI_KP, PI_KD, PI_K1, PI_K2 = (_pi(f"{g}_{{}}", TASK) for g in ("kp", "kd", "k1", "k2"))
PI_GC, PI_ALPHA = _pi("gc"), _pi("alpha")
PI_L_INDEX = _pi("L_index_{}", TASK)
PI_TISSUE = _pi("tissue_gamma1")          # the tissue's five, then n1, n2, n3: consecutive
PI_N1 = _pi("n1")
PI_SURFACE_X, PI_SURFACE_Y = _pi("surface_x"), _pi("surface_y")
PI_STRATEGY, PI_COMPENSATOR = _pi("strategy"), _pi("compensator")
PI_STOP_FORCE, PI_STOP_FROM = _pi("safe_stop_force"), _pi("safe_stop_armed_from")
PI_FREE_END = _pi("free_motion_end")
PI_THETA0 = _pi("theta{}_0", JOINTS)
PI_NORMAL = _pi("normal_{}", TASK)
PI_ENVIRONMENT, PI_ENV_K, PI_ENV_C = _pi("environment"), _pi("env_k"), _pi("env_c")
PI_MAX_JOINT_SPEED, PI_REACH = _pi("max_joint_speed"), _pi("reach")
PI_OBSERVER, PI_KO = _pi("observer"), _pi("ko_{}", JOINTS)
PI_CONTACT_ON, PI_CONTACT_OFF = _pi("contact_on"), _pi("contact_off")
PI_MODEL_UNCERTAINTY, PI_FIT_WINDOW = _pi("model_uncertainty"), _pi("fit_window")
PI_SINGULAR_FLOOR, PI_REACTION_TIME = _pi("singular_floor"), _pi("reaction_time")
PI_RETREAT_SPEED, PI_RETREAT_CLEARANCE = _pi("retreat_speed"), _pi("retreat_clearance")
PI_RETREAT_BRAKE_TIME, PI_MAX_RETREAT = _pi("retreat_brake_time"), _pi("max_retreat")
PI_GEOMETRY, PI_LIMB_R = _pi("geometry"), _pi("limb_r")
PI_LIMB_A, PI_LIMB_B = _pi("limb_a{}", TASK), _pi("limb_b{}", TASK)
PI_CONTROL = _pi("control")
PI_POSTURE, PI_KQ, PI_DQ = _pi("posture"), _pi("kq_{}", JOINTS), _pi("dq_{}", JOINTS)

XI_TH, XI_W = _xi("th{}", JOINTS), _xi("w{}", JOINTS)
XI_X, XI_XH, XI_IX, XI_IE, XI_XADJ = (_xi(n, TASK) for n in ("{}", "{}h", "i{}", "ie{}",
                                                             "{}adj"))
XI_Z = _xi("z{}", JOINTS)
XI_F2, XI_F3, XI_SHIFT = _xi("f2"), _xi("f3"), _xi("shift")
XI_P0, XI_OI, XI_HH, XI_RR, XI_HX, XI_TF = (_xi(n, JOINTS) for n in ("p0{}", "oi{}", "hh{}",
                                                                     "rr{}", "hx{}", "tf{}"))
XI_FS = _xi("fs{}", 2)
XI_XQ, XI_XQD, XI_VD, XI_XTR, XI_WR = (_xi(n, TASK) for n in ("{}q", "{}qd", "vd{}", "{}tr",
                                                              "w{}"))
XI_SR, XI_DSR, XI_GOAL, XI_BOUND, XI_HORIZON = (_xi(n) for n in ("sr", "dsr", "goal", "bound",
                                                                 "horizon"))
XI_PEN, XI_F = _xi("pen"), _xi("F")
XI_Q, XI_N, XI_L, XI_LC, XI_FZ = (_xi(n, TASK) for n in ("q{}", "n{}", "L{}", "Lc{}", "fz{}"))
XI_FREE_SS, XI_FREE_MAX, XI_PEAK_L, XI_PEAK_LEXT = (_xi(n) for n in (
    "free_ss", "free_max", "peak_L", "peak_Lext"))
XI_PEAK_LC = _xi("peak_lc{}", TASK)
XI_PEAK_LH_C, XI_FREE_PEAK_LH, XI_FREE_PEAK_FH = (_xi(n) for n in (
    "peak_Lh_c", "free_peak_Lh", "free_peak_Fh"))
XI_ADJUST_T, XI_PEAK_F, XI_OBS_SS, XI_OBS_PEAK, XI_FIRST_CONTACT = (_xi(n) for n in (
    "adjust_t", "peak_F", "obs_ss", "obs_peak", "first_contact"))
XI_FC, XI_FN = _xi("fc{}", TASK), _xi("fn{}", TASK)
XI_RETREAT, XI_STOP_T, XI_BOUNDED_T, XI_DETECT_T, XI_PEAK_BOUND, XI_PEAK_RATIO = (
    _xi(n) for n in ("retreat", "stop_t", "bounded_t", "detect_t", "peak_bound", "peak_ratio"))
XI_E, XI_V, XI_PEAK_ABS_LH = (_xi(n, TASK) for n in ("e{}", "v{}", "peak_abs_lh{}"))
XI_PEAK_DETECTED_BOUND = _xi("peak_detected_bound")
XI_ISEG, XI_N_FREE, XI_STATUS, XI_REASON, XI_LAST, XI_NEXT_REC, XI_ROW = (_xi(n) for n in (
    "iseg", "n_free", "status", "reason", "last", "next_rec", "row"))
XI_DETECTED, XI_WAS_DETECTED, XI_DETECTED_EVER, XI_TRIGGERED, XI_FROZEN = (_xi(n) for n in (
    "detected", "was_detected", "detected_ever", "triggered", "frozen"))
XI_ENGAGED_SEEN, XI_IN_CONTACT_SEEN = _xi("engaged_seen"), _xi("in_contact_seen")

RI_T, RI_THETA, RI_DTHETA, RI_X, RI_X_D, RI_X_ADJ = (_ri(n) for n in (
    "t", "theta", "dtheta", "x", "x_d", "x_adj"))
RI_F_EXT, RI_L_EXT, RI_L_HAT, RI_F_HAT, RI_TAU, RI_DX, RI_DELTA = (_ri(n) for n in (
    "F_ext", "L_ext", "L_hat", "F_hat", "tau", "dx", "delta"))
RI_CONTACT_POINT, RI_F_CONTACT, RI_TAU_EXT, RI_L_CONTACT, RI_HUMAN_SHIFT = (_ri(n) for n in (
    "contact_point", "F_contact", "tau_ext", "L_contact", "human_shift"))
RI_TAU_HAT, RI_L_BOUND = _ri("tau_hat"), _ri("L_bound")

SI_NAMES = ("free_rms_mm", "free_max_mm", "peak_L", "peak_Lhat_contact", "adjust_t", "peak_F",
            "final_F", "final_{}_mm", "obs_rms", "free_peak_Lhat", "steady_err_mm",
            "first_contact_t", "safe_stop_t", "obs_peak", "peak_ratio", "final_speed",
            "peak_Lhat", "free_peak_Fhat", "peak_L_ext", "peak_Lc_{}", "max_retreat_mm",
            "final_joint_speed", "diverge_reason", "end_t", "human_velocity", "bounded_t",
            "detect_t", "peak_bound", "effective_mass_kg")
assert SI_NAMES == tuple(s.name for s in CHAIN_SUMMARY_SLOTS), "summary slots changed: update here"
SI_EFFECTIVE_MASS = _si("effective_mass_kg")


@njit(cache=True, nogil=True)
def _dynamics(model, ws, q, qd, J3, tool_body, tool_point, p3, M, L, hb, g, dk):
    """The pose's quantities the step needs: the tool point p3 [m] and its Jacobian J3
    (3, n), M and its Cholesky factor L, h = C q̇ + g, g and ∂K/∂q = Cᵀq̇ [N*m].  Returns
    False where M is not positive definite."""
    update_pose(model, q, ws)
    point_position(ws, tool_body, tool_point, p3)
    point_jacobian(model, ws, tool_body, p3, J3)
    mass_matrix(model, ws, M)
    bias_torque(model, ws, qd, hb)
    gravity_torque(model, ws, g)
    coriolis_transpose(model, ws, qd, dk)
    return cholesky(M, L)


@njit(cache=True, nogil=True)
def _plant(model, ws, q, qd, J3, tool_body, tool_point, p3, M, L, hb):
    """What Heun's second evaluation needs at (q, q̇): the tool's J3, M's factor L and h
    (:func:`_dynamics` without g and Cᵀq̇, which only the controller reads).  Returns False
    where M is not positive definite."""
    update_pose(model, q, ws)
    point_position(ws, tool_body, tool_point, p3)
    point_jacobian(model, ws, tool_body, p3, J3)
    mass_matrix(model, ws, M)
    bias_torque(model, ws, qd, hb)
    return cholesky(M, L)


@njit(cache=True, nogil=True)
def _acceleration(L, hb, tau, J, f, out):
    """q̈ = M⁻¹ (τ + Jᵀ f − h) [rad/s^2] into ``out`` from M's factor L, h [N*m], τ [N*m] and
    a task force f [N] on the point of Jacobian J (m, n)."""
    task.jacobian_transpose_apply(J, f, out)
    for i in range(out.shape[0]):
        out[i] += tau[i] - hb[i]
    cholesky_solve(L, out, out)


@njit(cache=True, nogil=True)
def _sq(v):
    s = 0.0
    for i in range(v.shape[0]):
        s += v[i] * v[i]
    return s


@njit(cache=True, nogil=True)
def _desired(t, seg, iseg, xd, vd):
    """x_d [m] and x_d' [m/s] into ``xd``, ``vd`` at t [s] (the planar or spatial path of
    :func:`~momsafe_cli.sim.scenario.desired_from`, ``desired_from3``); returns the next
    segment index."""
    if xd.shape[0] == 3:
        x, y, z, vx, vy, vz, iseg = desired_from3(t, seg, iseg)
        xd[0], xd[1], xd[2], vd[0], vd[1], vd[2] = x, y, z, vx, vy, vz
        return iseg
    x, y, vx, vy, iseg = desired_from(t, seg, iseg)
    xd[0], xd[1], vd[0], vd[1] = x, y, vx, vy
    return iseg


@njit(cache=True, nogil=True)
def run_chain_steps(model, ws, tw, tool_body, tool_point, m, P, po, seg, n, dt, stride, rec, ro,
                    summ, so, st, xo):
    """Run steps 0..n of dt [s] of the closed loop over the chain ``model``; write every
    ``stride``-th sample into ``rec`` and the figures into ``summ``.

    Parameters
    ----------
    model : tuple
        :attr:`~momsafe_cli.robot.chain.ChainParams.arrays` (n_j joints).
    ws, tw : tuple
        The chain's and the task's workspaces (:func:`~momsafe_cli.robot.chain.make_workspace`,
        :func:`~momsafe_cli.control.task.make_task_workspace` at (n_j, m)).
    tool_body : int
        Body of the controlled point (-1: the base).
    tool_point : numpy.ndarray
        The point in that body's frame [m], (3,).
    m : int
        Task axes [-]: the first m rows of the point's Jacobian (2: the planar 2R's plane).
    P, po : numpy.ndarray
        Packed parameters (:data:`~momsafe_cli.sim.slots.PARAM_SLOTS` at (n_j, m)) [SI;
        tissue in the Table I system] and the start of each slot [-].
    seg : numpy.ndarray
        Segment table of the desired path [s, m].
    n : int
        Steps [-].
    dt : float
        Control and integration step [s].
    stride : int
        Record every ``stride``-th step [-].
    rec, ro : numpy.ndarray
        Output record (rows of :data:`~momsafe_cli.sim.slots.SIGNAL_SLOTS` at (n_j, m),
        n // stride + 1 columns) and the first row of each signal [-].
    summ, so : numpy.ndarray
        Output summary and the index of each summary slot [-].
    st, xo : numpy.ndarray
        Loop state (:data:`~momsafe_cli.sim.slots.STATE_SLOTS` at (n_j, m), the declared
        start values; left holding the final state) and the start of each slot [-].

    Returns
    -------
    status, step : int
        :data:`OK`, :data:`DIVERGED` or :data:`SINGULAR` at ``step``.
    """
    nj = model[0].shape[0]
    # parameters
    kp, kd = P[po[PI_KP]:po[PI_KP] + m], P[po[PI_KD]:po[PI_KD] + m]
    k1, k2 = P[po[PI_K1]:po[PI_K1] + m], P[po[PI_K2]:po[PI_K2] + m]
    gc, alpha = P[po[PI_GC]], P[po[PI_ALPHA]]
    li = P[po[PI_L_INDEX]:po[PI_L_INDEX] + m]
    it = po[PI_TISSUE]
    inn = po[PI_N1]
    E = (P[it], P[it + 1], P[it + 2], P[it + 3], P[it + 4], P[inn], P[inn + 1], P[inn + 2],
         P[po[PI_ENV_K]], P[po[PI_ENV_C]])
    env = int(P[po[PI_ENVIRONMENT]])
    u = P[po[PI_NORMAL]:po[PI_NORMAL] + m]
    surf = np.zeros(m)
    surf[0], surf[1] = P[po[PI_SURFACE_X]], P[po[PI_SURFACE_Y]]
    strategy = int(P[po[PI_STRATEGY]])
    compensate = P[po[PI_COMPENSATOR]] != 0.0
    stop_force2 = P[po[PI_STOP_FORCE]] * P[po[PI_STOP_FORCE]]
    stop_from, free_end = P[po[PI_STOP_FROM]], P[po[PI_FREE_END]]
    wmax, reach2 = P[po[PI_MAX_JOINT_SPEED]], P[po[PI_REACH]] * P[po[PI_REACH]]
    residual = int(P[po[PI_OBSERVER]]) == _RESIDUAL
    bounded = strategy == _BOUNDED
    ko = P[po[PI_KO]:po[PI_KO] + nj]
    c_on, c_off = P[po[PI_CONTACT_ON]], P[po[PI_CONTACT_OFF]]
    lam = P[po[PI_SINGULAR_FLOOR]]
    m_eps, fit_window = P[po[PI_MODEL_UNCERTAINTY]], P[po[PI_FIT_WINDOW]]
    t_react, v_ret = P[po[PI_REACTION_TIME]], P[po[PI_RETREAT_SPEED]]
    clearance, t_brake = P[po[PI_RETREAT_CLEARANCE]], P[po[PI_RETREAT_BRAKE_TIME]]
    r_cap = P[po[PI_MAX_RETREAT]]
    monitor = residual or bounded
    l_lim = li.min()
    capsule = int(P[po[PI_GEOMETRY]]) == CAPSULE
    la, lb = P[po[PI_LIMB_A]:po[PI_LIMB_A] + m], P[po[PI_LIMB_B]:po[PI_LIMB_B] + m]
    lr = P[po[PI_LIMB_R]]
    posture = P[po[PI_POSTURE]] != 0.0
    control = P[po[PI_CONTROL]] != 0.0
    kq, dq = P[po[PI_KQ]:po[PI_KQ] + nj], P[po[PI_DQ]:po[PI_DQ] + nj]
    q0 = P[po[PI_THETA0]:po[PI_THETA0] + nj]
    reg_mode = task.REG_EQ27 if m == 2 else task.REG_FLOOR
    # the state: views of the declared slots
    th, w = st[xo[XI_TH]:xo[XI_TH] + nj], st[xo[XI_W]:xo[XI_W] + nj]
    x, xh, ix = (st[xo[XI_X]:xo[XI_X] + m], st[xo[XI_XH]:xo[XI_XH] + m],
                 st[xo[XI_IX]:xo[XI_IX] + m])
    ie, xadj = st[xo[XI_IE]:xo[XI_IE] + m], st[xo[XI_XADJ]:xo[XI_XADJ] + m]
    z = st[xo[XI_Z]:xo[XI_Z] + nj]
    p0, oi, hh = (st[xo[XI_P0]:xo[XI_P0] + nj], st[xo[XI_OI]:xo[XI_OI] + nj],
                  st[xo[XI_HH]:xo[XI_HH] + nj])
    rr, hx, tf = (st[xo[XI_RR]:xo[XI_RR] + nj], st[xo[XI_HX]:xo[XI_HX] + nj],
                  st[xo[XI_TF]:xo[XI_TF] + nj])
    fs = st[xo[XI_FS]:xo[XI_FS] + 2]
    xq, xqd, vdet = (st[xo[XI_XQ]:xo[XI_XQ] + m], st[xo[XI_XQD]:xo[XI_XQD] + m],
                     st[xo[XI_VD]:xo[XI_VD] + m])
    xtr, wr = st[xo[XI_XTR]:xo[XI_XTR] + m], st[xo[XI_WR]:xo[XI_WR] + m]
    qc, nc = st[xo[XI_Q]:xo[XI_Q] + m], st[xo[XI_N]:xo[XI_N] + m]
    Lx, Lc, fz = (st[xo[XI_L]:xo[XI_L] + m], st[xo[XI_LC]:xo[XI_LC] + m],
                  st[xo[XI_FZ]:xo[XI_FZ] + m])
    peak_lc = st[xo[XI_PEAK_LC]:xo[XI_PEAK_LC] + m]
    fc, fn = st[xo[XI_FC]:xo[XI_FC] + m], st[xo[XI_FN]:xo[XI_FN] + m]
    e, v = st[xo[XI_E]:xo[XI_E] + m], st[xo[XI_V]:xo[XI_V] + m]
    peak_abs_lh = st[xo[XI_PEAK_ABS_LH]:xo[XI_PEAK_ABS_LH] + m]
    oF, of2, of3, open_ = xo[XI_F], xo[XI_F2], xo[XI_F3], xo[XI_PEN]
    osr, odsr, ogoal, obound = xo[XI_SR], xo[XI_DSR], xo[XI_GOAL], xo[XI_BOUND]
    odet, owas, oever = xo[XI_DETECTED], xo[XI_WAS_DETECTED], xo[XI_DETECTED_EVER]
    otrig, ofrozen = xo[XI_TRIGGERED], xo[XI_FROZEN]
    ostatus, oreason, olast, oseg = xo[XI_STATUS], xo[XI_REASON], xo[XI_LAST], xo[XI_ISEG]
    # buffers, allocated once
    J3, J3p = np.zeros((3, nj)), np.zeros((3, nj))
    p3 = np.zeros(3)
    M, Lf = np.zeros((nj, nj)), np.zeros((nj, nj))
    jb = np.zeros((15, nj))                # joint vectors
    hb, g, dk, acc, accp, qp, wp, pg = jb[0], jb[1], jb[2], jb[3], jb[4], jb[5], jb[6], jb[7]
    rres, u_, tref, tau, te, jv, oq = jb[8], jb[9], jb[10], jb[11], jb[12], jb[13], jb[14]
    tau0, tn, un, vn = np.zeros(nj), np.zeros(nj), np.zeros(nj), np.zeros(nj)
    n3, ca, cb, cpt = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    Ar, Mbar = np.zeros((m, m)), np.zeros((m, m))
    tb = np.zeros((15, m))                 # task vectors
    lh, fh, lf, ra, xd, vd, vr, pref = tb[0], tb[1], tb[2], tb[3], tb[4], tb[5], tb[6], tb[7]
    xod, vod, eo, fcon, fext, dxh, dix = tb[8], tb[9], tb[10], tb[11], tb[12], tb[13], tb[14]
    J = J3[:m]
    Jp = J3p[:m]
    # the start pose, at rest
    th[:] = P[po[PI_THETA0]:po[PI_THETA0] + nj]
    _dynamics(model, ws, th, w, J3, tool_body, tool_point, p3, M, Lf, hb, g, dk)
    x[:] = p3[:m]
    xh[:] = x
    nc[:] = u
    st[open_] = _penetration(capsule, x, surf, u, la, lb, lr, st[xo[XI_SHIFT]], qc, nc, ca,
                             cb, cpt)
    if st[open_] > 0.0:
        st[oF] = environment_force(env, 0.0, 0.0, st[open_], st[open_], dt, E)[0]
    fn[:] = u
    st[olast] = n
    for k in range(n + 1):
        t = k * dt
        if not _dynamics(model, ws, th, w, J3, tool_body, tool_point, p3, M, Lf, hb, g, dk):
            st[ostatus] = DIVERGED
            st[oreason] = REASON_NON_FINITE
            st[olast] = k
            break
        x[:] = p3[:m]
        if k > 0:
            pen1 = _penetration(capsule, x, surf, u, la, lb, lr, st[xo[XI_SHIFT]], qc, nc,
                                ca, cb, cpt)
            if pen1 > 0.0 or st[open_] > 0.0:
                F, f2, f3 = environment_force(env, st[of2], st[of3], st[open_], pen1, dt, E)
                st[oF], st[of2], st[of3] = F, f2, f3
            st[open_] = pen1
        task.jacobian_apply(J, w, v)
        ok, lifted = task.operational_inertia(Lf, J, reg_mode, alpha, task.TASK_FLOOR, Ar,
                                              Mbar, tw)
        if not ok:
            st[ostatus] = SINGULAR
            st[oreason] = REASON_SINGULAR
            st[olast] = k
            break
        # observer outputs: the paper's (eq. 15) or the residual observer's (§9.1)
        if residual:
            vector.generalized_momentum(M, w, pg)
            if k == 0:
                p0[:] = pg
            vector.residual_output(pg, p0, oi, ko, rres)
            vector.compensated_residual(rres, model_scale(fs[0], fs[1], m_eps, FIT_FLOOR), tf,
                                        rr)
            st[owas] = st[odet]
            st[odet] = 1.0 if vector.contact_monitor(st[odet] != 0.0, rr, c_on, c_off) else 0.0
            vector.lag_free_impulse(hh, rr, ko, st[odet] != 0.0, hx)
            task.floored_transpose_solve(J, lam, hx, lh, tw)
            task.floored_transpose_solve(J, lam, rr, fh, tw)
        else:
            vector.observer_outputs(Mbar, x, xh, ix, k1, lh, fh)
            if bounded:
                task.jacobian_transpose_apply(J, fh, rr)
                vector.lag_corrected_momentum(lh, fh, k1, k2, lf)
                task.jacobian_transpose_apply(J, lf, hx)
                st[owas] = st[odet]
                st[odet] = 1.0 if vector.contact_monitor(st[odet] != 0.0, rr, c_on,
                                                         c_off) else 0.0
        detected = st[odet] != 0.0
        if monitor and not detected and _sq(rr) < c_off * c_off:
            xq[:] = x
        if monitor and detected and st[owas] == 0.0:
            xqd[:] = xq
            task.jacobian_apply(J, w, vdet)
            vector.retreat_direction(vdet, fh, wr)
            if st[oever] == 0.0:
                st[oever] = 1.0
                st[xo[XI_DETECT_T]] = t
        # the strategy: the adjustment loop (eq. 18) or the bounded trigger (§9.2)
        ra[:] = 0.0
        engaged = False
        comp_on = compensate
        if strategy == _ADJUST:
            engaged = vector.adjustment_rate(Ar, lh, li, ra)
            for i in range(m):
                peak_abs_lh[i] = max(peak_abs_lh[i], abs(lh[i]))
        elif bounded:
            comp_on = compensate and st[oever] == 0.0
            depth = vector.retreat_length(x, xqd, wr, 0.0, r_cap)
            bound, horizon = vector.momentum_bound(
                task.inverse_transpose_bound(J, lam, tw), hx, rr, depth, t_react, v_ret)
            st[obound], st[xo[XI_HORIZON]] = bound, horizon
            if detected and st[obound] > st[xo[XI_PEAK_DETECTED_BOUND]]:
                st[xo[XI_PEAK_DETECTED_BOUND]] = st[obound]
            if detected and st[otrig] == 0.0 and st[obound] >= l_lim:
                st[otrig] = 1.0
                st[xo[XI_BOUNDED_T]] = t
                xtr[:] = x                         # the setpoint restarts at the arm, ∫e
                _desired(t, seg, int(st[oseg]), xod, vod)   # takes over K_d e
                vector.tracking_error(xod, xadj, x, eo)
                vector.integral_handover(ie, eo, kd, kp, ie)
                st[ogoal] = vector.retreat_length(x, xqd, wr, clearance, r_cap)
        if st[ofrozen] != 0.0:
            xd[:] = fz
            vd[:] = 0.0
        elif st[otrig] != 0.0:                  # the bounded retreat (§9.3)
            st[ogoal] = retreat_goal(st[osr], st[ogoal], detected, clearance, r_cap)
            st[odsr] = retreat_rate(st[osr], st[ogoal], v_ret, t_brake)
            for i in range(m):
                xd[i] = xtr[i] + wr[i] * st[osr]
                vd[i] = wr[i] * st[odsr]
        else:
            st[oseg] = _desired(t, seg, int(st[oseg]), xd, vd)
        vector.tracking_error(xd, xadj, x, e)
        vector.reference_velocity(vd, ra, e, ie, kd, kp, vr)
        vector.momentum_reference(Mbar, vr, lh, comp_on, pref)
        task.jacobian_transpose_apply(J, pref, u_)         # Jᵀ p_ref
        if k == 0:
            z[:] = u_                                      # τ_ref(0) = 0
        vector.pseudo_derivative(u_, z, gc, tref)
        vector.compensator_torque(tref, dk, g, tau)
        if posture:                     # the redundant joints held at θ_0 (§11.2)
            task.posture_torque(th, w, q0, kq, dq, tau0)
            task.null_space_torque(J, Mbar, lifted, tau0, tn, tw)
            for i in range(nj):
                tau[i] += tn[i]
        if not control:
            tau[:] = 0.0
        # the environment's load: a plane at the tool point, F = −F u
        for i in range(m):
            fcon[i] = -st[oF] * nc[i]
        fext[:] = fcon
        task.jacobian_transpose_apply(J, fcon, te)
        if st[oF] > 0.0 and st[xo[XI_IN_CONTACT_SEEN]] == 0.0:   # the first contact
            n3[:] = 0.0
            n3[:m] = nc
            summ[so[SI_EFFECTIVE_MASS]] = task.effective_mass(Lf, J3, n3, un, vn)
        _figures_of_merit(st, xo, t, free_end, lh, fh, li, engaged, bounded, x, e, Lx, Lc,
                          peak_lc, fc, fn, nc)
        if k == int(st[xo[XI_NEXT_REC]]):
            st[xo[XI_NEXT_REC]] += stride
            if residual or bounded:
                jv[:] = rr
            else:
                task.jacobian_transpose_apply(J, fh, jv)
            _record(st, xo, rec, ro, t, th, w, x, xd, xadj, fext, Lx, lh, fh, tau, v, qc,
                    fcon, te, Lc, jv)
        if k == n:
            break
        # safe-stop baseline: freeze the setpoint where the robot is (docs/model.md §4)
        if (strategy == _SAFE_STOP and st[ofrozen] == 0.0 and t >= stop_from
                and _sq(fh) > stop_force2):
            st[ofrozen] = 1.0
            fz[:] = x
            st[xo[XI_STOP_T]] = t
        # ---- advance one step: the arm (Heun, τ and the plane's F held), then the states
        _acceleration(Lf, hb, tau, J, fext, acc)
        for i in range(nj):
            qp[i] = th[i] + dt * w[i]
            wp[i] = w[i] + dt * acc[i]
        if not _plant(model, ws, qp, wp, J3p, tool_body, tool_point, p3, M, Lf, hb):
            st[ostatus] = DIVERGED
            st[oreason] = REASON_NON_FINITE
            st[olast] = k + 1
            break
        _acceleration(Lf, hb, tau, Jp, fext, accp)
        fast = False
        for i in range(nj):
            th[i] += 0.5 * dt * (w[i] + wp[i])
            w[i] += 0.5 * dt * (acc[i] + accp[i])
            if not abs(w[i]) <= wmax:
                fast = True
        if fast:
            st[ostatus] = DIVERGED
            finite = True
            for i in range(nj):
                finite = finite and math.isfinite(w[i])
            st[oreason] = REASON_JOINT_SPEED if finite else REASON_NON_FINITE
            st[olast] = k + 1
            break
        if residual:
            vector.residual_rate(tau, dk, g, rres, oq)
            for i in range(nj):
                oi[i] += dt * oq[i]
            if not detected:                       # the free-motion fit r ≈ ε̂ τ_f
                fw = dt * vector.fit_weight(rr, c_on, c_off)
                q1, q2 = vector.model_scale_rates(fs[0], fs[1], rres, tf, fit_window)
                fs[0] += fw * q1
                fs[1] += fw * q2
            if detected:                           # integrate only in contact (§9.1)
                for i in range(nj):
                    hh[i] += dt * rr[i]
        else:
            vector.observer_rates(Ar, pref, x, xh, ix, k1, k2, dxh, dix)
            for i in range(m):
                xh[i] += dt * dxh[i]
                ix[i] += dt * dix[i]
        if monitor:                                # after the fit: it pairs r and τ_f at t_k
            vector.torque_filter_rate(tf, tau, ko, oq)
            for i in range(nj):
                tf[i] += dt * oq[i]
            if st[otrig] != 0.0:
                st[osr] += dt * st[odsr]
        for i in range(nj):
            z[i] += dt * tref[i]
        for i in range(m):
            ie[i] += dt * e[i]
            xadj[i] += dt * ra[i]
            Lx[i] += dt * fext[i]
            Lc[i] += dt * fcon[i]
        s2 = 0.0
        for i in range(m):
            s2 += (xd[i] - xadj[i]) ** 2
        if s2 > reach2:
            st[ostatus] = DIVERGED
            st[oreason] = REASON_WORKSPACE
            st[olast] = k + 1
            break
    _summarise(st, xo, summ, so, dt, bounded, x, v, w, e, peak_lc)
    return int(st[ostatus]), int(st[olast])


@njit(cache=True, nogil=True)
def _penetration(capsule, x, s, u, la, lb, lr, shift, qc, nc, ca, cb, cpt):
    """Penetration [m] of the tool point x [m] into the environment, its contact point into
    ``qc`` [m] and inward normal into ``nc`` [-]: past the plane through s of inward normal u
    (less a free human's shift [m]), or into the limb capsule of axis la–lb and radius lr [m]
    (:func:`~momsafe_cli.sim.contact3d.capsule_contact`, the tool a point)."""
    if capsule:
        pen = capsule_contact(x, x, 0.0, la, lb, lr, cpt, nc, ca, cb)
        qc[:] = x
        return pen
    qc[:] = x
    return _sq_dot(x, s, u) - shift


@njit(cache=True, nogil=True)
def _sq_dot(x, s, u):
    """(x − s)·u: the penetration of x [m] past the plane through s [m] of inward normal u."""
    d = 0.0
    for i in range(x.shape[0]):
        d += (x[i] - s[i]) * u[i]
    return d


@njit(cache=True, nogil=True)
def _figures_of_merit(st, xo, t, free_end, lh, fh, li, engaged, bounded, x, e, Lx, Lc,
                      peak_lc, fc, fn, nc):
    """The 2R kernel's ``_figures_of_merit`` over m-vectors (docs/model.md §6)."""
    m = x.shape[0]
    F = st[xo[XI_F]]
    if F > 0.0:
        if st[xo[XI_IN_CONTACT_SEEN]] == 0.0:
            st[xo[XI_IN_CONTACT_SEEN]] = 1.0
            st[xo[XI_FIRST_CONTACT]] = t
            fc[:] = x
            fn[:] = nc
        st[xo[XI_PEAK_F]] = max(st[xo[XI_PEAK_F]], F)
    if t < free_end:
        err2 = _sq(e)
        st[xo[XI_FREE_SS]] += err2
        st[xo[XI_N_FREE]] += 1
        st[xo[XI_FREE_MAX]] = max(st[xo[XI_FREE_MAX]], err2)
    lh2 = _sq(lh)
    if st[xo[XI_IN_CONTACT_SEEN]] != 0.0:
        st[xo[XI_PEAK_L]] = max(st[xo[XI_PEAK_L]], _sq(Lc))
        st[xo[XI_PEAK_LEXT]] = max(st[xo[XI_PEAK_LEXT]], _sq(Lx))
        r = 0.0
        back = 0.0
        for i in range(m):
            peak_lc[i] = max(peak_lc[i], abs(Lc[i]))
            r = max(r, abs(lh[i]) * (1.0 / li[i]))
            back += (fc[i] - x[i]) * fn[i]
        st[xo[XI_PEAK_LH_C]] = max(st[xo[XI_PEAK_LH_C]], lh2)
        st[xo[XI_PEAK_RATIO]] = max(st[xo[XI_PEAK_RATIO]], r)
        st[xo[XI_RETREAT]] = max(st[xo[XI_RETREAT]], back)
    else:
        st[xo[XI_FREE_PEAK_LH]] = max(st[xo[XI_FREE_PEAK_LH]], lh2)
        st[xo[XI_FREE_PEAK_FH]] = max(st[xo[XI_FREE_PEAK_FH]], _sq(fh))
    if engaged and st[xo[XI_ENGAGED_SEEN]] == 0.0:
        st[xo[XI_ENGAGED_SEEN]] = 1.0
        st[xo[XI_ADJUST_T]] = t
    if bounded:
        st[xo[XI_PEAK_BOUND]] = max(st[xo[XI_PEAK_BOUND]], st[xo[XI_BOUND]])
    d2 = 0.0
    for i in range(m):
        d2 += (lh[i] - Lx[i]) ** 2
    st[xo[XI_OBS_SS]] += d2
    st[xo[XI_OBS_PEAK]] = max(st[xo[XI_OBS_PEAK]], d2)


@njit(cache=True, nogil=True)
def _put(rec, ro, r, col, v):
    for i in range(v.shape[0]):
        rec[ro[r] + i, col] = v[i]


@njit(cache=True, nogil=True)
def _record(st, xo, rec, ro, t, th, w, x, xd, xadj, fext, Lx, lh, fh, tau, v, qc, fcon, te,
            Lc, tau_hat):
    """Write the next column of ``rec`` (the signals of
    :data:`~momsafe_cli.sim.slots.SIGNAL_SLOTS`) at t [s]."""
    st[xo[XI_ROW]] += 1
    col = int(st[xo[XI_ROW]])
    rec[ro[RI_T], col] = t
    _put(rec, ro, RI_THETA, col, th)
    _put(rec, ro, RI_DTHETA, col, w)
    _put(rec, ro, RI_X, col, x)
    _put(rec, ro, RI_X_D, col, xd)
    _put(rec, ro, RI_X_ADJ, col, xadj)
    _put(rec, ro, RI_F_EXT, col, fext)
    _put(rec, ro, RI_L_EXT, col, Lx)
    _put(rec, ro, RI_L_HAT, col, lh)
    _put(rec, ro, RI_F_HAT, col, fh)
    _put(rec, ro, RI_TAU, col, tau)
    _put(rec, ro, RI_DX, col, v)
    rec[ro[RI_DELTA], col] = max(st[xo[XI_PEN]], 0.0) * 1000.0
    _put(rec, ro, RI_CONTACT_POINT, col, qc)
    _put(rec, ro, RI_F_CONTACT, col, fcon)
    _put(rec, ro, RI_TAU_EXT, col, te)
    _put(rec, ro, RI_L_CONTACT, col, Lc)
    rec[ro[RI_HUMAN_SHIFT], col] = st[xo[XI_SHIFT]]
    _put(rec, ro, RI_TAU_HAT, col, tau_hat)
    rec[ro[RI_L_BOUND], col] = st[xo[XI_BOUND]]


@njit(cache=True, nogil=True)
def _summarise(st, xo, summ, so, dt, bounded, x, v, w, e, peak_lc):
    """Write the figures of :data:`~momsafe_cli.sim.slots.SUMMARY_SLOTS` into ``summ`` (the
    2R kernel's ``_summarise`` over m-vectors)."""
    steps = st[xo[XI_LAST]] + 1
    n_free = st[xo[XI_N_FREE]]
    seen = st[xo[XI_IN_CONTACT_SEEN]] != 0.0
    F = st[xo[XI_F]]
    summ[so[0]] = math.sqrt(st[xo[XI_FREE_SS]] / n_free) * 1000.0 if n_free > 0 else np.nan
    summ[so[1]] = math.sqrt(st[xo[XI_FREE_MAX]]) * 1000.0 if n_free > 0 else np.nan
    summ[so[2]] = math.sqrt(st[xo[XI_PEAK_L]])
    summ[so[3]] = math.sqrt(st[xo[XI_PEAK_LH_C]]) if seen else np.nan
    summ[so[4]] = st[xo[XI_ADJUST_T]]
    summ[so[5]] = st[xo[XI_PEAK_F]]
    summ[so[6]] = F
    for i in range(x.shape[0]):
        summ[so[7] + i] = x[i] * 1000.0
        summ[so[19] + i] = peak_lc[i]
    summ[so[8]] = math.sqrt(st[xo[XI_OBS_SS]] / steps)
    summ[so[9]] = math.sqrt(st[xo[XI_FREE_PEAK_LH]])
    summ[so[10]] = e[0] * 1000.0 if F > 0.0 else np.nan
    summ[so[11]] = st[xo[XI_FIRST_CONTACT]]
    summ[so[12]] = st[xo[XI_STOP_T]]
    summ[so[13]] = math.sqrt(st[xo[XI_OBS_PEAK]])
    summ[so[14]] = st[xo[XI_PEAK_RATIO]]
    summ[so[15]] = math.sqrt(_sq(v))
    summ[so[16]] = math.sqrt(max(st[xo[XI_FREE_PEAK_LH]], st[xo[XI_PEAK_LH_C]]))
    summ[so[17]] = math.sqrt(st[xo[XI_FREE_PEAK_FH]])
    summ[so[18]] = math.sqrt(st[xo[XI_PEAK_LEXT]])
    summ[so[20]] = st[xo[XI_RETREAT]] * 1000.0 if seen else np.nan
    top = 0.0
    for i in range(w.shape[0]):
        top = max(top, abs(w[i]))
    summ[so[21]] = top
    summ[so[22]] = st[xo[XI_REASON]]
    summ[so[23]] = st[xo[XI_LAST]] * dt
    summ[so[24]] = 0.0                  # a clamped human: no velocity
    summ[so[25]] = st[xo[XI_BOUNDED_T]]
    summ[so[26]] = st[xo[XI_DETECT_T]]
    summ[so[27]] = st[xo[XI_PEAK_BOUND]] if bounded else np.nan


def state_initial(dims: slots.Dims) -> np.ndarray:
    """The declared start values of the loop state at ``dims`` (:attr:`Slot.initial`)."""
    return np.array([s.initial for s in STATE_SLOTS for _c in s.components(dims)], dtype=float)


def run_chain_arrays(config, stride: int):
    """Run ``config`` over its robot's chain, recording every ``stride``-th step.

    Returns
    -------
    status, step : int
        As :func:`momsafe_cli.sim.kernel.run_steps` (OK, DIVERGED, SINGULAR).
    rec : numpy.ndarray
        The record, rows of :data:`~momsafe_cli.sim.slots.SIGNAL_SLOTS` at the robot's
        dimensions (cut at a divergence).
    summ : numpy.ndarray
        The summary slots.
    wall : float
        Wall time of the compiled loop [s].
    """
    chain = chain_run.robot_chain(str(config.robot))
    chain_run.check_supported(config, chain)
    dims = chain_run.dims_of(chain, config)
    return run_packed(config, chain, dims, chain_run.packed(config, chain, dims), stride)


def run_packed(config, chain, dims: slots.Dims, P: np.ndarray, stride: int):
    """:func:`run_chain_arrays` with the packed parameters ``P`` given (a test changes one:
    ``control`` = 0 leaves the chain free)."""
    if not np.isfinite(P).all():
        bad = [n for n, v in zip(slots.names(slots.CHAIN_PARAM_SLOTS, dims), P)
               if not np.isfinite(v)]
        raise ParameterError(f"--robot {config.robot}: no value for {', '.join(bad)}")
    n = config.n_steps
    rec = np.zeros((slots.size(slots.SIGNAL_SLOTS, dims), n // stride + 1))
    summ = np.full(slots.size(slots.CHAIN_SUMMARY_SLOTS, dims), np.nan)
    st = state_initial(dims)
    t0 = time.perf_counter()
    status, step = run_chain_steps(
        chain.arrays, chain.workspace(), make_task_workspace(chain.n, dims.task_dim),
        chain.tool_body, chain.tool_point, dims.task_dim, P,
        slots.offsets(slots.CHAIN_PARAM_SLOTS, dims), config.scenario.segment_array(), n, config.dt,
        stride, rec, slots.offsets(slots.SIGNAL_SLOTS, dims), summ,
        slots.offsets(slots.CHAIN_SUMMARY_SLOTS, dims), st, slots.offsets(slots.STATE_SLOTS, dims))
    wall = time.perf_counter() - t0
    if status != 0:
        rec = rec[:, : (int(step) - 1) // stride + 1]
    return int(status), int(step), rec, summ, wall


# the compiled loop embeds the blocks of other modules: an edit there recompiles it
from momsafe_cli.sim.kernel import _dependencies, _stamp_with_dependencies  # noqa: E402

_stamp_with_dependencies(run_chain_steps, _dependencies(run_chain_steps))
