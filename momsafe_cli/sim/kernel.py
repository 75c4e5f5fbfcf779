"""The compiled closed-loop core: one numba loop composing the block functions.

Everything here works on scalars (no per-step allocation); parameters arrive packed in one
float vector ``P`` (layout :data:`P_INDEX`), the scenario as a segment table.  The loop is a
digital controller at the step dt with zero-order hold, the arm integrated by Heun's method
with τ and F_ext held over the step, the tissue advanced by ``tissue_step`` from the
compression at the start to the one at the end of the step.  ``nogil`` lets a thread pool run
scenarios in parallel.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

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
    inverse_sym2,
    joint_acceleration_sc,
    project_inverse_inertia,
    regularise,
)
from momsafe_cli.sim.scenario import desired
from momsafe_cli.tissue.model import tissue_step

#: Layout of the packed parameter vector.
P_NAMES = ("l1", "l2", "m1", "m2", "r1", "r2", "I1", "I2", "g",
           "kp_x", "kp_y", "kd_x", "kd_y", "k1_x", "k1_y", "k2_x", "k2_y", "gc", "alpha",
           "L_index_x", "L_index_y",
           "gamma1", "gamma2", "gamma3", "c2", "c3", "n1", "n2", "n3",
           "surface_x", "strategy", "compensator", "safe_stop_force", "safe_stop_armed_from",
           "free_motion_end", "theta1_0", "theta2_0")
P_INDEX = {n: i for i, n in enumerate(P_NAMES)}
N_P = len(P_NAMES)

STRATEGY_CODES = {"none": 0, "adjust": 1, "safe-stop": 2}

#: Recorded signals: (name, first column, width, unit, description).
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
    ("L_eq16", 2, "N*s", "eq. 16 applied to the true L_ext"),
)
SIGNAL_COLS = {}
_c = 0
for _name, _w, _u, _d in SIGNALS:
    SIGNAL_COLS[_name] = (_c, _w)
    _c += _w
N_SIG = _c

#: Summary slots written by the kernel.
S_NAMES = ("free_rms_mm", "free_max_mm", "peak_L", "peak_Lhat_contact", "adjust_t",
           "peak_F", "final_F", "final_x_mm", "final_y_mm", "obs_rms", "free_peak_Lhat",
           "steady_err_mm", "first_contact_t", "safe_stop_t", "obs_peak", "eq16_rms",
           "eq16_peak", "peak_ratio", "final_speed", "peak_Lhat", "n_free", "free_peak_Fhat")
S_INDEX = {n: i for i, n in enumerate(S_NAMES)}
N_S = len(S_NAMES)

OK = 0
DIVERGED = 1
#: J M⁻¹ Jᵀ singular even after eq. 27 (which only lifts its (2,2) entry): a pose singular
#: along x, e.g. the arm stretched horizontally.
SINGULAR = 2


@njit(cache=True, inline="always")
def _accumulate_error(sum_sq, peak_sq, dx, dy):
    """Running sum and peak of the squared norm of an error vector (for RMS and peak)."""
    e2 = dx * dx + dy * dy
    return sum_sq + e2, max(peak_sq, e2)


@njit(cache=True, nogil=True)
def run_closed_loop(P, seg, n, dt, stride, rec, summ):
    """Run n steps of dt [s]; write every ``stride``-th sample into ``rec``, figures into ``summ``.

    Returns (status, step): status 0 = ok, 1 = diverged at ``step``, 2 = M̄ singular at
    ``step`` (a pose eq. 27 cannot regularise).
    """
    l1, l2, m1, m2, r1, r2, I1, I2, g = P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8]
    kpx, kpy, kdx, kdy = P[9], P[10], P[11], P[12]
    k1x, k1y, k2x, k2y = P[13], P[14], P[15], P[16]
    gc, alpha = P[17], P[18]
    lix, liy = P[19], P[20]
    ilix, iliy = 1.0 / lix, 1.0 / liy
    g1, g2, g3, c2t, c3t, n1, n2, n3 = P[21], P[22], P[23], P[24], P[25], P[26], P[27], P[28]
    xs = P[29]
    strategy = int(P[30])
    compensate = P[31] != 0.0
    stop_force, stop_from, free_end = P[32], P[33], P[34]
    th1, th2 = P[35], P[36]
    w1 = 0.0
    w2 = 0.0
    # Inertia constants (see robot.arm).
    ca = m1 * r1 * r1 + I1 + m2 * (l1 * l1 + r2 * r2) + I2
    cb = m2 * l1 * r2
    cd = m2 * r2 * r2 + I2
    gk1 = (m1 * r1 + m2 * l1) * g
    gk2 = m2 * r2 * g

    x0 = l1 * math.cos(th1) + l2 * math.cos(th1 + th2)
    y0 = l1 * math.sin(th1) + l2 * math.sin(th1 + th2)
    xh, yh = x0, y0                 # observer x̂(0) = x(0)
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
    dmm = max(0.0, x0 - xs) * 1000.0
    F = g1 * dmm ** (n1 + 1.0) if dmm > 0.0 else 0.0
    Lx = 0.0
    Ly = 0.0
    q1x = 0.0                       # eq. 16 filter on the true L_ext
    q1y = 0.0
    q2x = 0.0
    q2y = 0.0
    frozen = False
    fzx = 0.0
    fzy = 0.0
    # figures of merit
    free_ss = 0.0
    free_max = 0.0
    n_free = 0
    peak_L = 0.0
    peak_Lh_c = 0.0
    peak_Lh = 0.0
    free_peak_Lh = 0.0
    free_peak_Fh = 0.0
    adjust_t = np.nan
    peak_F = 0.0
    obs_ss = 0.0
    obs_peak = 0.0
    eq_ss = 0.0
    eq_peak = 0.0
    first_contact = np.nan
    stop_t = np.nan
    peak_ratio = 0.0
    in_contact_seen = False
    status = OK
    last = 0
    next_rec = 0
    row = -1
    ex = 0.0
    ey = 0.0
    x = x0
    y = y0
    vx = 0.0
    vy = 0.0
    for k in range(n + 1):
        t = k * dt
        last = k
        s1, c1 = math.sin(th1), math.cos(th1)
        s2, c2 = math.sin(th2), math.cos(th2)
        # Heun's predictor angles depend only on the step-start state: their sin/cos can be
        # evaluated while the controller runs.
        pth1 = th1 + dt * w1
        pth2 = th2 + dt * w2
        ps1, pc1 = math.sin(pth1), math.cos(pth1)
        ps2, pc2 = math.sin(pth2), math.cos(pth2)
        s12 = s1 * c2 + c1 * s2
        c12 = c1 * c2 - s1 * s2
        x = l1 * c1 + l2 * c12
        y = l1 * s1 + l2 * s12
        if k > 0:
            # tissue: compression at the start and the end of the step just taken
            d1 = x - xs
            d1 = d1 * 1000.0 if d1 > 0.0 else 0.0
            if d1 > 0.0 or dmm > 0.0:
                F, f2, f3 = tissue_step(f2, f3, dmm, d1, dt, g1, g2, g3, c2t, c3t, n1, n2, n3)
            dmm = d1
        j11 = -l1 * s1 - l2 * s12
        j12 = -l2 * s12
        j21 = l1 * c1 + l2 * c12
        j22 = l2 * c12
        vx = j11 * w1 + j12 * w2
        vy = j21 * w1 + j22 * w2
        m11 = ca + 2.0 * cb * c2
        m12 = cd + cb * c2
        m22 = cd
        n11, n12, n22 = inverse_sym2(m11, m12, m22)                   # M⁻¹
        a11, a12, a22 = project_inverse_inertia(n11, n12, n22, j11, j12, j21, j22)
        a11, a12, a22 = regularise(a11, a12, a22, alpha)   # eq. 27
        deta = a11 * a22 - a12 * a12
        if not deta > 1e-12 * (a11 * a11 + a22 * a22 + 1e-300):
            status = SINGULAR
            last = k
            break
        ideta = 1.0 / deta
        l11, l12, l22 = a22 * ideta, -a12 * ideta, a11 * ideta   # M̄
        # observer outputs (eq. 15) and the adjustment loop (eq. 18)
        lhx, lhy, fhx, fhy = observer_outputs(l11, l12, l22, x, y, xh, yh, ix, iy, k1x, k1y)
        rax = 0.0
        ray = 0.0
        engaged = False
        if strategy == 1:
            rax, ray, engaged = adjustment_rate(a11, a12, a22, lhx, lhy, lix, liy)
        if frozen:
            xd, yd, vxd, vyd = fzx, fzy, 0.0, 0.0
        else:
            xd, yd, vxd, vyd = desired(t, seg)
        ex, ey = tracking_error(xd, yd, xadj, yadj, x, y)
        vrx, vry = reference_velocity(vxd, vyd, rax, ray, ex, ey, iex, iey, kdx, kdy, kpx, kpy)
        px, py = momentum_reference(l11, l12, l22, vrx, vry, lhx, lhy, compensate)
        u1 = j11 * px + j21 * py                  # Jᵀ p_ref
        u2 = j12 * px + j22 * py
        if k == 0:
            z1 = u1                               # τ_ref(0) = 0
            z2 = u2
        tr1, tr2 = pseudo_derivative(u1, u2, z1, z2, gc)
        h = cb * s2
        gr2 = gk2 * c12
        gr1 = gk1 * c1 + gr2
        dk2 = -h * w1 * (w1 + w2)                 # ∂K/∂θ (first entry is 0)
        tau1, tau2 = compensator_torque(tr1, tr2, 0.0, dk2, gr1, gr2)
        fx = -F
        fy = 0.0
        # ---- figures of merit and recording (state at t_k)
        Lnorm = Lx * Lx + Ly * Ly             # squared norms; roots taken at the end
        Lhnorm = lhx * lhx + lhy * lhy
        contact = F > 0.0
        if contact and not in_contact_seen:
            in_contact_seen = True
            first_contact = t
        if t < free_end:
            err2 = ex * ex + ey * ey
            free_ss += err2
            n_free += 1
            if err2 > free_max:
                free_max = err2
        if not in_contact_seen:
            if Lhnorm > free_peak_Lh:
                free_peak_Lh = Lhnorm
            fh2 = fhx * fhx + fhy * fhy
            if fh2 > free_peak_Fh:
                free_peak_Fh = fh2
        else:
            if Lhnorm > peak_Lh_c:
                peak_Lh_c = Lhnorm
            r = max(abs(lhx) * ilix, abs(lhy) * iliy)
            if r > peak_ratio:
                peak_ratio = r
        if Lhnorm > peak_Lh:
            peak_Lh = Lhnorm
        if Lnorm > peak_L:
            peak_L = Lnorm
        if F > peak_F:
            peak_F = F
        if engaged and math.isnan(adjust_t):
            adjust_t = t
        obs_ss, obs_peak = _accumulate_error(obs_ss, obs_peak, lhx - Lx, lhy - Ly)
        eq_ss, eq_peak = _accumulate_error(eq_ss, eq_peak, lhx - q1x, lhy - q1y)
        if k == next_rec:
            next_rec += stride
            row += 1
            rec[row, 0] = t
            rec[row, 1] = th1
            rec[row, 2] = th2
            rec[row, 3] = w1
            rec[row, 4] = w2
            rec[row, 5] = x
            rec[row, 6] = y
            rec[row, 7] = xd
            rec[row, 8] = yd
            rec[row, 9] = xadj
            rec[row, 10] = yadj
            rec[row, 11] = fx
            rec[row, 12] = fy
            rec[row, 13] = Lx
            rec[row, 14] = Ly
            rec[row, 15] = lhx
            rec[row, 16] = lhy
            rec[row, 17] = fhx
            rec[row, 18] = fhy
            rec[row, 19] = tau1
            rec[row, 20] = tau2
            rec[row, 21] = vx
            rec[row, 22] = vy
            rec[row, 23] = max(0.0, x - xs) * 1000.0
            rec[row, 24] = q1x
            rec[row, 25] = q1y
        if k == n:
            break
        # safe-stop baseline: freeze the setpoint where the robot is (MODEL.md §4)
        if strategy == 2 and not frozen and t >= stop_from:
            if math.sqrt(fhx * fhx + fhy * fhy) > stop_force:
                frozen = True
                fzx = x
                fzy = y
                stop_t = t
        # ---- advance one step
        rr1 = tau1 + j11 * fx + j21 * fy + h * w2 * (2.0 * w1 + w2) - gr1
        rr2 = tau2 + j12 * fx + j22 * fy - h * w1 * w1 - gr2
        acc1 = n11 * rr1 + n12 * rr2
        acc2 = n12 * rr1 + n22 * rr2
        # Heun's method (explicit trapezoid) with τ and F_ext held over the step
        q1 = w1 + dt * acc1
        q2 = w2 + dt * acc2
        pb1, pb2 = joint_acceleration_sc(ps1, pc1, ps2, pc2, q1, q2, tau1, tau2, fx, fy, P)
        th1 = th1 + 0.5 * dt * (w1 + q1)
        th2 = th2 + 0.5 * dt * (w2 + q2)
        w1 = w1 + 0.5 * dt * (acc1 + pb1)
        w2 = w2 + 0.5 * dt * (acc2 + pb2)
        if not (math.isfinite(th1) and math.isfinite(th2) and math.isfinite(w1)
                and math.isfinite(w2)) or abs(w1) > 1e3 or abs(w2) > 1e3:
            status = DIVERGED
            last = k + 1
            break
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
        q2x += dt * (k1x * (Lx - q1x) - k2x * q2x)
        q2y += dt * (k1y * (Ly - q1y) - k2y * q2y)
        q1x += dt * q2x
        q1y += dt * q2y
    steps = last + 1
    summ[0] = math.sqrt(free_ss / n_free) * 1000.0 if n_free > 0 else np.nan
    summ[1] = math.sqrt(free_max) * 1000.0 if n_free > 0 else np.nan
    summ[2] = math.sqrt(peak_L)
    summ[3] = math.sqrt(peak_Lh_c) if in_contact_seen else np.nan
    summ[4] = adjust_t
    summ[5] = peak_F
    summ[6] = F
    summ[7] = x * 1000.0
    summ[8] = y * 1000.0
    summ[9] = math.sqrt(obs_ss / steps)
    summ[10] = math.sqrt(free_peak_Lh)
    summ[11] = ex * 1000.0 if F > 0.0 else np.nan
    summ[12] = first_contact
    summ[13] = stop_t
    summ[14] = math.sqrt(obs_peak)
    summ[15] = math.sqrt(eq_ss / steps)
    summ[16] = math.sqrt(eq_peak)
    summ[17] = peak_ratio
    summ[18] = math.sqrt(vx * vx + vy * vy)
    summ[19] = math.sqrt(peak_Lh)
    summ[20] = n_free
    summ[21] = math.sqrt(free_peak_Fh)
    return status, last


def _stamp_with_dependencies(dispatcher, modules) -> None:
    """Make the on-disk cache of ``dispatcher`` depend on the sources of ``modules`` too.

    numba invalidates a cached function only when its own source file changes, but the
    compiled loop embeds the block functions and ``tissue_step`` from other files.  The cache
    stamp is therefore replaced by (own stamp, sha256 of every dependency's source), so an edit
    anywhere in the model recompiles the loop instead of silently running stale code.
    """
    import hashlib
    import inspect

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


def _dependencies():
    import momsafe_cli.control.adjustment as m1
    import momsafe_cli.control.controller as m2
    import momsafe_cli.control.observer as m3
    import momsafe_cli.robot.arm as m4
    import momsafe_cli.sim.scenario as m5
    import momsafe_cli.tissue.model as m6
    return (m1, m2, m3, m4, m5, m6)


_stamp_with_dependencies(run_closed_loop, _dependencies())
