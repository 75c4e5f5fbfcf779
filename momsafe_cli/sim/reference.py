"""Straightforward per-step Python/NumPy implementation of the closed loop (docs/model.md §4–5).

Same model and the same discrete scheme as the compiled core
(:func:`momsafe_cli.sim.kernel.run_closed_loop`), written the obvious way: 2x2 NumPy arrays,
matrix inverses and products, one Python iteration per step.  The arm is
:class:`~momsafe_cli.robot.arm.ArmParams`' matrix methods (the ones checked against
Pinocchio), the path the scenario's own :func:`~momsafe_cli.sim.scenario.desired`, the tissue
``tissue_step``: only the control law (eqs. 2–20, 26, 27) is written a second time, on
purpose, in matrix form.  It is the reference the compiled core is tested against (short runs)
and the baseline of ``benchmarks/bench_simulate.py``.
"""

from __future__ import annotations

import numpy as np

from momsafe_cli.robot.arm import ArmParams
from momsafe_cli.sim.config import SimConfig
from momsafe_cli.sim.scenario import compression_mm, desired
from momsafe_cli.tissue.model import tissue_step


def _acceleration(arm: ArmParams, q, w, tau, F) -> np.ndarray:
    """θ'' = M⁻¹ (τ + Jᵀ F_ext − C θ' − G) [rad/s^2] (docs/model.md §3)."""
    rhs = tau + arm.jacobian(q).T @ F - arm.coriolis(q, w) - arm.gravity(q)
    return np.linalg.solve(arm.mass_matrix(q), rhs)


def reference_simulate(config: SimConfig) -> dict:
    """Run ``config`` step by step in Python; every step recorded.

    Returns
    -------
    dict of str -> numpy.ndarray
        ``t`` [s], ``theta`` [rad], ``dtheta`` [rad/s], ``x``, ``x_d``, ``x_adj`` [m],
        ``F_ext`` [N], ``L_ext``, ``L_hat`` [N*s], ``F_hat`` [N], ``tau`` [N*m].
    """
    arm = config.arm
    g = config.gains
    Kp, Kd = np.diag(g.kp), np.diag(g.kd)
    K1, K2 = np.diag(g.k1), np.diag(g.k2)
    li = np.array(config.l_index)
    tp = config.tissue
    n1, n2, n3 = config.exponents
    sc = config.scenario
    seg = sc.segment_array()
    dt = config.dt
    n = config.n_steps
    q = np.array(sc.theta0, dtype=float)
    w = np.zeros(2)
    x0 = arm.forward_kinematics(q)
    xh = x0.copy()
    ix = np.zeros(2)
    ie = np.zeros(2)
    xadj = np.zeros(2)
    z = np.zeros(2)
    f2 = f3 = 0.0
    tissue = (tp.gamma1, tp.gamma2, tp.gamma3, tp.c2, tp.c3, n1, n2, n3)
    d0 = compression_mm(x0[0], sc.surface_x)
    F = tissue_step(0.0, 0.0, d0, d0, dt, *tissue)[0]    # at rest: relaxed branches
    L = np.zeros(2)
    frozen = None
    names = ("t", "theta", "dtheta", "x", "x_d", "x_adj", "F_ext", "L_ext", "L_hat", "F_hat",
             "tau")
    out: dict[str, list] = {k: [] for k in names}
    for k in range(n + 1):
        t = k * dt
        x = arm.forward_kinematics(q)
        J = arm.jacobian(q)
        M = arm.mass_matrix(q)
        A = J @ np.linalg.inv(M) @ J.T
        det = np.linalg.det(A)
        if det < g.alpha:                      # eq. 27
            A = A + np.array([[0.0, 0.0], [0.0, g.alpha - det]])
        Lam = np.linalg.inv(A)
        Lhat = Lam @ K1 @ ix
        Fhat = Lam @ K1 @ (x - xh)
        rate = np.zeros(2)
        if config.strategy == "adjust":
            Lc = -Lhat
            r = A @ Lc
            rate = np.where(np.abs(Lc) > li, r, 0.0)
        if frozen is not None:
            xd, vd = frozen, np.zeros(2)
        else:
            xd0, yd0, vxd, vyd = desired(t, seg)
            xd, vd = np.array([xd0, yd0]), np.array([vxd, vyd])
        e = xd - xadj - x
        vref = vd - rate + Kd @ e + Kp @ ie
        pref = Lam @ vref - (Lhat if config.compensator else 0.0)
        u = J.T @ pref
        if k == 0:
            z = u.copy()
        tref = g.gc * (u - z)
        tau = tref - arm.dkinetic_dtheta(q, w) + arm.gravity(q)
        Fext = np.array([-F, 0.0])
        for key, val in zip(names, (t, q.copy(), w.copy(), x, xd, xadj.copy(), Fext, L.copy(),
                                    Lhat, Fhat, tau)):
            out[key].append(val)
        if k == n:
            break
        if (config.strategy == "safe-stop" and frozen is None
                and t >= sc.safe_stop_armed_from and np.linalg.norm(Fhat) > g.safe_stop_force):
            frozen = x.copy()
        a1 = _acceleration(arm, q, w, tau, Fext)        # Heun's method, tau and F held
        qp, wp = q + dt * w, w + dt * a1
        a2 = _acceleration(arm, qp, wp, tau, Fext)
        q, w = q + 0.5 * dt * (w + wp), w + 0.5 * dt * (a1 + a2)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(w))):
            raise FloatingPointError(f"diverged at t = {t:.4f} s")
        xtil = x - xh
        xh = xh + dt * (A @ pref + K2 @ xtil + K1 @ ix)
        ix = ix + dt * xtil
        z = z + dt * tref
        ie = ie + dt * e
        xadj = xadj + dt * rate
        L = L + dt * Fext
        d1 = compression_mm(arm.forward_kinematics(q)[0], sc.surface_x)
        F, f2, f3 = tissue_step(f2, f3, d0, d1, dt, *tissue)
        d0 = d1
    return {k: np.array(v) for k, v in out.items()}


__all__ = ["reference_simulate"]
