"""The 2R arm model against Pinocchio (an independent rigid-body library) and energy conservation."""

import math

import numpy as np
import pytest

from momsafe_cli.errors import ParameterError
from momsafe_cli.robot.arm import TABLE_II, ArmParams, free_energy_history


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
        e = free_energy_history(th[0], th[1], 1.0, -2.0, dt, int(round(T / dt)), P)
        drifts.append(np.max(np.abs(e - e[0])))
    assert drifts[-1] < 1e-4 * abs(free_energy_history(th[0], th[1], 1.0, -2.0, 1e-3, 1, P)[0]) + 1e-3
    r1, r2 = drifts[0] / drifts[1], drifts[1] / drifts[2]
    assert 3.0 < r1 < 5.5 and 3.0 < r2 < 5.5, drifts


@pytest.mark.parametrize("kw", [{"m1": -1.0}, {"l2": 0.0}, {"I1": -0.1}, {"g": float("nan")}])
def test_non_physical_arm_rejected(kw):
    with pytest.raises(ParameterError):
        ArmParams(**kw)
