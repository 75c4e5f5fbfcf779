"""Benchmark of one control step of the n-joint blocks (control/task.py, control/vector.py;
docs/model.md §11.5; not a test).

One step, per random state of the robot: the dynamics (update_pose, M, h, Cᵀq̇, g, the tool
point's Jacobian, M's Cholesky factor), M̄ with the eigenvalue floor, the controller (e, v_ref,
p_ref, u = Jᵀ p_ref, τ_ref, C_ff), the paper's observer (outputs and rates), the residual
observer (p = M q̇, r, the rate of I, the contact monitor) and the null-space posture:

* ``numba``: one compiled loop over the states composing the blocks (what a compiled
  closed loop pays);
* ``numpy``: the same step written in NumPy in this process: the chain's recursions (the
  world-frame formulas of docs/model.md §10.3–10.4) on 6-vectors and 6 × 6 matrices, and the
  control algebra with ``np.linalg`` (cholesky, solve, eigh, inv).

Prints µs per step (the median of ``--repeat`` runs) and the ratio NumPy / numba.  Exits 1
if the two steps' torques τ disagree by more than 1e-9 of their norm on the first states
(then they are not timing the same thing).

    python benchmarks/bench_blocks.py [--steps N] [--numpy-steps K] [--repeat R]
                                      [--robots panda ur5 paper-2r]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

import numpy as np
from numba import njit

from momsafe_cli.control import task, vector
from momsafe_cli.robot.chain import (
    PRISMATIC,
    bias_torque,
    cholesky,
    coriolis_transpose,
    gravity_torque,
    mass_matrix,
    point_jacobian,
    point_position,
    update_pose,
)
from momsafe_cli.robot.registry import load_robot

KP, KD, K1, K2, GC, KO = 1600.0, 80.0, 400.0, 40.0, 100.0, 100.0
ON, OFF = 0.3, 0.15


def _inputs(chain, steps, m, rng):
    """Random states and controller/observer states per step (rows)."""
    n = chain.n
    lo = np.where(np.isfinite(chain.lower), chain.lower, -math.pi)
    hi = np.where(np.isfinite(chain.upper), chain.upper, math.pi)
    return {"Q": rng.uniform(lo, hi, (steps, n)), "V": rng.uniform(-2, 2, (steps, n)),
            "XD": rng.uniform(-0.5, 0.5, (steps, m)), "VD": rng.uniform(-0.3, 0.3, (steps, m)),
            "IE": rng.uniform(-1e-3, 1e-3, (steps, m)), "XH": rng.uniform(-0.5, 0.5, (steps, m)),
            "IX": rng.uniform(-1e-3, 1e-3, (steps, m)), "Z": rng.uniform(-1, 1, (steps, n)),
            "I": rng.uniform(-1, 1, (steps, n)), "Q0": rng.uniform(lo, hi, n) * 0.5}


@njit(cache=True, nogil=True)
def _step(model, ws, tw, body, local, q, qd, xd, vd, ie, xh, ix, z, oi, q0, kq, dq,
          mode, floor, kp, kd, k1, k2, ko, B, tau):
    """One control step into ``tau`` (n,); B holds the buffers.  Returns the monitor's flag."""
    (M, L, h, dk, g, p3, J3, J, Ar, Mbar, x, e, v, lh, fh, p, dxh, dix, zm, u, tref, tau0,
     tn, pg, r, ri, zn) = B
    m = J.shape[0]
    n = M.shape[0]
    update_pose(model, q, ws)
    mass_matrix(model, ws, M)
    bias_torque(model, ws, qd, h)
    coriolis_transpose(model, ws, qd, dk)
    gravity_torque(model, ws, g)
    point_position(ws, body, local, p3)
    point_jacobian(model, ws, body, p3, J3)
    for i in range(m):
        x[i] = p3[i]
        for c in range(n):
            J[i, c] = J3[i, c]
    cholesky(M, L)
    _, lifted = task.operational_inertia(L, J, mode, 0.0645, floor, Ar, Mbar, tw)
    vector.tracking_error(xd, zm, x, e)           # no adjustment: x_adj = x_adj' = 0
    vector.reference_velocity(vd, zm, e, ie, kd, kp, v)
    vector.observer_outputs(Mbar, x, xh, ix, k1, lh, fh)
    vector.momentum_reference(Mbar, v, lh, True, p)
    task.jacobian_transpose_apply(J, p, u)
    vector.pseudo_derivative(u, z, GC, tref)
    vector.compensator_torque(tref, dk, g, tau)
    task.posture_torque(q, qd, q0, kq, dq, tau0)
    task.null_space_torque(J, Mbar, lifted, tau0, tn, tw)
    for i in range(n):
        tau[i] += tn[i]
    vector.observer_rates(Ar, p, x, xh, ix, k1, k2, dxh, dix)
    vector.generalized_momentum(M, qd, pg)
    vector.residual_output(pg, zn, oi, ko, r)     # p(0) = 0
    vector.residual_rate(tau, dk, g, r, ri)
    return vector.contact_monitor(False, r, ON, OFF) or h[0] > 1e300


@njit(cache=True, nogil=True)
def _loop(model, ws, tw, body, local, Q, V, XD, VD, IE, XH, IX, Z, OI, q0, kq, dq, mode, floor,
          kp, kd, k1, k2, ko, B, tau):
    total = 0.0
    for k in range(Q.shape[0]):
        _step(model, ws, tw, body, local, Q[k], V[k], XD[k], VD[k], IE[k], XH[k], IX[k], Z[k],
              OI[k], q0, kq, dq, mode, floor, kp, kd, k1, k2, ko, B, tau)
        total += tau[0]
    return total


# The same step in NumPy --------------------------------------------------------------------


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _crm(v):
    """Motion cross product v ×ₘ as a 6 × 6 matrix ((ω, u) ordering)."""
    out = np.zeros((6, 6))
    out[:3, :3] = _skew(v[:3])
    out[3:, :3] = _skew(v[3:])
    out[3:, 3:] = _skew(v[:3])
    return out


class NumpyChain:
    """The chain's world-frame recursions of docs/model.md §10.3–10.4 in NumPy."""

    def __init__(self, chain):
        self.c = chain

    def pose(self, q):
        c = self.c
        n = c.n
        self.R = np.empty((n, 3, 3))
        self.o = np.empty((n, 3))
        self.S = np.empty((n, 6))
        self.I6 = np.empty((n, 6, 6))
        for i in range(n):
            p = c.parent[i]
            Rp, op = (np.eye(3), np.zeros(3)) if p < 0 else (self.R[p], self.o[p])
            Rj = Rp @ c.rotation[i]
            oj = op + Rp @ c.translation[i]
            a = c.axis[i]
            z = Rj @ a
            if c.joint_type[i] == PRISMATIC:
                self.R[i], self.o[i] = Rj, oj + q[i] * z
                self.S[i] = np.r_[np.zeros(3), z]
            else:
                E = (math.cos(q[i]) * np.eye(3) + math.sin(q[i]) * _skew(a)
                     + (1 - math.cos(q[i])) * np.outer(a, a))
                self.R[i], self.o[i] = Rj @ E, oj
                self.S[i] = np.r_[z, np.cross(oj, z)]
            m = c.mass[i]
            com = self.o[i] + self.R[i] @ c.com[i]
            Ib = self.R[i] @ c.inertia[i] @ self.R[i].T + m * (com @ com * np.eye(3)
                                                              - np.outer(com, com))
            hs = _skew(m * com)
            self.I6[i] = np.block([[Ib, hs], [-hs, m * np.eye(3)]])
        self.IC = np.cumsum(self.I6[::-1], axis=0)[::-1]      # serial chain: suffix sums

    def mass_matrix(self):
        n = self.c.n
        M = np.empty((n, n))
        for i in range(n):
            F = self.IC[i] @ self.S[i]
            M[i, :i + 1] = self.S[:i + 1] @ F
            M[:i + 1, i] = M[i, :i + 1]
        return M

    def _velocities(self, qd, gravity):
        n = self.c.n
        v = np.zeros((n, 6))
        a = np.zeros((n, 6))
        vp = np.zeros(6)
        ap = np.r_[np.zeros(3), -self.c.gravity] if gravity else np.zeros(6)
        for i in range(n):
            v[i] = vp + self.S[i] * qd[i]
            a[i] = ap + _crm(vp) @ (self.S[i] * qd[i])
            vp, ap = v[i], a[i]
        return v, a

    def bias(self, qd, gravity=True):
        v, a = self._velocities(qd, gravity)
        f = np.array([self.I6[i] @ a[i] - _crm(v[i]).T @ (self.I6[i] @ v[i])
                      for i in range(self.c.n)])
        fc = np.cumsum(f[::-1], axis=0)[::-1]
        return np.einsum("ij,ij->i", self.S, fc)

    def coriolis_transpose(self, qd):
        v, _ = self._velocities(qd, False)
        H = np.cumsum(np.einsum("ijk,ik->ij", self.I6, v)[::-1], axis=0)[::-1]
        out = np.zeros(self.c.n)
        for i in range(1, self.c.n):
            out[i] = (_crm(v[i - 1]) @ self.S[i]) @ H[i]
        return out

    def tool(self):
        b = self.c.tool_body
        p = self.o[b] + self.R[b] @ self.c.tool_point
        J = np.zeros((3, self.c.n))
        J[:, :b + 1] = (self.S[:b + 1, 3:] + np.cross(self.S[:b + 1, :3], p)).T
        return p, J


def numpy_step(nc, q, qd, xd, vd, ie, xh, ix, z, oi, q0, kq, dq, floor, m):
    """The step of :func:`_step` in NumPy; returns τ."""
    nc.pose(q)
    M = nc.mass_matrix()
    h = nc.bias(qd)
    dk = nc.coriolis_transpose(qd)
    g = nc.bias(np.zeros_like(qd))
    p3, J3 = nc.tool()
    x, J = p3[:m], J3[:m]
    np.linalg.cholesky(M)
    X = np.linalg.solve(M, J.T)
    A = J @ X
    lam, U = np.linalg.eigh(A)
    Ar = U @ np.diag(np.maximum(lam, floor)) @ U.T
    Mbar = np.linalg.inv(Ar)
    e = xd - x
    v = vd + KD * e + KP * ie
    lh = Mbar @ (K1 * ix)
    p = Mbar @ v - lh
    tau = GC * (J.T @ p - z) - dk + g
    tau0 = kq * (q0 - q) - dq * qd
    tau = tau + tau0 - J.T @ (np.linalg.pinv(A) @ (X.T @ tau0))
    _ = Ar @ p + K2 * (x - xh) + K1 * ix          # observer rates
    r = KO * (M @ qd - oi)
    _ = tau + dk - g + r                          # residual rate
    _ = np.linalg.norm(r) > ON or h[0] > 1e300
    return tau


def _numpy_loop(nc, D, steps, q0, kq, dq, floor, m):
    for k in range(steps):
        numpy_step(nc, D["Q"][k], D["V"][k], D["XD"][k], D["VD"][k], D["IE"][k], D["XH"][k],
                   D["IX"][k], D["Z"][k], D["I"][k], q0, kq, dq, floor, m)


def _median_us(steps, repeat, fn, *args):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / steps * 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--numpy-steps", type=int, default=500)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--robots", nargs="+", default=["panda"])
    args = ap.parse_args(argv)
    ok = True
    for name in args.robots:
        chain = load_robot(name)
        n = chain.n
        m = 2 if name == "paper-2r" else 3
        D = _inputs(chain, args.steps, m, np.random.default_rng(0))
        q0 = D.pop("Q0")
        kq, dq = task.posture_gains(chain.mass_matrix(q0))
        model, ws, tw = chain.arrays, chain.workspace(), task.make_task_workspace(n, m)
        B = (np.empty((n, n)), np.empty((n, n)), np.empty(n), np.empty(n), np.empty(n),
             np.empty(3), np.empty((3, n)), np.empty((m, n)), np.empty((m, m)),
             np.empty((m, m)), *(np.empty(m) for _ in range(8)), np.zeros(m),
             *(np.empty(n) for _ in range(7)), np.zeros(n))
        mass = np.full(m, 1.0)
        gains = (KP * mass, KD * mass, K1 * mass, K2 * mass, np.full(n, KO))
        floor = task.TASK_FLOOR
        tau = np.empty(n)
        call = (model, ws, tw, chain.tool_body, chain.tool_point, D["Q"], D["V"], D["XD"],
                D["VD"], D["IE"], D["XH"], D["IX"], D["Z"], D["I"], q0, kq, dq, task.REG_FLOOR,
                floor, *gains, B, tau)
        _loop(*call)                                  # compile / load the cache
        nc = NumpyChain(chain)
        for k in range(20):                           # the same step, or no timing
            _step(model, ws, tw, chain.tool_body, chain.tool_point, D["Q"][k], D["V"][k],
                  D["XD"][k], D["VD"][k], D["IE"][k], D["XH"][k], D["IX"][k], D["Z"][k],
                  D["I"][k], q0, kq, dq, task.REG_FLOOR, floor, *gains, B, tau)
            ref = numpy_step(nc, D["Q"][k], D["V"][k], D["XD"][k], D["VD"][k], D["IE"][k],
                             D["XH"][k], D["IX"][k], D["Z"][k], D["I"][k], q0, kq, dq, floor,
                             m)
            if np.linalg.norm(tau - ref) > 1e-9 * np.linalg.norm(ref):
                ok = False
                print(f"{name}: state {k}: tau {tau} against NumPy {ref}", file=sys.stderr)
        t_nb = _median_us(args.steps, args.repeat, _loop, *call)
        steps = min(args.numpy_steps, args.steps)
        t_np = _median_us(steps, max(1, args.repeat // 2), _numpy_loop, nc, D, steps, q0, kq,
                          dq, floor, m)
        print(f"{name:<8} n={n} m={m}  numba {t_nb:6.2f} µs/step   numpy {t_np:8.1f} µs/step"
              f"   ratio {t_np / t_nb:6.1f}x")
    if not ok:
        print("the compiled and the NumPy step disagree: not the same step", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
