"""The URDF serial chain (robot/chain.py) against Pinocchio, the closed-form 2R and energy
conservation (docs/model.md §10)."""

import math

import numpy as np
import pytest

from momsafe_cli.robot.arm import TABLE_II
from momsafe_cli.robot.chain import free_energy_history
from momsafe_cli.robot.registry import ROBOTS, load_robot
from momsafe_cli.robot.urdf import read_urdf

TOL = 1e-10


def _pinocchio():
    return pytest.importorskip(
        "pinocchio", reason="the Pinocchio cross-check needs the verify extra: "
                            "pip install '.[test,verify]'")


def _close(got, ref, what, tol=TOL):
    """|got − ref| within tol of |ref| (the quantity's norm; 1e-14 absolute for a zero)."""
    err = float(np.linalg.norm(np.asarray(got) - np.asarray(ref)))
    assert err <= tol * float(np.linalg.norm(ref)) + 1e-14, (what, err, np.linalg.norm(ref))


def _states(chain, rng, count):
    """Random joint positions within the limits (±π where there are none) and velocities."""
    lo = np.where(np.isfinite(chain.lower), chain.lower, -math.pi)
    hi = np.where(np.isfinite(chain.upper), chain.upper, math.pi)
    for _ in range(count):
        yield rng.uniform(lo, hi), rng.uniform(-2.0, 2.0, chain.n)


def _pin_model(pin, chain):
    model = pin.buildModelFromUrdf(chain.path)
    model.gravity.linear = np.array(chain.gravity)
    assert [model.names[i] for i in range(1, model.njoints)] == list(chain.joint_names)
    return model


def _pin_q(model, q):
    """Pinocchio's configuration of joint angles q (a continuous joint is (cos q, sin q))."""
    out = np.empty(model.nq)
    for i in range(1, model.njoints):
        j = model.joints[i]
        if j.nq == 2:
            out[j.idx_q:j.idx_q + 2] = math.cos(q[j.idx_v]), math.sin(q[j.idx_v])
        else:
            out[j.idx_q] = q[j.idx_v]
    return out


def _check_against_pinocchio(chain, states, rng):
    pin = _pinocchio()
    model = _pin_model(pin, chain)
    data = model.createData()
    LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    frame_ids = [model.getFrameId(f, pin.FrameType.BODY) for f in chain.frame_names]
    moving = [k for k, b in enumerate(chain.frame_body) if b >= 0]
    zero = np.zeros(chain.n)
    for q, v in states:
        pq = _pin_q(model, q)
        M = pin.crba(model, data, pq)
        M = np.triu(M) + np.triu(M, 1).T
        _close(chain.mass_matrix(q), M, "M")
        _close(chain.bias(q, v), pin.rnea(model, data, pq, v, zero), "h")
        _close(chain.gravity_torque(q), pin.computeGeneralizedGravity(model, data, pq), "g")
        C = pin.computeCoriolisMatrix(model, data, pq, v)
        _close(chain.coriolis_transpose(q, v), C.T @ v, "C^T qd")
        pin.forwardKinematics(model, data, pq, v, zero)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, pq)
        for name, fid in zip(chain.frame_names, frame_ids):
            R, p = chain.link_pose(q, name)
            _close(R, data.oMf[fid].rotation, f"R {name}")
            _close(p, data.oMf[fid].translation, f"p {name}")
        for k in rng.choice(moving, 2):
            name, fid = chain.frame_names[k], frame_ids[k]
            local = rng.uniform(-0.2, 0.2, 3)
            J6 = pin.getFrameJacobian(model, data, fid, LWA)
            oMf = data.oMf[fid]
            r = oMf.rotation @ local          # the point from the frame origin, world axes
            J = J6[:3] - np.cross(r, J6[3:].T).T
            _close(chain.point_jacobian(q, name, local), J, f"J {name}")
            _close(chain.point_position(q, name, local), oMf.translation + r, f"x {name}")
            acc = pin.getFrameClassicalAcceleration(model, data, fid, LWA)
            vel = pin.getFrameVelocity(model, data, fid, LWA)
            w, a = vel.angular, acc.angular
            expected = acc.linear + np.cross(a, r) + np.cross(w, np.cross(w, r))
            _close(chain.point_bias_acceleration(q, v, name, local), expected, f"Jdqd {name}")


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_shipped_robots_match_pinocchio(name):
    """200 random states: M, h, g, Cᵀq̇, every link's frame, the Jacobian, position and J̇q̇
    of random points on random links, each within 1e-10 of its norm."""
    chain = load_robot(name)
    rng = np.random.default_rng(19)
    _check_against_pinocchio(chain, _states(chain, rng, 200), rng)


def _random_urdf(rng, path):
    """A random chain: revolute, continuous, prismatic and fixed joints, random axes and
    placements, random inertias (a fixed link with mass on some bodies), a massless tool."""
    def xyz(scale):
        return " ".join(f"{x:.17g}" for x in rng.uniform(-scale, scale, 3))

    def inertial():
        A = rng.normal(size=(3, 3)) * 0.1
        I_ = A @ A.T + 1e-3 * np.eye(3)
        return (f'<inertial><origin xyz="{xyz(0.1)}" rpy="{xyz(math.pi)}"/>'
                f'<mass value="{rng.uniform(0.2, 3):.17g}"/>'
                f'<inertia ixx="{I_[0, 0]:.17g}" ixy="{I_[0, 1]:.17g}" ixz="{I_[0, 2]:.17g}" '
                f'iyy="{I_[1, 1]:.17g}" iyz="{I_[1, 2]:.17g}" izz="{I_[2, 2]:.17g}"/>'
                '</inertial>')

    parts = ['<robot name="random">', '<link name="l0"/>']
    n = int(rng.integers(2, 7))
    last = "l0"
    for i in range(1, n + 1):
        kind = rng.choice(["revolute", "continuous", "prismatic"])
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        limit = ('<limit lower="-1" upper="1" effort="10" velocity="2"/>'
                 if kind != "continuous" else "")
        parts += [f'<joint name="j{i}" type="{kind}"><parent link="{last}"/>'
                  f'<child link="l{i}"/><origin xyz="{xyz(0.3)}" rpy="{xyz(math.pi)}"/>'
                  f'<axis xyz="{" ".join(f"{a:.17g}" for a in axis)}"/>{limit}</joint>',
                  f'<link name="l{i}">{inertial()}</link>']
        last = f"l{i}"
        if rng.random() < 0.5:       # a rigid attachment, merged into l{i}
            parts += [f'<joint name="f{i}" type="fixed"><parent link="{last}"/>'
                      f'<child link="m{i}"/><origin xyz="{xyz(0.2)}" rpy="{xyz(math.pi)}"/>'
                      '</joint>', f'<link name="m{i}">{inertial()}</link>']
            if rng.random() < 0.5:
                last = f"m{i}"       # the next joint hangs from the attachment
    parts += [f'<joint name="tool_joint" type="fixed"><parent link="{last}"/>'
              f'<child link="tool"/><origin xyz="{xyz(0.1)}" rpy="{xyz(1)}"/></joint>',
              '<link name="tool"/>', "</robot>"]
    path.write_text("\n".join(parts))
    return path


@pytest.mark.parametrize("seed", range(12))
def test_random_chains_match_pinocchio(tmp_path, seed):
    """Fixed joints merged at any placement, continuous and prismatic joints, general axes:
    the same agreement on random chains (20 states each)."""
    rng = np.random.default_rng(seed)
    chain = read_urdf(_random_urdf(rng, tmp_path / "random.urdf"), tool_link="tool",
                      gravity=rng.uniform(-10, 10, 3))
    _check_against_pinocchio(chain, _states(chain, rng, 20), rng)


def test_the_2r_through_its_urdf_is_the_closed_form_arm():
    """paper-2r's chain = robot/arm.py's TABLE_II (M, C q̇, G, ∂K/∂θ, J, x, energy) to 1e-12,
    the 2R's plane (x, y) with gravity −y; z stays 0."""
    chain = load_robot("paper-2r")
    assert chain.joint_names == ("joint1", "joint2") and chain.tool_link == "tool"
    np.testing.assert_array_equal(chain.gravity, [0.0, -TABLE_II.g, 0.0])
    assert chain.total_mass == pytest.approx(TABLE_II.m1 + TABLE_II.m2, rel=1e-15)
    assert chain.reach == pytest.approx(TABLE_II.l1 + TABLE_II.l2, rel=1e-15)
    rng = np.random.default_rng(2)
    for _ in range(200):
        q = rng.uniform(-math.pi, math.pi, 2)
        v = rng.uniform(-3, 3, 2)
        _close(chain.mass_matrix(q), TABLE_II.mass_matrix(q), "M", 1e-12)
        _close(chain.coriolis(q, v), TABLE_II.coriolis(q, v), "C qd", 1e-12)
        _close(chain.gravity_torque(q), TABLE_II.gravity(q), "G", 1e-12)
        _close(chain.coriolis_transpose(q, v), TABLE_II.dkinetic_dtheta(q, v), "dK/dq", 1e-12)
        J = chain.tool_jacobian(q)
        _close(J[:2], TABLE_II.jacobian(q), "J", 1e-12)
        assert np.all(J[2] == 0.0)
        x = chain.tool_position(q)
        _close(x[:2], TABLE_II.forward_kinematics(q), "x", 1e-12)
        assert x[2] == 0.0
        assert chain.energy(q, v) == pytest.approx(TABLE_II.energy(q, v), rel=1e-12, abs=1e-14)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_coriolis_transpose_is_the_gradient_of_kinetic_energy(name):
    """Cᵀq̇ = ∂K/∂q (what the residual observer uses, docs/model.md §9.1), against a central
    difference of K = ½ q̇ᵀ M q̇."""
    chain = load_robot(name)
    rng = np.random.default_rng(5)
    for q, v in _states(chain, rng, 10):
        num = np.empty(chain.n)
        for i in range(chain.n):
            dq = np.zeros(chain.n)
            dq[i] = 1e-6
            num[i] = (v @ chain.mass_matrix(q + dq) @ v - v @ chain.mass_matrix(q - dq) @ v) \
                / 4e-6
        # the difference's rounding: ~1e-16 K / 1e-6
        kinetic = 0.5 * v @ chain.mass_matrix(q) @ v
        err = np.linalg.norm(chain.coriolis_transpose(q, v) - num)
        assert err <= 1e-7 * np.linalg.norm(num) + 1e-9 * kinetic, (err, num)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_forward_dynamics_inverts_the_equation_of_motion(name):
    chain = load_robot(name)
    rng = np.random.default_rng(7)
    for q, v in _states(chain, rng, 20):
        tau = rng.uniform(-5, 5, chain.n)
        qdd = chain.joint_acceleration(q, v, tau)
        _close(chain.mass_matrix(q) @ qdd + chain.bias(q, v), tau, "M qdd + h", 1e-12)


def _free_drift(chain, q, v, dt, seconds):
    e = free_energy_history(chain.arrays, chain.workspace(), q, v, dt, round(seconds / dt))
    kinetic = chain.energy(q, v) - chain.energy(q, np.zeros(chain.n))
    return float(np.max(np.abs(e - e[0]))) / kinetic


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_free_motion_conserves_energy_to_the_integrators_order(name):
    """No torque, no friction: RK4 at 0.1 ms keeps the energy within 1e-6 of the initial
    kinetic energy over 2 s, and the drift falls ~16x per step halving (4th order)."""
    chain = load_robot(name)
    rng = np.random.default_rng(11)
    q, v = next(_states(chain, rng, 1))
    v = 0.5 * v
    assert _free_drift(chain, q, v, 1e-4, 2.0) < 1e-6
    drifts = [_free_drift(chain, q, v, dt, 1.0) for dt in (4e-3, 2e-3, 1e-3)]
    for coarse, fine in zip(drifts, drifts[1:]):
        assert 10.0 < coarse / fine < 25.0, drifts


def test_locked_off_chain_joints_are_merged_at_zero(tmp_path):
    """The Panda with its prismatic fingers (as franka_ros ships it): the fingers are off the
    path base -> tool, so they are held at zero and merged; the dynamics are the shipped
    file's, where they are fixed."""
    shipped = load_robot("panda")
    text = ROBOTS["panda"].path.read_text()
    for k, axis in ((1, "0 1 0"), (2, "0 -1 0")):
        old = f'<joint name="panda_finger_joint{k}" type="fixed">'
        assert old in text
        text = text.replace(old, f'<joint name="panda_finger_joint{k}" type="prismatic">'
                                 f'<axis xyz="{axis}"/><limit lower="0" upper="0.04" '
                                 'effort="100" velocity="0.2"/>')
    path = tmp_path / "panda_fingers.urdf"
    path.write_text(text)
    chain = load_robot(path, tool_link="panda_hand_tcp")
    assert chain.locked_joints == ("panda_finger_joint1", "panda_finger_joint2")
    assert chain.n == 7 and chain.joint_names == shipped.joint_names
    q = np.linspace(-1, 1, 7)
    np.testing.assert_allclose(chain.mass_matrix(q), shipped.mass_matrix(q), rtol=0,
                               atol=1e-15)
    np.testing.assert_allclose(chain.tool_position(q), shipped.tool_position(q), rtol=0,
                               atol=1e-15)


def test_default_tool_link_is_the_end_of_the_chain():
    """Without --tool-link: the last moving link, then down single fixed children (the 2R:
    tool; the UR5's wrist_3_link has two fixed children, ee_link and tool0: it stays)."""
    assert read_urdf(ROBOTS["paper-2r"].path).tool_link == "tool"
    assert read_urdf(ROBOTS["ur5"].path).tool_link == "wrist_3_link"
    assert read_urdf(ROBOTS["panda"].path).tool_link == "panda_hand"


def test_a_tool_on_an_inner_link_locks_the_joints_beyond_it():
    chain = load_robot("ur5", tool_link="forearm_link")
    assert chain.joint_names == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint")
    assert chain.locked_joints == ("wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
    full = load_robot("ur5")
    assert chain.total_mass == pytest.approx(full.total_mass, rel=1e-15)


def test_shipped_robots_are_package_data():
    """Every shipped URDF is found through importlib.resources, and pyproject's package-data
    globs name it (what `pip install .` puts in the wheel)."""
    import fnmatch
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    globs = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"]["momsafe_cli.robot"]
    on_disk = sorted(p.name for p in (root / "momsafe_cli/robot/urdf").iterdir())
    assert sorted(e.file for e in ROBOTS.values()) == on_disk
    for entry in ROBOTS.values():
        assert entry.path.is_file()
        assert any(fnmatch.fnmatch(f"urdf/{entry.file}", g) for g in globs)
        text = entry.path.read_text()
        assert "Source:" in text and "Licen" in text and "<mesh" not in text
