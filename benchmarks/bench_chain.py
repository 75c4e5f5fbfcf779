"""Benchmark of the URDF chain's dynamics (robot/chain.py; not a test).

Per step, what one dynamics evaluation of a closed loop needs: M(q), h(q, q̇) = C q̇ + g,
g(q), the tool point's Jacobian and one Cholesky factorisation and solve (q̈ = M⁻¹(τ − h)),
over the same random states for each robot:

* ``numba loop``: one compiled loop over the states calling the chain's functions (what a
  compiled closed loop pays);
* ``numba from Python``: the same compiled functions called one by one from Python per state
  (what a Python loop over them would pay: the call overhead);
* ``pinocchio``: Pinocchio from Python (crba, rnea, computeGeneralizedGravity,
  computeFrameJacobian, a NumPy Cholesky solve), the same states.

Prints µs per step (the median of ``--repeat`` runs) and the ratio Pinocchio / numba loop.
Exits 1 if the two disagree on M, h, g or the Jacobian by more than 1e-10 of their norms on
the first states (then they are not timing the same thing).

    python benchmarks/bench_chain.py [--steps N] [--repeat R] [--robots panda ur5 paper-2r]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

import numpy as np
from numba import njit

from momsafe_cli.robot.chain import (
    bias_torque,
    cholesky,
    cholesky_solve,
    gravity_torque,
    mass_matrix,
    point_jacobian,
    point_position,
    update_pose,
)
from momsafe_cli.robot.registry import load_robot


@njit(cache=True, nogil=True)
def _loop(model, ws, Q, V, T, body, local, M, L, h, g, J, p, qdd):
    """The per-step work over every state (rows of Q, V, T); returns a checksum."""
    total = 0.0
    for k in range(Q.shape[0]):
        update_pose(model, Q[k], ws)
        mass_matrix(model, ws, M)
        bias_torque(model, ws, V[k], h)
        gravity_torque(model, ws, g)
        point_position(ws, body, local, p)
        point_jacobian(model, ws, body, p, J)
        for i in range(h.shape[0]):
            qdd[i] = T[k, i] - h[i]
        cholesky(M, L)
        cholesky_solve(L, qdd, qdd)
        total += qdd[0] + J[0, 0] + g[0]
    return total


def _python_calls(model, ws, Q, V, T, body, local, M, L, h, g, J, p, qdd):
    for k in range(Q.shape[0]):
        update_pose(model, Q[k], ws)
        mass_matrix(model, ws, M)
        bias_torque(model, ws, V[k], h)
        gravity_torque(model, ws, g)
        point_position(ws, body, local, p)
        point_jacobian(model, ws, body, p, J)
        np.subtract(T[k], h, out=qdd)
        cholesky(M, L)
        cholesky_solve(L, qdd, qdd)


def _pinocchio_calls(pin, model, data, fid, Q, V, T):
    from scipy.linalg import cho_factor, cho_solve

    LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    zero = np.zeros(model.nv)
    for k in range(Q.shape[0]):
        M = pin.crba(model, data, Q[k])
        h = pin.rnea(model, data, Q[k], V[k], zero)
        pin.computeGeneralizedGravity(model, data, Q[k])
        pin.computeFrameJacobian(model, data, Q[k], fid, LWA)
        cho_solve(cho_factor(M, lower=False), T[k] - h)   # crba fills the upper triangle


def _pin_configurations(pmodel, Q):
    """Pinocchio's configurations of joint angles Q (a continuous joint is (cos q, sin q))."""
    out = np.empty((Q.shape[0], pmodel.nq))
    for i in range(1, pmodel.njoints):
        j = pmodel.joints[i]
        if j.nq == 2:
            out[:, j.idx_q] = np.cos(Q[:, j.idx_v])
            out[:, j.idx_q + 1] = np.sin(Q[:, j.idx_v])
        else:
            out[:, j.idx_q] = Q[:, j.idx_v]
    return out


def _median_us(steps, repeat, fn, *args):
    """Median wall time of ``fn(*args)`` over ``repeat`` runs, per step [µs]."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / steps * 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--robots", nargs="+", default=["panda", "ur5"])
    args = ap.parse_args(argv)
    try:
        import pinocchio as pin
    except ImportError:
        pin = None
        print("pinocchio not installed (pip install '.[verify]'): numba figures only")

    ok = True
    for name in args.robots:
        chain = load_robot(name)
        n = chain.n
        rng = np.random.default_rng(0)
        lo = np.where(np.isfinite(chain.lower), chain.lower, -math.pi)
        hi = np.where(np.isfinite(chain.upper), chain.upper, math.pi)
        Q = rng.uniform(lo, hi, (args.steps, n))
        V = rng.uniform(-2, 2, (args.steps, n))
        T = rng.uniform(-5, 5, (args.steps, n))
        model, ws = chain.arrays, chain.workspace()
        body = chain.tool_body
        local = chain.tool_point
        bufs = (np.empty((n, n)), np.empty((n, n)), np.empty(n), np.empty(n),
                np.empty((3, n)), np.empty(3), np.empty(n))
        call = (model, ws, Q, V, T, body, local, *bufs)
        _loop(*call)                                  # compile / load the cache
        _python_calls(model, ws, Q[:10], V[:10], T[:10], body, local, *bufs)
        t_loop = _median_us(args.steps, args.repeat, _loop, *call)
        t_py = _median_us(args.steps, args.repeat, _python_calls, *call)
        line = f"{name:<6} n={n}  numba loop {t_loop:6.2f} µs/step   numba from Python " \
               f"{t_py:6.2f} µs/step"
        if pin is not None:
            pmodel = pin.buildModelFromUrdf(chain.path)
            pmodel.gravity.linear = np.array(chain.gravity)
            data = pmodel.createData()
            fid = pmodel.getFrameId(chain.tool_link, pin.FrameType.BODY)
            PQ = _pin_configurations(pmodel, Q)
            for k in range(20):                       # the same quantities, or no timing
                M = pin.crba(pmodel, data, PQ[k])
                M = np.triu(M) + np.triu(M, 1).T
                J = pin.computeFrameJacobian(pmodel, data, PQ[k], fid,
                                             pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
                pairs = ((chain.mass_matrix(Q[k]), M),
                         (chain.bias(Q[k], V[k]), pin.rnea(pmodel, data, PQ[k], V[k],
                                                           np.zeros(n))),
                         (chain.gravity_torque(Q[k]),
                          pin.computeGeneralizedGravity(pmodel, data, PQ[k])),
                         (chain.tool_jacobian(Q[k]), J))
                for got, ref in pairs:
                    if np.linalg.norm(got - ref) > 1e-10 * np.linalg.norm(ref):
                        ok = False
            t_pin = _median_us(args.steps, max(1, args.repeat // 2), _pinocchio_calls, pin,
                               pmodel, data, fid, PQ, V, T)
            line += f"   pinocchio {t_pin:6.2f} µs/step   ratio {t_pin / t_loop:5.1f}x"
        print(line)
    if not ok:
        print("numba and pinocchio disagree: not the same quantities", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
