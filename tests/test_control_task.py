"""Operational-space blocks over n joints and an m-axis task (control/task.py; docs/model.md
§11.1–11.3, §11.5): the 2R's eq. 27 path against robot/arm.py, the eigenvalue floor, the
null-space posture and the reflected mass against Pinocchio."""

import math

import numpy as np
import pytest

from momsafe_cli.control import task
from momsafe_cli.errors import ParameterError
from momsafe_cli.robot import arm
from momsafe_cli.robot.arm import TABLE_II
from momsafe_cli.robot.chain import (
    cholesky,
    coriolis_transpose,
    mass_matrix,
    point_jacobian,
    point_position,
    update_pose,
)
from momsafe_cli.robot.registry import load_robot

ALPHA = 0.0645


def _states(chain, rng, count):
    lo = np.where(np.isfinite(chain.lower), chain.lower, -math.pi)
    hi = np.where(np.isfinite(chain.upper), chain.upper, math.pi)
    for _ in range(count):
        yield rng.uniform(lo, hi), rng.uniform(-2.0, 2.0, chain.n)


class _Pose:
    """M, its Cholesky factor and the tool Jacobian (m rows) of a chain at q."""

    def __init__(self, chain, q, m=3):
        self.ws = chain.workspace()
        update_pose(chain.arrays, np.asarray(q, dtype=float), self.ws)
        n = chain.n
        self.M = np.empty((n, n))
        mass_matrix(chain.arrays, self.ws, self.M)
        self.L = np.empty((n, n))
        assert cholesky(self.M, self.L)
        p = np.empty(3)
        point_position(self.ws, chain.tool_body, chain.tool_point, p)
        J3 = np.empty((3, n))
        point_jacobian(chain.arrays, self.ws, chain.tool_body, p, J3)
        self.J = np.ascontiguousarray(J3[:m])
        self.tw = task.make_task_workspace(n, m)


@pytest.fixture(scope="module")
def two_r():
    return load_robot("paper-2r")


@pytest.fixture(scope="module", params=["panda", "ur5"])
def spatial(request):
    return load_robot(request.param)


def test_sym_eigen_against_numpy():
    rng = np.random.default_rng(1)
    for k in (1, 2, 3, 4):
        for _ in range(200):
            G = rng.normal(size=(k, k)) * 10.0 ** rng.uniform(-3, 3)
            A = G @ G.T
            if rng.random() < 0.3:            # repeated and zero eigenvalues
                A = np.diag(rng.choice([0.0, 1.0, 2.0], k))
            w, V, B = np.empty(k), np.empty((k, k)), np.empty((k, k))
            task.sym_eigen(A, w, V, B)
            scale = max(np.abs(A).max(), 1e-300)
            assert np.allclose(np.sort(w), np.linalg.eigvalsh(A), atol=1e-13 * scale)
            assert np.allclose(V.T @ V, np.eye(k), atol=1e-13)
            assert np.allclose(V @ np.diag(w) @ V.T, A, atol=1e-13 * scale)


def test_eq27_path_is_the_2r_closed_form(two_r):
    """m = 2, REG_EQ27: A, A_r and M̄ are robot/arm.py's (inverse_operational_inertia,
    regularise, inverse_sym2) to 1e-12 over random 2R states, the singular start and the
    stretched arm included."""
    P = TABLE_II.as_array()
    rng = np.random.default_rng(2)
    qs = [rng.uniform(-math.pi, math.pi, 2) for _ in range(300)]
    qs += [np.array([-math.pi / 2, 0.0]), np.array([0.3, 1e-7]), np.array([1.0, math.pi - 1e-6])]
    lifted = 0
    for q in qs:
        pose = _Pose(two_r, q, m=2)
        Ar = np.empty((2, 2))
        Mbar = np.empty((2, 2))
        ok, up = task.operational_inertia(pose.L, pose.J, task.REG_EQ27, ALPHA, 0.0, Ar,
                                          Mbar, pose.tw)
        a11, a12, a22 = arm.inverse_operational_inertia(q[0], q[1], P, ALPHA)
        ref = np.array([[a11, a12], [a12, a22]])
        assert np.abs(Ar - ref).max() <= 1e-12 * np.abs(ref).max(), q
        det = a11 * a22 - a12 * a12
        assert ok == (det > 1e-12 * (a11 * a11 + a22 * a22)), q
        if ok:
            l11, l12, l22 = arm.inverse_sym2(a11, a12, a22)
            lref = np.array([[l11, l12], [l12, l22]])
            assert np.abs(Mbar - lref).max() <= 1e-12 * np.abs(lref).max(), q
        m11, m12, m22 = arm.mass_matrix(q[1], P)
        A = pose.tw[2]
        n11, n12, n22 = arm.inverse_sym2(m11, m12, m22)
        j = arm.jacobian(q[0], q[1], P)
        b = arm.project_inverse_inertia(n11, n12, n22, *j)
        assert np.allclose(A, [[b[0], b[1]], [b[1], b[2]]], rtol=0, atol=1e-12 * max(b))
        assert up == (b[0] * b[2] - b[1] * b[1] < ALPHA)
        lifted += up
    assert lifted > 5                     # the regularisation did act on some of them


def test_floor_bounds_the_operational_inertia(spatial):
    """REG_FLOOR: every eigenvalue of A_r is ≥ μ, A_r = A where A's are (the eigenvectors
    kept), so M̄ ≤ 1/μ, at random states and at the stretched arm (q = 0: singular)."""
    rng = np.random.default_rng(3)
    mu = task.TASK_FLOOR
    qs = [q for q, _ in _states(spatial, rng, 100)] + [np.zeros(spatial.n)]
    lifted = 0
    for q in qs:
        pose = _Pose(spatial, q)
        Ar = np.empty((3, 3))
        Mbar = np.empty((3, 3))
        ok, up = task.operational_inertia(pose.L, pose.J, task.REG_FLOOR, ALPHA, mu, Ar, Mbar,
                                          pose.tw)
        assert ok
        A = pose.J @ np.linalg.solve(pose.M, pose.J.T)
        lam, U = np.linalg.eigh(A)
        assert up == (lam.min() < mu) or abs(lam.min() - mu) < 1e-12
        lifted += up
        ref = U @ np.diag(np.maximum(lam, mu)) @ U.T
        assert np.allclose(Ar, ref, atol=1e-12 * np.abs(A).max())
        assert np.allclose(Mbar @ Ar, np.eye(3), atol=1e-9)
        assert np.linalg.eigvalsh(Mbar).max() <= 1.0 / mu * (1 + 1e-9)
        if lam.min() >= mu:
            assert np.array_equal(Ar, pose.tw[2])
    assert 0 < lifted < len(qs)               # both branches taken


#: Near-singular poses of the tool point's position Jacobian: the UR5 upright, stretched
#: with its wrist aligned (rank 1: σ = 1.06, 5e-12, 6e-13 m), and a Panda pose with its wrist
#: straight (q5 = 0) found by minimising σ_min(J) within the limits (σ_min = 3.9e-6 m).
SINGULAR_POSES = (
    ("ur5", [0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0]),
    ("panda", [2.8689, 1.5831, -0.2315, -0.467, 0.0, 2.9571, 1.656]),
)


@pytest.mark.parametrize("name,q", SINGULAR_POSES)
def test_singular_poses(name, q):
    """At a singular pose the floor keeps M̄ finite and <= 1/μ (the rank-1 A of the UR5 has
    no inverse), and the null-space posture still leaks nothing into the task."""
    chain = load_robot(name)
    q = np.array(q)
    pose = _Pose(chain, q)
    A = pose.J @ np.linalg.solve(pose.M, pose.J.T)
    lam = np.linalg.eigvalsh(A)
    assert lam[0] < 1e-9 * lam[-1]
    Ar = np.empty((3, 3))
    Mbar = np.empty((3, 3))
    ok, up = task.operational_inertia(pose.L, pose.J, task.REG_FLOOR, ALPHA, task.TASK_FLOOR,
                                      Ar, Mbar, pose.tw)
    assert ok and up
    assert np.all(np.isfinite(Mbar))
    assert np.linalg.eigvalsh(Mbar).max() <= 1.0 / task.TASK_FLOOR * (1 + 1e-9)
    assert np.allclose(Mbar @ Ar, np.eye(3), atol=1e-9)
    out = np.empty((3, 3))
    if name == "ur5":                               # rank 1: no inverse of A at all
        assert not task.sym_inverse(np.ascontiguousarray(pose.tw[2]), out, np.empty((3, 3)))
    tau0 = np.linspace(-3.0, 3.0, chain.n)
    nt = np.empty(chain.n)
    task.null_space_torque(pose.J, Mbar, up, tau0, nt, pose.tw)
    leak = pose.J @ np.linalg.solve(pose.M, nt)
    ref = pose.J @ np.linalg.solve(pose.M, tau0)
    assert np.linalg.norm(leak) <= 1e-10 * np.linalg.norm(ref)
    cond = np.linalg.cond(pose.M)
    assert np.linalg.norm(nt) <= (1.0 + math.sqrt(cond)) * np.linalg.norm(tau0)


def test_eq27_for_three_axes_lifts_the_last_entry():
    """REG_EQ27 with m = 3: det A (by elimination) below α lifts A_33 by α − det A, else A
    is kept; against NumPy's determinant, rank-deficient matrices included."""
    rng = np.random.default_rng(13)
    tw = task.make_task_workspace(3, 3)
    Ar = np.empty((3, 3))
    seen = set()
    for _ in range(200):
        G = rng.normal(size=(3, int(rng.integers(1, 4)))) * rng.uniform(0.1, 1.5)
        A = np.ascontiguousarray(G @ G.T)
        alpha = rng.uniform(0.0, 0.5)
        up = task.regularise_task(A, task.REG_EQ27, alpha, 0.0, Ar, tw)
        det = np.linalg.det(A)
        ref = A.copy()
        if det < alpha:
            ref[2, 2] += alpha - det
        assert up == (det < alpha) or abs(det - alpha) < 1e-12
        assert np.allclose(Ar, ref, atol=1e-12)
        seen.add(up)
    assert seen == {True, False}


def test_default_regularisation():
    assert task.default_regularisation(2) == task.REG_EQ27
    assert task.default_regularisation(3) == task.REG_FLOOR == task.REG_MODES["floor"]


def test_sym_inverse_refuses_indefinite():
    out = np.empty((2, 2))
    assert not task.sym_inverse(np.array([[1.0, 2.0], [2.0, 1.0]]), out, np.empty((2, 2)))
    assert task.sym_inverse(np.array([[2.0, 1.0], [1.0, 2.0]]), out, np.empty((2, 2)))
    assert np.allclose(out, np.linalg.inv([[2.0, 1.0], [1.0, 2.0]]), atol=1e-15)


def test_null_space_posture_is_invisible_to_the_task(spatial):
    """J M⁻¹ N τ0 = 0 to 1e-10 (of |J M⁻¹ τ0|) at random states, and N τ0 ≠ τ0 (the
    projection acts): the posture accelerates no task axis.  Also at the stretched Panda."""
    rng = np.random.default_rng(4)
    qs = list(_states(spatial, rng, 100)) + [(np.zeros(spatial.n), np.zeros(spatial.n))]
    kq, dq = task.posture_gains(spatial.mass_matrix(np.zeros(spatial.n)))
    for q, qd in qs:
        pose = _Pose(spatial, q)
        Ar, Mbar = np.empty((3, 3)), np.empty((3, 3))
        _, up = task.operational_inertia(pose.L, pose.J, task.REG_FLOOR, ALPHA,
                                         task.TASK_FLOOR, Ar, Mbar, pose.tw)
        q0 = rng.uniform(-1, 1, spatial.n)
        tau0 = np.empty(spatial.n)
        task.posture_torque(q, qd, q0, kq, dq, tau0)
        assert np.allclose(tau0, kq * (q0 - q) - dq * qd)
        out = np.empty(spatial.n)
        f = np.empty(3)                       # the end-effector maps in between keep A
        task.floored_transpose_solve(pose.J, 0.02, tau0, f, pose.tw)
        task.inverse_transpose_bound(pose.J, 0.02, pose.tw)
        task.null_space_torque(pose.J, Mbar, up, tau0, out, pose.tw)
        task.floored_transpose_solve(pose.J, 0.02, tau0, f, pose.tw)
        if not up:                            # the pseudo-inverse branch: the same torque
            other = np.empty(spatial.n)
            task.null_space_torque(pose.J, Mbar, True, tau0, other, pose.tw)
            assert np.allclose(other, out, atol=1e-10 * np.linalg.norm(tau0))
        leak = pose.J @ np.linalg.solve(pose.M, out)
        ref = pose.J @ np.linalg.solve(pose.M, tau0)
        assert np.linalg.norm(leak) <= 1e-10 * np.linalg.norm(ref), (q, leak)
        assert np.linalg.norm(out - tau0) > 1e-6 * np.linalg.norm(tau0)
        # the textbook form with the exact M̄ (where A is invertible)
        A = pose.J @ np.linalg.solve(pose.M, pose.J.T)
        if np.linalg.cond(A) < 1e8:
            Jbar = np.linalg.solve(pose.M, pose.J.T) @ np.linalg.inv(A)
            N = np.eye(spatial.n) - pose.J.T @ Jbar.T
            assert np.allclose(out, N @ tau0, atol=1e-9 * np.linalg.norm(tau0))


def test_null_space_vanishes_for_the_2r(two_r):
    """n = m = 2: the task takes every joint, N = 0."""
    rng = np.random.default_rng(5)
    for q, _ in _states(two_r, rng, 100):
        pose = _Pose(two_r, q, m=2)
        Ar, Mbar = np.empty((2, 2)), np.empty((2, 2))
        _, up = task.operational_inertia(pose.L, pose.J, task.REG_EQ27, ALPHA, 0.0, Ar, Mbar,
                                         pose.tw)
        tau0 = rng.normal(size=2) * 5
        out = np.empty(2)
        task.null_space_torque(pose.J, Mbar, up, tau0, out, pose.tw)
        assert np.linalg.norm(out) <= 1e-9 * np.linalg.norm(tau0), q


def test_posture_gains():
    kq, dq = task.posture_gains(np.diag([2.0, 0.5]), omega=4.0, zeta=0.5)
    assert np.allclose(kq, [32.0, 8.0]) and np.allclose(dq, [8.0, 2.0])
    with pytest.raises(ParameterError, match="omega"):
        task.posture_gains(np.eye(2), omega=0.0)
    with pytest.raises(ParameterError, match="zeta"):
        task.posture_gains(np.eye(2), zeta=-1.0)


def test_dkinetic_is_coriolis_transpose(two_r):
    """The identity the n-joint compensator and residual use: ∂K/∂q = Cᵀ(q, q̇) q̇ (the 2R's
    dkinetic_dtheta equals the chain's coriolis_transpose through its URDF, 1e-12)."""
    P = TABLE_II.as_array()
    rng = np.random.default_rng(6)
    ws = two_r.workspace()
    out = np.empty(2)
    for q, qd in _states(two_r, rng, 200):
        update_pose(two_r.arrays, q, ws)
        coriolis_transpose(two_r.arrays, ws, qd, out)
        ref = np.array(arm.dkinetic_dtheta(q[1], qd[0], qd[1], P))
        assert np.abs(out - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())


def _floored_ref(J, lam, v):
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    G = U @ np.diag(1.0 / np.maximum(s * s, lam * lam)) @ U.T
    return G @ (J @ v)


def test_end_effector_maps_against_the_2r_and_svd(spatial, two_r):
    """floored_transpose_solve and inverse_transpose_bound: the 2R's scalar blocks for m = n =
    2 (1e-12), an SVD reference for the spatial arms, singular poses included."""
    from momsafe_cli.control import residual
    rng = np.random.default_rng(7)
    tw2 = task.make_task_workspace(2, 2)
    f = np.empty(2)
    for _ in range(300):
        J = rng.normal(size=(2, 2)) * 0.2
        if rng.random() < 0.2:
            J[1] = J[0] * rng.uniform(-1, 1)           # singular
        lam = rng.uniform(0.005, 0.05)
        v = rng.normal(size=2)
        task.floored_transpose_solve(J, lam, v, f, tw2)
        ref = residual.floored_transpose_solve(J[0, 0], J[0, 1], J[1, 0], J[1, 1], lam, *v)
        assert np.abs(f - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())
        b = task.inverse_transpose_bound(J, lam, tw2)
        bref = residual.inverse_transpose_bound(J[0, 0], J[0, 1], J[1, 0], J[1, 1], lam)
        assert abs(b - bref) <= 1e-12 * bref
    for q, _ in list(_states(spatial, rng, 50)) + [(np.zeros(spatial.n), None)]:
        pose = _Pose(spatial, q)
        v = rng.normal(size=spatial.n)
        f3 = np.empty(3)
        task.floored_transpose_solve(pose.J, 0.02, v, f3, pose.tw)
        assert np.allclose(f3, _floored_ref(pose.J, 0.02, v), rtol=1e-10, atol=1e-12)
        smin = np.linalg.svd(pose.J, compute_uv=False).min()
        assert math.isclose(task.inverse_transpose_bound(pose.J, 0.02, pose.tw),
                            1.0 / max(smin, 0.02), rel_tol=1e-9)


def test_effective_mass_2r_closed_form(two_r):
    """m_R = 1/(nᵀ J_c M⁻¹ J_cᵀ n) for the 2R: arm.py's M and point Jacobian at a random point
    of a random link, against the chain path (1e-12)."""
    P = TABLE_II.as_array()
    C = arm.arm_constants(P)
    rng = np.random.default_rng(8)
    for q, _ in _states(two_r, rng, 200):
        link = int(rng.integers(1, 3))
        s = rng.uniform(0.01, 1.0) * (TABLE_II.l1 if link == 1 else TABLE_II.l2)
        th = rng.uniform(0, 2 * math.pi)
        nrm = np.array([math.cos(th), math.sin(th), 0.0])
        m11, m12, m22 = arm.mass_matrix(q[1], P)
        s1, c1 = math.sin(q[0]), math.cos(q[0])
        s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
        j = arm.point_jacobian_sc(link, s, s1, c1, s12, c12, C)
        Jc = np.array([[j[0], j[1]], [j[2], j[3]]])
        w = Jc.T @ nrm[:2]
        ref = 1.0 / (w @ np.linalg.solve([[m11, m12], [m12, m22]], w))
        pose = _Pose(two_r, q)
        link_name = two_r.link_names[link - 1]
        Jc3 = two_r.point_jacobian(q, link_name, [s, 0.0, 0.0])
        got = task.effective_mass(pose.L, Jc3, nrm, np.empty(2), np.empty(2))
        assert abs(got - ref) <= 1e-12 * ref, (q, link, s)


def test_effective_mass_against_pinocchio(spatial):
    """m_R against Pinocchio (crba, the frame Jacobian moved to the point) at random states,
    random points on random links and random normals: 1e-9 relative."""
    pin = pytest.importorskip("pinocchio", reason="the Pinocchio cross-check needs the "
                                                  "verify extra")
    model = pin.buildModelFromUrdf(spatial.path)
    data = model.createData()
    LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    rng = np.random.default_rng(9)
    un, vn = np.empty(spatial.n), np.empty(spatial.n)
    for q, _ in _states(spatial, rng, 100):
        link = spatial.link_names[int(rng.integers(0, spatial.n))]
        local = rng.uniform(-0.1, 0.1, 3)
        nrm = rng.normal(size=3)
        nrm /= np.linalg.norm(nrm)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        fid = model.getFrameId(link, pin.FrameType.BODY)
        Jf = pin.getFrameJacobian(model, data, fid, LWA)
        R = data.oMf[fid].rotation
        arm_ = R @ local
        Jp = Jf[:3] - np.cross(arm_, Jf[3:].T).T      # v_p = v_o + ω × (p − o)
        w = Jp.T @ nrm
        ref = 1.0 / (w @ np.linalg.solve(M, w))
        pose = _Pose(spatial, q)
        Jc = spatial.point_jacobian(q, link, local)
        got = task.effective_mass(pose.L, Jc, nrm, un, vn)
        assert abs(got - ref) <= 1e-9 * ref, (link, got, ref)
