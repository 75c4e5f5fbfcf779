"""Straightforward per-step Python/NumPy implementation of the closed loop.

Same model and the same discrete scheme as the compiled core
(:func:`momsafe_cli.sim.kernel.run_closed_loop`), written the obvious way: 2x2 NumPy arrays,
matrix inverses and products, one Python iteration per step.  It is the reference the compiled
core is tested against (short runs) and the baseline of ``benchmarks/bench_simulate.py``.
"""

from __future__ import annotations


import numpy as np

from momsafe_cli.sim.config import SimConfig
from momsafe_cli.tissue.model import tissue_step


def _desired(t, segments):
    if t < segments[0].t0:
        return np.array(segments[0].start), np.zeros(2)
    prev = None
    for s in segments:
        if t < s.t0:
            return np.array(prev.end), np.zeros(2)
        if t <= s.t1:
            T = s.t1 - s.t0
            tau = (t - s.t0) / T
            if s.profile == "quintic":
                sv = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
                ds = 30 * tau ** 2 * (1 - tau) ** 2 / T
            else:
                sv, ds = tau, 1.0 / T
            d = np.array(s.end) - np.array(s.start)
            return np.array(s.start) + sv * d, ds * d
        prev = s
    return np.array(segments[-1].end), np.zeros(2)


class _Arm:
    def __init__(self, a):
        self.a = a

    def M(self, q):
        a = self.a
        A = a.m1 * a.r1 ** 2 + a.I1 + a.m2 * (a.l1 ** 2 + a.r2 ** 2) + a.I2
        B = a.m2 * a.l1 * a.r2
        D = a.m2 * a.r2 ** 2 + a.I2
        c2 = np.cos(q[1])
        return np.array([[A + 2 * B * c2, D + B * c2], [D + B * c2, D]])

    def C(self, q, w):
        h = self.a.m2 * self.a.l1 * self.a.r2 * np.sin(q[1])
        return np.array([-h * w[1] * (2 * w[0] + w[1]), h * w[0] ** 2])

    def G(self, q):
        a = self.a
        c12 = np.cos(q[0] + q[1])
        return np.array([(a.m1 * a.r1 + a.m2 * a.l1) * a.g * np.cos(q[0]) + a.m2 * a.r2 * a.g * c12,
                         a.m2 * a.r2 * a.g * c12])

    def dK(self, q, w):
        h = self.a.m2 * self.a.l1 * self.a.r2 * np.sin(q[1])
        return np.array([0.0, -h * w[0] * (w[0] + w[1])])

    def fk(self, q):
        a = self.a
        return np.array([a.l1 * np.cos(q[0]) + a.l2 * np.cos(q[0] + q[1]),
                         a.l1 * np.sin(q[0]) + a.l2 * np.sin(q[0] + q[1])])

    def J(self, q):
        a = self.a
        s1, c1 = np.sin(q[0]), np.cos(q[0])
        s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
        return np.array([[-a.l1 * s1 - a.l2 * s12, -a.l2 * s12],
                         [a.l1 * c1 + a.l2 * c12, a.l2 * c12]])

    def acc(self, q, w, tau, F):
        return np.linalg.solve(self.M(q), tau + self.J(q).T @ F - self.C(q, w) - self.G(q))


def reference_simulate(config: SimConfig) -> dict:
    """Run ``config`` step by step in Python; every step recorded.

    Returns
    -------
    dict of str -> numpy.ndarray
        ``t`` [s], ``theta`` [rad], ``dtheta`` [rad/s], ``x``, ``x_d``, ``x_adj`` [m],
        ``F_ext`` [N], ``L_ext``, ``L_hat`` [N*s], ``F_hat`` [N], ``tau`` [N*m].
    """
    arm = _Arm(config.arm)
    g = config.gains
    Kp, Kd = np.diag(g.kp), np.diag(g.kd)
    K1, K2 = np.diag(g.k1), np.diag(g.k2)
    li = np.array(config.l_index)
    tp = config.tissue
    n1, n2, n3 = config.exponents
    sc = config.scenario
    dt = config.dt
    n = config.n_steps
    q = np.array(sc.theta0, dtype=float)
    w = np.zeros(2)
    x0 = arm.fk(q)
    xh = x0.copy()
    ix = np.zeros(2)
    ie = np.zeros(2)
    xadj = np.zeros(2)
    z = np.zeros(2)
    f2 = f3 = 0.0
    d0 = max(0.0, x0[0] - sc.surface_x) * 1000.0
    F = tp.gamma1 * d0 ** (n1 + 1) if d0 > 0 else 0.0
    L = np.zeros(2)
    frozen = None
    names = ("t", "theta", "dtheta", "x", "x_d", "x_adj", "F_ext", "L_ext", "L_hat", "F_hat",
             "tau")
    out = {k: [] for k in names}
    for k in range(n + 1):
        t = k * dt
        x = arm.fk(q)
        J = arm.J(q)
        M = arm.M(q)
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
            xd, vd = _desired(t, sc.segments)
        e = xd - xadj - x
        vref = vd - rate + Kd @ e + Kp @ ie
        pref = Lam @ vref - (Lhat if config.compensator else 0.0)
        u = J.T @ pref
        if k == 0:
            z = u.copy()
        tref = g.gc * (u - z)
        tau = tref - arm.dK(q, w) + arm.G(q)
        Fext = np.array([-F, 0.0])
        for key, val in zip(names, (t, q.copy(), w.copy(), x, xd, xadj.copy(), Fext, L.copy(),
                                    Lhat, Fhat, tau)):
            out[key].append(val)
        if k == n:
            break
        if (config.strategy == "safe-stop" and frozen is None
                and t >= sc.safe_stop_armed_from and np.linalg.norm(Fhat) > g.safe_stop_force):
            frozen = x.copy()
        a1 = arm.acc(q, w, tau, Fext)          # Heun's method, tau and F held
        qp, wp = q + dt * w, w + dt * a1
        a2 = arm.acc(qp, wp, tau, Fext)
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
        d1 = max(0.0, arm.fk(q)[0] - sc.surface_x) * 1000.0
        F, f2, f3 = tissue_step(f2, f3, d0, d1, dt, tp.gamma1, tp.gamma2, tp.gamma3,
                                tp.c2, tp.c3, n1, n2, n3)
        d0 = d1
    return {k: np.array(v) for k, v in out.items()}


__all__ = ["reference_simulate"]
