"""The n-joint blocks composed into a closed loop on the Panda (docs/model.md §11): the
momentum controller with C_ff tracks a Cartesian step, the null-space posture moves the
redundant joints towards q0 without disturbing it, the residual observer stays at zero in
free motion and follows τ_ext = J_cᵀ F under a force at a link point.  A Python loop over the
compiled blocks and the chain's forward dynamics (semi-implicit Euler at 0.1 ms)."""

import numpy as np
import pytest

from momsafe_cli.control import task, vector
from momsafe_cli.robot.chain import (
    cholesky,
    coriolis_transpose,
    gravity_torque,
    joint_acceleration,
    mass_matrix,
    point_jacobian,
    point_position,
    update_pose,
)
from momsafe_cli.robot.registry import load_robot
from momsafe_cli.sim import contact3d

DT = 1e-4
KP, KD, GC, KO = 1600.0, 80.0, 100.0, 100.0


def _run(chain, q_init, q0, x_goal, steps, force=None, force_from=0, link=None, local=None,
         project=True):
    """Run the loop; returns the histories (task error, |q − q0|, r, τ_ext) per step."""
    n, m = chain.n, 3
    model, ws, tw = chain.arrays, chain.workspace(), task.make_task_workspace(n, m)
    q, qd = q_init.copy(), np.zeros(n)
    M, L, Mc, Lc = (np.empty((n, n)) for _ in range(4))
    dk, g, tau, tref, u, tau0, tn, pg, r, ri, qdd, te = (np.empty(n) for _ in range(12))
    J3, Jc = np.empty((3, n)), np.empty((3, n))
    x, e, v, p, zero_m, p3, pc = (np.zeros(3) for _ in range(7))
    Ar, Mbar = np.empty((m, m)), np.empty((m, m))
    kq, dq = task.posture_gains(chain.mass_matrix(q0))
    kp, kd, ko = np.full(m, KP), np.full(m, KD), np.full(n, KO)
    z = np.zeros(n)
    ie = np.zeros(m)
    oi = np.zeros(n)
    zero_n = np.zeros(n)
    out = {"e": [], "posture": [], "r": [], "tau_ext": [], "q": []}
    for k in range(steps):
        update_pose(model, q, ws)
        mass_matrix(model, ws, M)
        coriolis_transpose(model, ws, qd, dk)
        gravity_torque(model, ws, g)
        point_position(ws, chain.tool_body, chain.tool_point, p3)
        point_jacobian(model, ws, chain.tool_body, p3, J3)
        assert cholesky(M, L)
        ok, lifted = task.operational_inertia(L, J3, task.REG_FLOOR, 0.0645, task.TASK_FLOOR,
                                              Ar, Mbar, tw)
        assert ok
        x[:] = p3
        vector.tracking_error(x_goal, zero_m, x, e)
        vector.reference_velocity(zero_m, zero_m, e, ie, kd, kp, v)
        vector.momentum_reference(Mbar, v, zero_m, False, p)
        task.jacobian_transpose_apply(J3, p, u)
        if k == 0:
            z[:] = u                                  # τ_ref(0) = 0
        vector.pseudo_derivative(u, z, GC, tref)
        vector.compensator_torque(tref, dk, g, tau)
        task.posture_torque(q, qd, q0, kq, dq, tau0)
        task.null_space_torque(J3, Mbar, lifted, tau0, tn, tw)
        tau += tn if project else tau0
        vector.generalized_momentum(M, qd, pg)
        vector.residual_output(pg, zero_n, oi, ko, r)
        vector.residual_rate(tau, dk, g, r, ri)
        te[:] = 0.0
        if force is not None and k >= force_from:
            k_link = chain.link_names.index(link)
            point_position(ws, k_link, local, pc)
            contact3d.contact_torque(model, ws, k_link, pc, force, Jc, te)
        out["e"].append(float(np.linalg.norm(e)))
        out["posture"].append(float(np.linalg.norm(q - q0)))
        out["r"].append(r.copy())
        out["tau_ext"].append(te.copy())
        out["q"].append(q.copy())
        # advance: the controller's states by forward Euler, the arm semi-implicitly
        ie += DT * e
        z += DT * tref
        oi += DT * ri
        assert joint_acceleration(model, ws, q, qd, tau + te, Mc, Lc, qdd)
        qd += DT * qdd
        q += DT * qd
    return {k: np.array(val) for k, val in out.items()}


@pytest.fixture(scope="module")
def panda_setup():
    chain = load_robot("panda")
    q_init = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    J = chain.tool_jacobian(q_init)
    null = np.linalg.svd(J)[2][-1]                    # a self-motion direction
    q0 = q_init + 0.15 * null
    x_goal = chain.tool_position(q_init) + np.array([0.02, -0.01, 0.015])
    return chain, q_init, q0, x_goal


def test_step_tracked_and_no_phantom(panda_setup):
    """A 27 mm Cartesian step is tracked to 0.1 % within 0.5 s with the posture on, and the
    residual stays at zero in free motion (the model is the plant's)."""
    chain, q_init, q0, x_goal = panda_setup
    h = _run(chain, q_init, q0, x_goal, 5000)
    assert h["e"][0] > 0.025
    assert h["e"][-1] < 1e-3 * h["e"][0]
    assert np.abs(h["r"]).max() < 0.02                # [N*m]


def _posture_state(chain, q, q0, kq):
    """The posture energy ½ (q − q0)ᵀ K_q (q − q0) [J] and |N τ0| / |τ0| at q."""
    d = q0 - q
    J, M = chain.tool_jacobian(q), chain.mass_matrix(q)
    t0 = kq * d
    A = J @ np.linalg.solve(M, J.T)
    nt = t0 - J.T @ np.linalg.solve(A, J @ np.linalg.solve(M, t0))
    return 0.5 * d @ t0, np.linalg.norm(nt) / np.linalg.norm(t0)


def test_posture_moves_the_redundant_joints_only(panda_setup):
    """Holding the tool where it is with q0 off along a self-motion (0.15 rad) and partly
    against the task (0.05 rad along the task's directions): the arm moves along its
    self-motion to where the posture energy ½ (q − q0)ᵀ K_q (q − q0) is least (N τ0 → 0; the
    energy falls 3×) while the tool stays within 0.1 mm.  Without the projection the same
    posture pulls the tool away."""
    chain, q_init, _, _ = panda_setup
    vt = np.linalg.svd(chain.tool_jacobian(q_init))[2]
    q0 = q_init + 0.15 * vt[-1] + 0.05 * vt[0]
    kq, _ = task.posture_gains(chain.mass_matrix(q0))
    h = _run(chain, q_init, q0, chain.tool_position(q_init), 5000)
    v_start, n_start = _posture_state(chain, q_init, q0, kq)
    v_end, n_end = _posture_state(chain, h["q"][-1], q0, kq)
    assert v_end < 0.4 * v_start
    assert n_start > 0.5 and n_end < 0.1
    assert h["e"].max() < 1e-4
    assert np.abs(h["r"]).max() < 0.02
    raw = _run(chain, q_init, q0, chain.tool_position(q_init), 2000, project=False)
    assert raw["e"].max() > 5 * h["e"].max()


def test_residual_follows_a_link_force(panda_setup):
    """A 15 N force on link 5 from 0.1 s: r = K_O/(s + K_O) τ_ext, so 0.2 s (20 time
    constants) later r equals τ_ext to 0.5 % of its size."""
    chain, q_init, q0, x_goal = panda_setup
    F = np.array([0.0, 15.0, -5.0])
    steps, on = 3000, 1000
    h = _run(chain, q_init, q0, chain.tool_position(q_init), steps, force=F, force_from=on,
             link="panda_link5", local=np.array([0.0, 0.05, -0.1]))
    te, r = h["tau_ext"], h["r"]
    size = np.linalg.norm(te[-1])
    assert size > 1.0
    assert np.linalg.norm(r[-1] - te[-1]) < 5e-3 * size
    # the first-order lag: after one time constant 1/K_O, 1 − e⁻¹ of the step
    k1 = on + int(round(1.0 / KO / DT))
    frac = (r[k1] @ te[k1]) / (te[k1] @ te[k1])
    assert abs(frac - (1 - np.exp(-1.0))) < 0.03
