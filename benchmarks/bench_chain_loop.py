"""Benchmark of the closed loop over a URDF chain (sim/chain_kernel.py; not a test).

Prints, for each spatial scenario (``panda-clamp``, ``ur5-clamp``, 20 s at dt = 0.1 ms) and
strategy: ``simulate()`` after warm-up (the median of ``--repeat`` runs) and a lean loop in the
same process that does only the dynamics the run needs, for the same number of steps: per
step two dynamics evaluations (Heun's), each the pose, M, h, the tool point's Jacobian and one
Cholesky factorisation and solve.  The ratio is the loop's cost over that floor (target: the
20 s Panda run <= 2 s, and <= 1.5 x the lean loop).  Also the paper's 2R through the chain
against its closed form (``--robot paper-2r``).

    python benchmarks/bench_chain_loop.py [--repeat R] [--strategies adjust bounded]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
from numba import njit

from momsafe_cli.robot.chain import (
    bias_torque,
    cholesky,
    cholesky_solve,
    mass_matrix,
    point_jacobian,
    point_position,
    update_pose,
)
from momsafe_cli.sim import SimConfig, simulate
from momsafe_cli.sim.chain_run import robot_chain
from momsafe_cli.sim.closed_loop import case_config
from momsafe_cli.sim.scenario import ARM_POSES, get_scenario


@njit(cache=True, nogil=True)
def lean_dynamics(model, ws, body, local, q0, steps, dt):
    """The dynamics alone of a Heun loop: two evaluations a step, τ = g(q0)-free (τ = 0 but
    for a damping that keeps the state bounded) [-]; returns a checksum."""
    n = q0.shape[0]
    q, w = q0.copy(), np.zeros(n)
    M, L = np.zeros((n, n)), np.zeros((n, n))
    h, a, p, J = np.zeros(n), np.zeros(n), np.zeros(3), np.zeros((3, n))
    s = 0.0
    for _k in range(steps):
        for _e in range(2):
            update_pose(model, q, ws)
            mass_matrix(model, ws, M)
            bias_torque(model, ws, w, h)
            point_position(ws, body, local, p)
            point_jacobian(model, ws, body, p, J)
            cholesky(M, L)
            for i in range(n):
                a[i] = -h[i] - 5.0 * w[i]
            cholesky_solve(L, a, a)
        for i in range(n):
            w[i] += dt * a[i]
            q[i] += dt * w[i]
        s += p[2]
    return s


def _median(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--strategies", nargs="+", default=["adjust", "bounded"])
    args = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f} at the start")
    for name in ("panda-clamp", "ur5-clamp"):
        robot = name.split("-")[0]
        chain = robot_chain(robot)
        for case in args.strategies:
            cfg = case_config(case, SimConfig(scenario=get_scenario(name)))
            simulate(cfg)                                         # warm-up (compile, cache)
            t_sim = _median(lambda cfg=cfg: simulate(cfg), args.repeat)
            outcome = simulate(cfg).summary
            ended = (f", {outcome['outcome']} at {outcome['end_s']:g} s"
                     if outcome["outcome"] == "diverged" else "")
            steps = cfg.n_steps
            q0 = np.array(ARM_POSES[robot])
            args_lean = (chain.arrays, chain.workspace(), chain.tool_body, chain.tool_point,
                         q0, steps, cfg.dt)
            lean_dynamics(*args_lean)
            t_lean = _median(lambda a=args_lean: lean_dynamics(*a), args.repeat)
            print(f"{name:<12} {case:<8} 20 s ({steps:,} steps): simulate() {t_sim:6.3f} s "
                  f"({1e6 * t_sim / steps:.2f} µs a step), lean dynamics {t_lean:6.3f} s, "
                  f"ratio {t_sim / t_lean:.2f}{ended}")
    fast = SimConfig()
    chain2r = SimConfig(robot="paper-2r")
    simulate(fast)
    simulate(chain2r)
    t_fast = _median(lambda: simulate(fast), args.repeat)
    t_chain = _median(lambda: simulate(chain2r), args.repeat)
    print(f"paper-clamp  adjust   closed form {t_fast:6.3f} s, the 2R's URDF chain "
          f"{t_chain:6.3f} s")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
