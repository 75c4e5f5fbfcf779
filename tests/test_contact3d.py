"""3-D contact geometry (sim/contact3d.py; docs/model.md §11.5): capsule closest points
against a brute-force search over random, parallel and degenerate capsules (hypothesis),
the arm's capsules and τ_ext = J_cᵀ F against Pinocchio's frame Jacobian."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from momsafe_cli.errors import ParameterError
from momsafe_cli.robot.chain import update_pose
from momsafe_cli.robot.registry import load_robot
from momsafe_cli.sim import contact3d

coord = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord, coord).map(np.array)


@st.composite
def segment_pairs(draw):
    """Random segment pairs, with a share made parallel, collinear, degenerate (a point) or
    crossing (intersecting axes)."""
    p1, q1, p2, q2 = (draw(point) for _ in range(4))
    kind = draw(st.sampled_from(["general", "parallel", "collinear", "point1", "point2",
                                 "points", "crossing", "tiny-angle"]))
    if kind == "parallel":
        q2 = p2 + (q1 - p1) * draw(st.floats(-2.0, 2.0))
    elif kind == "collinear":
        d = q1 - p1
        p2 = p1 + d * draw(st.floats(-2.0, 2.0))
        q2 = p1 + d * draw(st.floats(-2.0, 2.0))
    elif kind == "point1":
        q1 = p1.copy()
    elif kind == "point2":
        q2 = p2.copy()
    elif kind == "points":
        q1, q2 = p1.copy(), p2.copy()
    elif kind == "crossing":
        m = p1 + (q1 - p1) * draw(st.floats(0.0, 1.0))
        d = draw(point)
        p2, q2 = m - d * draw(st.floats(0.0, 1.0)), m + d * draw(st.floats(0.0, 1.0))
    elif kind == "tiny-angle":
        q2 = p2 + (q1 - p1) + draw(point) * 1e-7
    return p1, q1, p2, q2


def _project(p, d, x):
    """The closest points of segment p + s d, s ∈ [0, 1], to the points x (k, 3) (exact)."""
    dd = d @ d
    s = np.zeros(len(x)) if dd == 0.0 else np.clip((x - p) @ d / dd, 0.0, 1.0)
    return p + s[:, None] * d


def _brute(p1, q1, p2, q2, samples=2001):
    """min over a fine grid on each segment of the exact distance to the other segment."""
    d1, d2 = q1 - p1, q2 - p2
    grid = np.linspace(0.0, 1.0, samples)[:, None]
    a = p1 + grid * d1
    b = p2 + grid * d2
    return float(min(np.linalg.norm(a - _project(p2, d2, a), axis=1).min(),
                     np.linalg.norm(b - _project(p1, d1, b), axis=1).min()))


@settings(max_examples=300, deadline=None)
@given(segment_pairs())
def test_segment_closest_against_brute_force(pair):
    p1, q1, p2, q2 = pair
    ca, cb = np.empty(3), np.empty(3)
    d, s, t = contact3d.segment_closest(p1, q1, p2, q2, ca, cb)
    assert 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0
    assert np.allclose(ca, p1 + s * (q1 - p1), atol=1e-15)
    assert np.allclose(cb, p2 + t * (q2 - p2), atol=1e-15)
    assert math.isclose(d, float(np.linalg.norm(ca - cb)), rel_tol=1e-12, abs_tol=1e-15)
    brute = _brute(p1, q1, p2, q2)
    # never farther than the sampled minimum; the grid step bounds how much nearer it can be
    step = (np.linalg.norm(q1 - p1) + np.linalg.norm(q2 - p2)) / 2000.0
    assert d <= brute + 1e-12
    assert d >= brute - step - 1e-12
    # and it is a minimum: neither point can be moved along its segment to get closer
    assert np.linalg.norm(ca - _project(p2, q2 - p2, ca[None])[0]) >= d - 1e-12
    assert np.linalg.norm(cb - _project(p1, q1 - p1, cb[None])[0]) >= d - 1e-12


@settings(max_examples=200, deadline=None)
@given(segment_pairs(), st.floats(0.0, 0.3), st.floats(0.0, 0.3))
def test_capsule_contact(pair, ra, rb):
    p1, q1, p2, q2 = pair
    point, normal, ca, cb = (np.empty(3) for _ in range(4))
    pen = contact3d.capsule_contact(p1, q1, ra, p2, q2, rb, point, normal, ca, cb)
    d = float(np.linalg.norm(ca - cb))
    assert math.isclose(pen, ra + rb - d, abs_tol=1e-12)
    assert math.isclose(float(np.linalg.norm(normal)), 1.0, rel_tol=1e-12)
    assert np.allclose(point, ca + ra * normal, atol=1e-15)
    if d > contact3d.AXES_MEET:
        assert np.allclose(normal, (cb - ca) / d, atol=1e-9)
    else:                                   # axes meet: ⟂ to a's axis (if it has one)
        u = q1 - p1
        if np.linalg.norm(u) > 1e-9:
            assert abs(normal @ u) <= 1e-9 * np.linalg.norm(u)


def test_capsule_contact_known_cases():
    point, normal, ca, cb = (np.empty(3) for _ in range(4))
    z = np.zeros(3)
    # two parallel capsules 0.3 apart along y, radii 0.1 and 0.15: 0.05 apart
    pen = contact3d.capsule_contact(z, np.array([1.0, 0, 0]), 0.1, np.array([0.5, 0.3, 0]),
                                    np.array([2.0, 0.3, 0]), 0.15, point, normal, ca, cb)
    assert math.isclose(pen, -0.05, abs_tol=1e-15) and np.allclose(normal, [0, 1, 0])
    assert np.allclose(point, [ca[0], 0.1, 0]) and 0.5 <= ca[0] <= 1.0
    # crossed axes through one point: penetration r_a + r_b, normal ⟂ both
    pen = contact3d.capsule_contact(np.array([-1.0, 0, 0]), np.array([1.0, 0, 0]), 0.1,
                                    np.array([0, -1.0, 0]), np.array([0, 1.0, 0]), 0.2, point,
                                    normal, ca, cb)
    assert math.isclose(pen, 0.3) and np.allclose(np.abs(normal), [0, 0, 1])
    # a sphere (point axis) against a segment's end
    pen = contact3d.capsule_contact(np.array([2.0, 0, 0]), np.array([2.0, 0, 0]), 0.5,
                                    z, np.array([1.0, 0, 0]), 0.6, point, normal, ca, cb)
    assert math.isclose(pen, 0.1) and np.allclose(normal, [-1, 0, 0])
    assert np.allclose(point, [1.5, 0, 0])


@pytest.fixture(scope="module", params=["panda", "ur5", "paper-2r"])
def chain(request):
    return load_robot(request.param)


def test_arm_segments_follow_the_joints(chain):
    """Body i's axis runs from joint i's origin to joint i + 1's, the last to the tool."""
    rng = np.random.default_rng(11)
    ws = chain.workspace()
    seg0, seg1 = np.empty((chain.n, 3)), np.empty((chain.n, 3))
    for _ in range(20):
        q = rng.uniform(-1.5, 1.5, chain.n)
        update_pose(chain.arrays, q, ws)
        contact3d.arm_segments(chain.arrays, ws, chain.tool_body, chain.tool_point, seg0, seg1)
        for i in range(chain.n):
            assert np.allclose(seg0[i], chain.link_pose(q, chain.link_names[i])[1], atol=1e-14)
        for i in range(chain.n - 1):
            assert np.allclose(seg1[i], seg0[i + 1], atol=1e-14)      # revolute chain
        assert np.allclose(seg1[-1], chain.tool_position(q), atol=1e-14)


def test_contact_on_any_link_and_its_torque(chain):
    """A limb capsule placed against a random point of a random body's axis is found on that
    body with the expected penetration, and τ_ext = J_cᵀ F there equals Pinocchio's frame
    Jacobian moved to the point (1e-9), for any point along the force's line."""
    pin = pytest.importorskip("pinocchio", reason="the Pinocchio cross-check needs the "
                                                  "verify extra")
    model = pin.buildModelFromUrdf(chain.path)
    model.gravity.linear = np.array(chain.gravity)
    data = model.createData()
    LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    rng = np.random.default_rng(12)
    ws = chain.workspace()
    n = chain.n
    seg0, seg1 = np.empty((n, 3)), np.empty((n, 3))
    radii = contact3d.link_radii(chain, 0.02)
    bufs = [np.empty(3) for _ in range(6)]
    Jc, tau = np.empty((3, n)), np.empty(n)
    hits = 0
    for _ in range(60):
        q = rng.uniform(-1.5, 1.5, n)
        if chain.name == "panda":
            q[3] = rng.uniform(-2.5, -0.3)
        update_pose(chain.arrays, q, ws)
        contact3d.arm_segments(chain.arrays, ws, chain.tool_body, chain.tool_point, seg0, seg1)
        lengths = np.linalg.norm(seg1 - seg0, axis=1)
        body = int(rng.choice(np.flatnonzero(lengths > 0.05)))
        s = rng.uniform(0.2, 0.8)
        on_axis = seg0[body] + s * (seg1[body] - seg0[body])
        axis = (seg1[body] - seg0[body]) / lengths[body]
        out = np.cross(axis, rng.normal(size=3))
        out /= np.linalg.norm(out)
        # the limb: radius 0.05, its axis ⟂ to the link, 0.065 from the link's axis (5 mm in)
        centre = on_axis + 0.065 * out
        along = np.cross(axis, out)
        b0, b1 = centre - 0.3 * along, centre + 0.3 * along
        point, normal = np.empty(3), np.empty(3)
        pen, got = contact3d.arm_capsule_contact(seg0, seg1, radii, b0, b1, 0.05, point, normal,
                                                 *bufs[:4])
        assert pen >= 0.005 - 1e-12
        if got != body:                         # another link reaches the limb deeper
            continue
        hits += 1
        assert math.isclose(pen, 0.005, abs_tol=1e-12)
        assert np.allclose(normal, out, atol=1e-12)
        assert np.allclose(point, on_axis + 0.02 * out, atol=1e-12)
        F = -40.0 * normal
        contact3d.contact_torque(chain.arrays, ws, got, point, F, Jc, tau)
        pq = np.array(q) if model.nq == n else np.concatenate(
            [[math.cos(a), math.sin(a)] for a in q])
        pin.computeJointJacobians(model, data, pq)
        pin.updateFramePlacements(model, data)
        fid = model.getFrameId(chain.link_names[got], pin.FrameType.BODY)
        Jf = pin.getFrameJacobian(model, data, fid, LWA)
        r = point - data.oMf[fid].translation
        Jp = Jf[:3] - np.cross(r, Jf[3:].T).T
        ref = Jp.T @ F
        assert np.linalg.norm(tau - ref) <= 1e-9 * np.linalg.norm(ref) + 1e-12
        shifted = point + rng.uniform(-0.05, 0.05) * normal     # along the line of force
        tau2 = np.empty(n)
        contact3d.contact_torque(chain.arrays, ws, got, shifted, F, np.empty((3, n)), tau2)
        assert np.allclose(tau2, tau, atol=1e-12 * np.linalg.norm(tau) + 1e-13)
    assert hits >= 30


def test_link_radii(chain):
    assert np.array_equal(contact3d.link_radii(chain, 0.04), np.full(chain.n, 0.04))
    assert contact3d.link_radii(chain, np.arange(chain.n) * 0.01).shape == (chain.n,)
    for bad in (-0.01, math.nan, [0.1] * (chain.n + 1)):
        with pytest.raises(ParameterError, match="link radii"):
            contact3d.link_radii(chain, bad)
