"""The 2R arm model against Pinocchio (an independent rigid-body library) and energy
conservation."""

import math

import numpy as np
import pytest

from momsafe_cli.errors import ParameterError
from momsafe_cli.robot.arm import (
    TABLE_II,
    ArmParams,
    arm_constants,
    free_energy_history,
    heun_step,
    heun_step_sc,
    joint_acceleration,
    pose_sc,
)


def _pinocchio():
    return pytest.importorskip(
        "pinocchio", reason="the Pinocchio cross-check needs the verify extra: "
                            "pip install '.[test,verify]'")


def _pin_model(pin, arm: ArmParams):
    model = pin.Model()
    model.gravity.linear = np.array([0.0, -arm.g, 0.0])
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "joint1")
    # Inertia about the CoM: only Izz matters for rotations about z; small Ixx, Iyy.
    def inertia(m, r, izz):
        I3 = np.diag([1e-6, 1e-6, izz])
        return pin.Inertia(m, np.array([r, 0.0, 0.0]), I3)
    model.appendBodyToJoint(j1, inertia(arm.m1, arm.r1, arm.I1), pin.SE3.Identity())
    place2 = pin.SE3(np.eye(3), np.array([arm.l1, 0.0, 0.0]))
    j2 = model.addJoint(j1, pin.JointModelRZ(), place2, "joint2")
    model.appendBodyToJoint(j2, inertia(arm.m2, arm.r2, arm.I2), pin.SE3.Identity())
    fid = model.addFrame(pin.Frame("ee", j2, 0, pin.SE3(np.eye(3), np.array([arm.l2, 0, 0])),
                                   pin.FrameType.OP_FRAME))
    return model, fid


ARMS = [TABLE_II,
        ArmParams(l1=0.3, l2=0.25, m1=2.1, m2=1.3, r1=0.14, r2=0.11, I1=0.02, I2=0.011, g=9.81)]


@pytest.mark.parametrize("arm", ARMS, ids=["table2", "general"])
def test_dynamics_match_pinocchio(arm):
    pin = _pinocchio()
    model, fid = _pin_model(pin, arm)
    data = model.createData()
    rng = np.random.default_rng(1)
    for _ in range(25):
        q = rng.uniform(-math.pi, math.pi, 2)
        v = rng.uniform(-3, 3, 2)
        M_pin = pin.crba(model, data, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        G_pin = pin.computeGeneralizedGravity(model, data, q)
        nle = pin.rnea(model, data, q, v, np.zeros(2))  # C v + G
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J_pin = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        x_pin = data.oMf[fid].translation
        # rotational inertia of the tiny Ixx/Iyy does not enter rotations about z
        np.testing.assert_allclose(arm.mass_matrix(q), M_pin, atol=1e-9, rtol=0)
        np.testing.assert_allclose(arm.gravity(q), G_pin, atol=1e-9, rtol=0)
        np.testing.assert_allclose(arm.coriolis(q, v), nle - G_pin, atol=1e-9, rtol=0)
        np.testing.assert_allclose(arm.jacobian(q), J_pin[:2, :], atol=1e-9, rtol=0)
        np.testing.assert_allclose(arm.forward_kinematics(q), x_pin[:2], atol=1e-9, rtol=0)


@pytest.mark.parametrize("arm", ARMS, ids=["table2", "general"])
def test_joint_acceleration_matches_pinocchio_forward_dynamics(arm):
    """The closed loop's θ'' (pose_sc, M⁻¹, C, G, Jᵀ F) against Pinocchio's ABA."""
    pin = _pinocchio()
    model, fid = _pin_model(pin, arm)
    data = model.createData()
    P = arm.as_array()
    rng = np.random.default_rng(3)
    for _ in range(25):
        q = rng.uniform(-math.pi, math.pi, 2)
        v = rng.uniform(-3, 3, 2)
        tau = rng.uniform(-5, 5, 2)
        f = rng.uniform(-20, 20, 2)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:2]
        expected = pin.aba(model, data, q, v, tau + J.T @ f)
        got = joint_acceleration(q[0], q[1], v[0], v[1], tau[0], tau[1], f[0], f[1], P)
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("arm", ARMS, ids=["table2", "general"])
def test_pose_quantities_are_the_matrix_methods(arm):
    """pose_sc (what the closed loop evaluates once per pose) = the checked matrix methods."""
    C = arm_constants(arm.as_array())
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = rng.uniform(-math.pi, math.pi, 2)
        x, y, j11, j12, j21, j22, m11, m12, m22, h, g1, g2 = pose_sc(
            math.sin(q[0]), math.cos(q[0]), math.sin(q[1]), math.cos(q[1]), C)
        np.testing.assert_allclose([x, y], arm.forward_kinematics(q), rtol=0, atol=1e-15)
        np.testing.assert_allclose([[j11, j12], [j21, j22]], arm.jacobian(q), rtol=0, atol=1e-15)
        np.testing.assert_allclose([[m11, m12], [m12, m22]], arm.mass_matrix(q), rtol=1e-15)
        np.testing.assert_allclose([g1, g2], arm.gravity(q), rtol=0, atol=1e-13)
        w = rng.uniform(-3, 3, 2)
        np.testing.assert_allclose(arm.coriolis(q, w), [-h * w[1] * (2 * w[0] + w[1]),
                                                        h * w[0] ** 2], rtol=1e-15)


def test_heun_step_is_the_explicit_trapezoid():
    """heun_step_sc (the closed loop's step, predictor trig from the caller) is Heun's method
    on joint_acceleration with τ and F_ext held."""
    P = TABLE_II.as_array()
    th = np.array([-0.4, 1.1])
    w = np.array([0.7, -1.3])
    tau, f, dt = (0.3, -0.2), (-4.0, 1.0), 1e-3
    a = np.array(joint_acceleration(*th, *w, *tau, *f, P))
    q = w + dt * a
    b = np.array(joint_acceleration(*(th + dt * w), *q, *tau, *f, P))
    expected = np.concatenate([th + 0.5 * dt * (w + q), w + 0.5 * dt * (a + b)])
    p = th + dt * w
    got = heun_step_sc(*th, *w, *a, math.sin(p[0]), math.cos(p[0]), math.sin(p[1]),
                       math.cos(p[1]), *tau, *f, dt, arm_constants(P))
    np.testing.assert_allclose(got, expected, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(heun_step(*th, *w, *a, *tau, *f, dt, P), expected, rtol=1e-15,
                               atol=1e-15)


def test_dkinetic_is_partial_of_kinetic_energy():
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = rng.uniform(-3, 3, 2)
        v = rng.uniform(-3, 3, 2)
        h = 1e-6
        num = []
        for i in range(2):
            dq = np.zeros(2)
            dq[i] = h
            kp = 0.5 * v @ TABLE_II.mass_matrix(q + dq) @ v
            km = 0.5 * v @ TABLE_II.mass_matrix(q - dq) @ v
            num.append((kp - km) / (2 * h))
        np.testing.assert_allclose(TABLE_II.dkinetic_dtheta(q, v), num, atol=1e-8)


def test_regularised_operational_inertia_at_singular_start():
    """At the stretched start J M⁻¹ Jᵀ is singular; eq. 27 makes M̄ finite."""
    lam = TABLE_II.operational_inertia([-math.pi / 2, 0.0])
    assert np.all(np.isfinite(lam))
    a = np.linalg.inv(lam)
    assert a[1, 1] == pytest.approx(0.0645, rel=1e-9)   # added α − det with det = 0


def test_unforced_arm_conserves_energy_second_order():
    """τ = 0 with gravity: energy drift falls ~4x per halving (Heun's method is 2nd order)."""
    P = TABLE_II.as_array()
    th = (-0.3, 0.8)
    T = 2.0
    drifts = []
    for dt in (2e-3, 1e-3, 5e-4):
        e = free_energy_history(th[0], th[1], 1.0, -2.0, dt, round(T / dt), P)
        drifts.append(np.max(np.abs(e - e[0])))
    e0 = free_energy_history(th[0], th[1], 1.0, -2.0, 1e-3, 1, P)[0]
    assert drifts[-1] < 1e-4 * abs(e0) + 1e-3
    r1, r2 = drifts[0] / drifts[1], drifts[1] / drifts[2]
    assert 3.0 < r1 < 5.5 and 3.0 < r2 < 5.5, drifts


@pytest.mark.parametrize("kw", [{"m1": -1.0}, {"l2": 0.0}, {"I1": -0.1}, {"g": float("nan")}])
def test_non_physical_arm_rejected(kw):
    with pytest.raises(ParameterError):
        ArmParams(**kw)
