"""The loop's physics blocks outside the controller: joint friction, the encoder, the torque's
delay and noise (sim/nonideal.py), the free human (sim/environment.py) and the contact's load
on the arm (sim/contact.py), each against its definition in docs/model.md §5."""

import math

import numpy as np
import pytest

from momsafe_cli.robot.arm import ArmParams, arm_constants
from momsafe_cli.sim.contact import CIRCLE, PLANE, contact_load, end_effector_equivalent
from momsafe_cli.sim.environment import free_human_step
from momsafe_cli.sim.nonideal import (
    FRICTION_SMOOTHING,
    applied_torque,
    encoder_reading,
    friction_torque,
)

NO_NOISE = np.zeros((0, 2))


@pytest.mark.parametrize("w", [-3.0, -0.02, -1e-4, 0.0, 1e-4, 0.005, 2.0])
def test_friction_opposes_the_motion(w):
    f1, f2 = friction_torque(w, -w, 0.05, 0.01)
    assert f1 == pytest.approx(0.05 * math.tanh(w / FRICTION_SMOOTHING) + 0.01 * w, abs=1e-15)
    assert f2 == -f1 and f1 * w >= 0.0
    if abs(w) > 100 * FRICTION_SMOOTHING:           # Coulomb at full strength
        assert f1 == pytest.approx(math.copysign(0.05, w) + 0.01 * w, rel=1e-12)


def test_encoder_reads_noisy_quantised_angles():
    assert encoder_reading(0.3, -1.2, NO_NOISE, 5, 0.0) == (0.3, -1.2)
    noise = np.random.default_rng(1).standard_normal((10, 2)) * 1e-3
    for res in (0.0, 1e-4, 1e-2):
        for k in range(10):
            t1, t2 = encoder_reading(0.3, -1.2, noise, k, res)
            want = np.array([0.3, -1.2]) + noise[k]
            if res > 0.0:
                assert abs(t1 / res - round(t1 / res)) < 1e-9
                assert np.all(np.abs(np.array([t1, t2]) - want) <= res / 2 + 1e-15)
            else:
                assert (t1, t2) == tuple(want)


@pytest.mark.parametrize("delay", [0, 1, 3, 7])
def test_the_torque_arrives_delay_steps_late(delay):
    buf = np.zeros((delay + 1, 2))
    noise = np.full((40, 2), 0.5)
    got = [applied_torque(float(k), -float(k), buf, k, delay, NO_NOISE) for k in range(20)]
    assert [a for a, _b in got] == [float(max(k - delay, 0)) for k in range(20)]
    assert all(b == -a for a, b in got)
    buf[:] = 0.0
    assert applied_torque(2.0, 1.0, buf, 0, delay, noise) == (2.5, 1.5)


def test_a_free_human_takes_the_impulse():
    """m_H Δv = F (n·u) dt each step, the displacement the trapezoid of the velocities."""
    m, dt = 3.0, 1e-4
    nx, ny = math.cos(0.3), math.sin(0.3)
    shift, v, impulse = 0.0, 0.0, 0.0
    for k in range(1000):
        force = 20.0 * math.sin(k * 0.003) ** 2
        v0 = v
        shift1, v = free_human_step(shift, v, force, nx, ny, 1.0, 0.0, 1.0 / m, dt)
        assert shift1 - shift == pytest.approx(0.5 * dt * (v0 + v), rel=1e-12)
        shift = shift1
        impulse += force * dt
    assert m * v == pytest.approx(impulse * nx, rel=1e-12)


def _arm_jacobians(th1, th2, link, s, arm):
    s1, c1 = math.sin(th1), math.cos(th1)
    s12, c12 = math.sin(th1 + th2), math.cos(th1 + th2)
    j = np.array([[-arm.l1 * s1 - arm.l2 * s12, -arm.l2 * s12],
                  [arm.l1 * c1 + arm.l2 * c12, arm.l2 * c12]])
    if link == 1:
        jc = np.array([[-s * s1, 0.0], [s * c1, 0.0]])
    else:
        jc = np.array([[-arm.l1 * s1 - s * s12, -s * s12], [arm.l1 * c1 + s * c12, s * c12]])
    return j, jc


@pytest.mark.parametrize("seed", range(5))
def test_the_contact_load_on_a_link_and_at_the_end_effector(seed):
    """τ_ext = J_cᵀ F at the contact point, and F_ext = J⁻ᵀ τ_ext its end-effector
    equivalent; on a plane the contact point is the end effector."""
    rng = np.random.default_rng(seed)
    arm = ArmParams()
    C = arm_constants(arm.as_array())
    th1, th2 = rng.uniform(-1.5, 1.5), rng.uniform(0.3, 2.5)
    s1, c1, s2, c2 = math.sin(th1), math.cos(th1), math.sin(th2), math.cos(th2)
    force, phi = rng.uniform(0.0, 50.0), rng.uniform(0, 2 * math.pi)
    nx, ny = math.cos(phi), math.sin(phi)
    for link in (1, 2):
        s = rng.uniform(0.0, arm.l1 if link == 1 else arm.l2)
        j, jc = _arm_jacobians(th1, th2, link, s, arm)
        fcx, fcy, t1, t2, fx, fy = contact_load(CIRCLE, force, nx, ny, link, s, s1, c1, s2, c2,
                                                C, *j.ravel())
        assert (fcx, fcy) == (-force * nx, -force * ny)
        np.testing.assert_allclose([t1, t2], jc.T @ [fcx, fcy], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose([fx, fy], np.linalg.solve(j.T, [t1, t2]), rtol=1e-9,
                                   atol=1e-9)
    j, _jc = _arm_jacobians(th1, th2, 2, arm.l2, arm)
    fcx, fcy, t1, t2, fx, fy = contact_load(PLANE, force, nx, ny, 0, 0.0, s1, c1, s2, c2, C,
                                            *j.ravel())
    assert (fx, fy) == (fcx, fcy)
    np.testing.assert_allclose([t1, t2], j.T @ [fcx, fcy], rtol=1e-12, atol=1e-12)


def test_a_singular_jacobian_has_no_end_effector_equivalent():
    assert end_effector_equivalent(1.0, 2.0, 0.5, 1.0, 3.0, 4.0) == (0.0, 0.0)
