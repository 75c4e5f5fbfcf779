"""Rigid-body dynamics of a serial arm read from its URDF (docs/model.md §10).

The parameters are read once, by :func:`momsafe_cli.robot.urdf.read_urdf`, into a
:class:`ChainParams` whose :attr:`ChainParams.arrays` is the tuple of small float and int
arrays the compiled recursions below take (``model``).  Everything is expressed in the world
frame, spatial vectors about the world origin, motion vectors as (ω, u) and force vectors as
(n, f) (docs/model.md §10.3).  The recursions (Featherstone's RNEA and CRBA, written for the
world frame) are numba functions, ``cache=True, nogil=True``, that write into caller-owned
buffers: a workspace from :func:`make_workspace`, allocated once, holds the pose-dependent
quantities, so a dynamics evaluation allocates nothing::

    update_pose(model, q, ws)        # link frames, joint motion axes, composite inertias
    mass_matrix(model, ws, M)        # M(q) (CRBA)
    bias_torque(model, ws, qd, h)    # h = C(q, q̇) q̇ + g(q) (RNEA at q̈ = 0)
    gravity_torque(model, ws, g)     # g(q)
    point_jacobian(model, ws, body, p, J)
    cholesky(M, L); cholesky_solve(L, b, x)

:class:`ChainParams` also offers NumPy methods returning arrays (tests, analysis), as
:class:`momsafe_cli.robot.arm.ArmParams` does for the closed-form 2R.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

#: Joint type codes of :attr:`ChainParams.joint_type`.
REVOLUTE = 0
PRISMATIC = 1

#: Standard gravity of URDF arms [m/s^2], along −z (Pinocchio's default too).
URDF_GRAVITY = (0.0, 0.0, -9.81)


@dataclass(frozen=True, eq=False)
class ChainParams:
    """A serial chain of n rigid bodies, each moved by one revolute or prismatic joint.

    Built by :func:`momsafe_cli.robot.urdf.read_urdf` (docs/model.md §10.1); body ``i`` is the
    link the i-th joint moves, with every link fixed to it merged in.  Arrays are read-only.

    Parameters
    ----------
    name : str
        The robot's name (the URDF's ``<robot name>``).
    path : str
        The URDF it was read from.
    base_link : str
        The root link (fixed to the world, at the world origin).
    joint_names, link_names : tuple of str
        The n joints, base to tool, and the link each moves (body i).
    joint_type : numpy.ndarray of int
        :data:`REVOLUTE` or :data:`PRISMATIC` per joint, shape (n,).
    continuous : tuple of bool
        Joints read as ``continuous`` (revolute without position limits).
    parent : numpy.ndarray of int
        Parent body of each joint (−1: the base), shape (n,); ``parent[i] < i``.
    rotation, translation : numpy.ndarray
        Placement of joint i's frame in its parent body's frame at q = 0: rotation [-],
        shape (n, 3, 3), and origin [m], shape (n, 3).
    axis : numpy.ndarray
        Unit joint axis in the joint's frame [-], shape (n, 3).
    mass : numpy.ndarray
        Body mass [kg], shape (n,).
    com : numpy.ndarray
        Body centre of mass in the body frame [m], shape (n, 3).
    inertia : numpy.ndarray
        Body rotational inertia about its centre of mass, body-frame axes [kg*m^2],
        shape (n, 3, 3).
    lower, upper : numpy.ndarray
        Position limits [rad or m], ±inf where none, shape (n,).
    effort, velocity : numpy.ndarray
        Effort [N*m or N] and velocity [rad/s or m/s] limits, inf where none, shape (n,).
    gravity : numpy.ndarray
        Gravitational acceleration in the world frame [m/s^2], shape (3,).
    frame_names : tuple of str
        Every link of the URDF (chain bodies, the base, merged and locked links).
    frame_body : numpy.ndarray of int
        The body each link is fixed to (−1: the base), shape (L,).
    frame_rotation, frame_translation : numpy.ndarray
        Placement of each link's frame in its body's frame [-], [m], shapes (L, 3, 3), (L, 3).
    tool_link : str
        The link whose frame origin is the tool point (the point the controller moves).
    locked_joints : tuple of str
        Moving joints off the path base → tool, held at their zero position and merged.
    """

    name: str
    path: str
    base_link: str
    joint_names: tuple
    link_names: tuple
    joint_type: np.ndarray
    continuous: tuple
    parent: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    axis: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray
    velocity: np.ndarray
    gravity: np.ndarray
    frame_names: tuple
    frame_body: np.ndarray
    frame_rotation: np.ndarray
    frame_translation: np.ndarray
    tool_link: str
    locked_joints: tuple = ()
    arrays: tuple = field(init=False, repr=False)

    def __post_init__(self):
        for name in ("joint_type", "parent", "frame_body"):
            object.__setattr__(self, name, np.ascontiguousarray(getattr(self, name),
                                                                dtype=np.int64))
        for name in ("rotation", "translation", "axis", "mass", "com", "inertia", "lower",
                     "upper", "effort", "velocity", "gravity", "frame_rotation",
                     "frame_translation"):
            object.__setattr__(self, name, np.ascontiguousarray(getattr(self, name),
                                                                dtype=np.float64))
        n = len(self.joint_names)
        if self.parent.shape != (n,) or np.any(self.parent >= np.arange(n)):
            raise ValueError("parent must list, per joint, an earlier body or -1")
        for name in ("joint_type", "parent", "rotation", "translation", "axis", "mass", "com",
                     "inertia", "lower", "upper", "effort", "velocity", "gravity",
                     "frame_body", "frame_rotation", "frame_translation"):
            getattr(self, name).flags.writeable = False
        object.__setattr__(self, "arrays", (
            self.parent, self.joint_type, self.rotation, self.translation, self.axis,
            self.mass, self.com, self.inertia, self.gravity))

    # Derived figures ----------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    @property
    def total_mass(self) -> float:
        """Mass of the moving bodies [kg] (the base excluded)."""
        return float(self.mass.sum())

    @property
    def tool_frame(self) -> int:
        """Index of the tool link in :attr:`frame_names`."""
        return self.frame_names.index(self.tool_link)

    @property
    def tool_body(self) -> int:
        """The body the tool point is fixed to (−1: the base)."""
        return int(self.frame_body[self.tool_frame])

    @property
    def tool_point(self) -> np.ndarray:
        """The tool point in its body's frame [m]."""
        return np.array(self.frame_translation[self.tool_frame])

    @property
    def reach(self) -> float:
        """Sum of the offsets from the first joint's origin to the tool point [m]: each
        later joint's offset from the one before it, then the tool point's from the last
        joint it rides on, plus the travel of each prismatic joint where it is bounded.  An
        upper bound of the distance from the first joint to the tool point (exact for a
        planar arm of revolute joints, the 2R: l1 + l2)."""
        chain = []
        b = self.tool_body
        while b >= 0:
            chain.append(b)
            b = int(self.parent[b])
        total = float(np.linalg.norm(self.tool_point))
        for b in chain[:-1]:            # the first joint's own placement is not reach
            total += float(np.linalg.norm(self.translation[b]))
        for b in chain:
            if self.joint_type[b] == PRISMATIC:
                travel = max(abs(self.lower[b]), abs(self.upper[b]))
                total += travel if math.isfinite(travel) else 0.0
        return total

    def frame_index(self, link: str) -> int:
        """Index of ``link`` in :attr:`frame_names` (``KeyError`` naming the valid ones)."""
        try:
            return self.frame_names.index(link)
        except ValueError:
            raise KeyError(f"{link!r} is not a link of {self.name}: "
                           f"{', '.join(self.frame_names)}") from None

    # NumPy conveniences (tests, analysis) -------------------------------------------------
    def workspace(self) -> tuple:
        """A fresh workspace for the compiled functions (:func:`make_workspace`)."""
        return make_workspace(self.n)

    def _pose(self, q):
        ws = self.workspace()
        update_pose(self.arrays, np.ascontiguousarray(q, dtype=np.float64), ws)
        return ws

    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia M(q) [kg*m^2, kg*m, kg], shape (n, n)."""
        M = np.empty((self.n, self.n))
        mass_matrix(self.arrays, self._pose(q), M)
        return M

    def bias(self, q, qd) -> np.ndarray:
        """h(q, q̇) = C(q, q̇) q̇ + g(q) [N*m or N], shape (n,)."""
        h = np.empty(self.n)
        bias_torque(self.arrays, self._pose(q), np.asarray(qd, dtype=np.float64), h)
        return h

    def gravity_torque(self, q) -> np.ndarray:
        """Gravity torque g(q) = ∂V/∂q [N*m or N], shape (n,)."""
        g = np.empty(self.n)
        gravity_torque(self.arrays, self._pose(q), g)
        return g

    def coriolis(self, q, qd) -> np.ndarray:
        """C(q, q̇) q̇ [N*m or N] (h minus g), shape (n,)."""
        return self.bias(q, qd) - self.gravity_torque(q)

    def coriolis_transpose(self, q, qd) -> np.ndarray:
        """Cᵀ(q, q̇) q̇ = ∂K/∂q [N*m or N] (the residual observer's term, docs/model.md
        §9.1), shape (n,)."""
        out = np.empty(self.n)
        coriolis_transpose(self.arrays, self._pose(q), np.asarray(qd, dtype=np.float64), out)
        return out

    def link_pose(self, q, link: str) -> tuple[np.ndarray, np.ndarray]:
        """World rotation [-] (3, 3) and origin [m] (3,) of ``link``'s frame."""
        k = self.frame_index(link)
        ws = self._pose(q)
        R = np.empty((3, 3))
        p = np.empty(3)
        frame_pose(ws, int(self.frame_body[k]), self.frame_rotation[k],
                   self.frame_translation[k], R, p)
        return R, p

    def _point(self, link: str, point) -> tuple[int, np.ndarray]:
        k = self.frame_index(link)
        local = np.zeros(3) if point is None else np.asarray(point, dtype=np.float64)
        return (int(self.frame_body[k]),
                self.frame_translation[k] + self.frame_rotation[k] @ local)

    def point_position(self, q, link: str, point=None) -> np.ndarray:
        """World position [m] of ``point`` [m] (in ``link``'s frame; its origin if None)."""
        body, local = self._point(link, point)
        out = np.empty(3)
        point_position(self._pose(q), body, local, out)
        return out

    def point_jacobian(self, q, link: str, point=None) -> np.ndarray:
        """Translational Jacobian [m/rad or -] of a point fixed to ``link`` (in its frame
        [m]; the link's origin if None): ṗ = J q̇, shape (3, n)."""
        body, local = self._point(link, point)
        ws = self._pose(q)
        p = np.empty(3)
        point_position(ws, body, local, p)
        J = np.empty((3, self.n))
        point_jacobian(self.arrays, ws, body, p, J)
        return J

    def point_bias_acceleration(self, q, qd, link: str, point=None) -> np.ndarray:
        """J̇ q̇ [m/s^2]: the point's acceleration at q̈ = 0 (gravity not included), (3,)."""
        body, local = self._point(link, point)
        out = np.empty(3)
        point_bias_acceleration(self.arrays, self._pose(q), np.asarray(qd, dtype=np.float64),
                                body, local, out)
        return out

    def tool_position(self, q) -> np.ndarray:
        """The tool point's world position [m]."""
        return self.point_position(q, self.tool_link)

    def tool_jacobian(self, q) -> np.ndarray:
        """The tool point's translational Jacobian [m/rad or -], shape (3, n)."""
        return self.point_jacobian(q, self.tool_link)

    def energy(self, q, qd) -> float:
        """Total mechanical energy K + V [J] (V = 0 with every centre of mass at the world
        origin's height along gravity)."""
        return float(total_energy(self.arrays, self.workspace(),
                                  np.asarray(q, dtype=np.float64),
                                  np.asarray(qd, dtype=np.float64)))

    def joint_acceleration(self, q, qd, tau) -> np.ndarray:
        """Forward dynamics q̈ = M⁻¹ (τ − h) [rad/s^2 or m/s^2] for τ [N*m or N]."""
        out = np.empty(self.n)
        M = np.empty((self.n, self.n))
        L = np.empty((self.n, self.n))
        ok = joint_acceleration(self.arrays, self.workspace(), np.asarray(q, dtype=np.float64),
                                np.asarray(qd, dtype=np.float64),
                                np.asarray(tau, dtype=np.float64), M, L, out)
        if not ok:
            raise np.linalg.LinAlgError(f"M(q) of {self.name} is not positive definite at "
                                        f"q = {np.asarray(q).tolist()}")
        return out

    def to_dict(self) -> dict:
        """A JSON-ready description (names, limits, mass, reach)."""
        def finite(x):
            return [float(v) if math.isfinite(v) else None for v in x]

        return {"name": self.name, "urdf": self.path, "joints": self.n,
                "joint_names": list(self.joint_names),
                "joint_types": ["continuous" if c else ("prismatic" if t == PRISMATIC
                                                        else "revolute")
                                for t, c in zip(self.joint_type, self.continuous)],
                "base_link": self.base_link, "tool_link": self.tool_link,
                "mass_kg": self.total_mass, "reach_m": self.reach,
                "gravity_m_s2": self.gravity.tolist(),
                "lower": finite(self.lower), "upper": finite(self.upper),
                "effort": finite(self.effort), "velocity": finite(self.velocity),
                "locked_joints": list(self.locked_joints)}


# Compiled recursions -----------------------------------------------------------------------
#
# model = (parent, joint_type, rotation, translation, axis, mass, com, inertia, gravity)
# ws    = make_workspace(n): see there.


def make_workspace(n: int) -> tuple:
    """Buffers of the compiled functions for an n-joint chain (allocated once).

    Returns
    -------
    ws : tuple of numpy.ndarray
        ``(R, o, S, hb, Ib, mC, hC, IC, v, a, f, T)``: world rotation (n, 3, 3) [-] and
        origin (n, 3) [m] of each body frame; joint motion axes S (n, 6) (ω part [-], u part
        [m] for a revolute joint); each body's first mass moment m c (n, 3) [kg*m] and
        rotational inertia about the world origin (n, 3, 3) [kg*m^2]; the composite
        (subtree) mass (n,) [kg], first moment (n, 3) and inertia (n, 3, 3); spatial
        velocity (n, 6), acceleration (n, 6) and force (n, 6); scratch (2, 3, 3).
    """
    return (np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros((n, 6)), np.zeros((n, 3)),
            np.zeros((n, 3, 3)), np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3, 3)),
            np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((2, 3, 3)))


@njit(cache=True, nogil=True, inline="always")
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True, nogil=True)
def update_pose(model, q, ws):
    """Forward kinematics and composite inertias at q (docs/model.md §10.3, §10.4).

    Parameters
    ----------
    model : tuple
        :attr:`ChainParams.arrays`.
    q : numpy.ndarray
        Joint positions [rad or m], shape (n,).
    ws : tuple
        :func:`make_workspace` buffers; fills R, o, S, hb, Ib, mC, hC, IC.

    Notes
    -----
    Joint i's frame is R_j = R_p R⁰_i, o_j = o_p + R_p t⁰_i (the parent body p's frame and the
    joint's fixed placement); its world axis is z_i = R_j a_i.  A revolute joint turns the body
    by Rodrigues' rotation about a_i, E = cos q 1 + sin q [a]× + (1 − cos q) a aᵀ (R_i = R_j E,
    o_i = o_j) and has S_i = (z_i, o_i × z_i); a prismatic one slides it (R_i = R_j,
    o_i = o_j + q z_i) and has S_i = (0, z_i).
    """
    parent, jtype, rot, trans, axis, mass, com, inertia, gravity = model
    R, o, S, hb, Ib, mC, hC, IC, v, a, f, T = ws
    Rj = T[0]
    E = T[1]
    n = q.shape[0]
    for i in range(n):
        p = parent[i]
        for r in range(3):
            for c in range(3):
                if p < 0:
                    Rj[r, c] = rot[i, r, c]
                else:
                    Rj[r, c] = (R[p, r, 0] * rot[i, 0, c] + R[p, r, 1] * rot[i, 1, c]
                                + R[p, r, 2] * rot[i, 2, c])
        if p < 0:
            ox, oy, oz = trans[i, 0], trans[i, 1], trans[i, 2]
        else:
            ox = o[p, 0] + R[p, 0, 0] * trans[i, 0] + R[p, 0, 1] * trans[i, 1] \
                + R[p, 0, 2] * trans[i, 2]
            oy = o[p, 1] + R[p, 1, 0] * trans[i, 0] + R[p, 1, 1] * trans[i, 1] \
                + R[p, 1, 2] * trans[i, 2]
            oz = o[p, 2] + R[p, 2, 0] * trans[i, 0] + R[p, 2, 1] * trans[i, 1] \
                + R[p, 2, 2] * trans[i, 2]
        kx, ky, kz = axis[i, 0], axis[i, 1], axis[i, 2]
        zx = Rj[0, 0] * kx + Rj[0, 1] * ky + Rj[0, 2] * kz
        zy = Rj[1, 0] * kx + Rj[1, 1] * ky + Rj[1, 2] * kz
        zz = Rj[2, 0] * kx + Rj[2, 1] * ky + Rj[2, 2] * kz
        if jtype[i] == REVOLUTE:
            cq = math.cos(q[i])
            sq = math.sin(q[i])
            vq = 1.0 - cq
            E[0, 0] = cq + vq * kx * kx
            E[0, 1] = vq * kx * ky - sq * kz
            E[0, 2] = vq * kx * kz + sq * ky
            E[1, 0] = vq * ky * kx + sq * kz
            E[1, 1] = cq + vq * ky * ky
            E[1, 2] = vq * ky * kz - sq * kx
            E[2, 0] = vq * kz * kx - sq * ky
            E[2, 1] = vq * kz * ky + sq * kx
            E[2, 2] = cq + vq * kz * kz
            for r in range(3):
                for c in range(3):
                    R[i, r, c] = Rj[r, 0] * E[0, c] + Rj[r, 1] * E[1, c] + Rj[r, 2] * E[2, c]
            o[i, 0], o[i, 1], o[i, 2] = ox, oy, oz
            S[i, 0], S[i, 1], S[i, 2] = zx, zy, zz
            S[i, 3], S[i, 4], S[i, 5] = _cross(ox, oy, oz, zx, zy, zz)
        else:
            for r in range(3):
                for c in range(3):
                    R[i, r, c] = Rj[r, c]
            o[i, 0] = ox + q[i] * zx
            o[i, 1] = oy + q[i] * zy
            o[i, 2] = oz + q[i] * zz
            S[i, 0], S[i, 1], S[i, 2] = 0.0, 0.0, 0.0
            S[i, 3], S[i, 4], S[i, 5] = zx, zy, zz
        # the body's inertia about the world origin: R I_c Rᵀ + m (|c|² 1 − c cᵀ)
        m = mass[i]
        cx = o[i, 0] + R[i, 0, 0] * com[i, 0] + R[i, 0, 1] * com[i, 1] + R[i, 0, 2] * com[i, 2]
        cy = o[i, 1] + R[i, 1, 0] * com[i, 0] + R[i, 1, 1] * com[i, 1] + R[i, 1, 2] * com[i, 2]
        cz = o[i, 2] + R[i, 2, 0] * com[i, 0] + R[i, 2, 1] * com[i, 1] + R[i, 2, 2] * com[i, 2]
        for r in range(3):
            for c in range(3):
                E[r, c] = (R[i, r, 0] * inertia[i, 0, c] + R[i, r, 1] * inertia[i, 1, c]
                           + R[i, r, 2] * inertia[i, 2, c])
        cc = cx * cx + cy * cy + cz * cz
        cv = (cx, cy, cz)
        for r in range(3):
            for c in range(3):
                val = E[r, 0] * R[i, c, 0] + E[r, 1] * R[i, c, 1] + E[r, 2] * R[i, c, 2]
                val -= m * cv[r] * cv[c]
                if r == c:
                    val += m * cc
                Ib[i, r, c] = val
                IC[i, r, c] = val
        hb[i, 0], hb[i, 1], hb[i, 2] = m * cx, m * cy, m * cz
        hC[i, 0], hC[i, 1], hC[i, 2] = m * cx, m * cy, m * cz
        mC[i] = m
    for i in range(n - 1, -1, -1):       # composites: children have higher indices
        p = parent[i]
        if p >= 0:
            mC[p] += mC[i]
            for r in range(3):
                hC[p, r] += hC[i, r]
                for c in range(3):
                    IC[p, r, c] += IC[i, r, c]


@njit(cache=True, nogil=True, inline="always")
def _inertia_apply(m, h, Ib, k, wx, wy, wz, ux, uy, uz):
    """Spatial inertia (m, h = m c, Ī about the origin) of row k times (ω, u): the force
    (n, f) = (Ī ω + h × u, ω × h + m u)."""
    cx, cy, cz = _cross(h[k, 0], h[k, 1], h[k, 2], ux, uy, uz)
    nx = Ib[k, 0, 0] * wx + Ib[k, 0, 1] * wy + Ib[k, 0, 2] * wz + cx
    ny = Ib[k, 1, 0] * wx + Ib[k, 1, 1] * wy + Ib[k, 1, 2] * wz + cy
    nz = Ib[k, 2, 0] * wx + Ib[k, 2, 1] * wy + Ib[k, 2, 2] * wz + cz
    fx, fy, fz = _cross(wx, wy, wz, h[k, 0], h[k, 1], h[k, 2])
    return nx, ny, nz, fx + m * ux, fy + m * uy, fz + m * uz


@njit(cache=True, nogil=True)
def mass_matrix(model, ws, M):
    """Joint-space inertia M(q) by the composite-rigid-body algorithm (docs/model.md §10.4).

    Parameters
    ----------
    model : tuple
        :attr:`ChainParams.arrays`.
    ws : tuple
        Workspace after :func:`update_pose` at q.
    M : numpy.ndarray
        Output, shape (n, n) [kg*m^2 between revolute joints, kg*m mixed, kg prismatic]:
        M_ij = S_jᵀ I^C_i S_i for j an ancestor of (or equal to) i, 0 for unrelated joints.
    """
    parent = model[0]
    S, mC, hC, IC = ws[2], ws[5], ws[6], ws[7]
    n = M.shape[0]
    for i in range(n):
        for j in range(n):
            M[i, j] = 0.0
    for i in range(n):
        nx, ny, nz, fx, fy, fz = _inertia_apply(mC[i], hC, IC, i, S[i, 0], S[i, 1], S[i, 2],
                                                S[i, 3], S[i, 4], S[i, 5])
        j = i
        while j >= 0:
            val = (S[j, 0] * nx + S[j, 1] * ny + S[j, 2] * nz
                   + S[j, 3] * fx + S[j, 4] * fy + S[j, 5] * fz)
            M[i, j] = val
            M[j, i] = val
            j = parent[j]


@njit(cache=True, nogil=True)
def gravity_torque(model, ws, g):
    """Gravity torque g(q) = ∂V/∂q from the composite masses (docs/model.md §10.4).

    Parameters
    ----------
    model : tuple
        :attr:`ChainParams.arrays` (its gravity vector [m/s^2]).
    ws : tuple
        Workspace after :func:`update_pose` at q.
    g : numpy.ndarray
        Output [N*m or N], shape (n,): g_i = −S_iᵀ (h^C_i × γ, m^C_i γ), γ the gravity.
    """
    gravity = model[8]
    S, mC, hC = ws[2], ws[5], ws[6]
    gx, gy, gz = -gravity[0], -gravity[1], -gravity[2]
    for i in range(g.shape[0]):
        nx, ny, nz = _cross(hC[i, 0], hC[i, 1], hC[i, 2], gx, gy, gz)
        g[i] = (S[i, 0] * nx + S[i, 1] * ny + S[i, 2] * nz
                + mC[i] * (S[i, 3] * gx + S[i, 4] * gy + S[i, 5] * gz))


@njit(cache=True, nogil=True)
def _velocities(model, ws, qd, with_gravity):
    """Spatial velocity v_i and acceleration at q̈ = 0, a_i, of every body into ws (the
    outward pass of the RNEA): v_i = v_p + S_i q̇_i, a_i = a_p + v_p × S_i q̇_i, the base's
    a = (0, −γ) when ``with_gravity`` (gravity as an upward acceleration of the base), else 0."""
    parent, gravity = model[0], model[8]
    S, v, a = ws[2], ws[8], ws[9]
    for i in range(qd.shape[0]):
        p = parent[i]
        w = qd[i]
        sx, sy, sz, tx, ty, tz = (S[i, 0] * w, S[i, 1] * w, S[i, 2] * w,
                                  S[i, 3] * w, S[i, 4] * w, S[i, 5] * w)
        if p < 0:
            v[i, 0], v[i, 1], v[i, 2], v[i, 3], v[i, 4], v[i, 5] = sx, sy, sz, tx, ty, tz
            a[i, 0], a[i, 1], a[i, 2] = 0.0, 0.0, 0.0
            if with_gravity:
                a[i, 3], a[i, 4], a[i, 5] = -gravity[0], -gravity[1], -gravity[2]
            else:
                a[i, 3], a[i, 4], a[i, 5] = 0.0, 0.0, 0.0
            continue
        wx, wy, wz, ux, uy, uz = v[p, 0], v[p, 1], v[p, 2], v[p, 3], v[p, 4], v[p, 5]
        ax, ay, az = _cross(wx, wy, wz, sx, sy, sz)
        bx, by, bz = _cross(wx, wy, wz, tx, ty, tz)
        cx, cy, cz = _cross(ux, uy, uz, sx, sy, sz)
        a[i, 0], a[i, 1], a[i, 2] = a[p, 0] + ax, a[p, 1] + ay, a[p, 2] + az
        a[i, 3], a[i, 4], a[i, 5] = a[p, 3] + bx + cx, a[p, 4] + by + cy, a[p, 5] + bz + cz
        v[i, 0], v[i, 1], v[i, 2] = wx + sx, wy + sy, wz + sz
        v[i, 3], v[i, 4], v[i, 5] = ux + tx, uy + ty, uz + tz


@njit(cache=True, nogil=True)
def bias_torque(model, ws, qd, h):
    """h(q, q̇) = C(q, q̇) q̇ + g(q) by the recursive Newton-Euler algorithm at q̈ = 0
    (docs/model.md §10.4).

    Parameters
    ----------
    model : tuple
        :attr:`ChainParams.arrays`.
    ws : tuple
        Workspace after :func:`update_pose` at q; fills v, a, f.
    qd : numpy.ndarray
        Joint velocities [rad/s or m/s], shape (n,).
    h : numpy.ndarray
        Output [N*m or N], shape (n,): h_i = S_iᵀ f^C_i with f_i = I_i a_i + v_i ×* I_i v_i
        summed over body i's subtree.
    """
    parent, mass = model[0], model[5]
    S, hb, Ib, v, a, f = ws[2], ws[3], ws[4], ws[8], ws[9], ws[10]
    _velocities(model, ws, qd, True)
    n = qd.shape[0]
    for i in range(n):
        m = mass[i]
        wx, wy, wz, ux, uy, uz = v[i, 0], v[i, 1], v[i, 2], v[i, 3], v[i, 4], v[i, 5]
        kx, ky, kz, lx, ly, lz = _inertia_apply(m, hb, Ib, i, wx, wy, wz, ux, uy, uz)
        nx, ny, nz, fx, fy, fz = _inertia_apply(m, hb, Ib, i, a[i, 0], a[i, 1], a[i, 2],
                                                a[i, 3], a[i, 4], a[i, 5])
        c1 = _cross(wx, wy, wz, kx, ky, kz)
        c2 = _cross(ux, uy, uz, lx, ly, lz)
        c3 = _cross(wx, wy, wz, lx, ly, lz)
        f[i, 0], f[i, 1], f[i, 2] = nx + c1[0] + c2[0], ny + c1[1] + c2[1], nz + c1[2] + c2[2]
        f[i, 3], f[i, 4], f[i, 5] = fx + c3[0], fy + c3[1], fz + c3[2]
    for i in range(n - 1, -1, -1):
        h[i] = (S[i, 0] * f[i, 0] + S[i, 1] * f[i, 1] + S[i, 2] * f[i, 2]
                + S[i, 3] * f[i, 3] + S[i, 4] * f[i, 4] + S[i, 5] * f[i, 5])
        p = parent[i]
        if p >= 0:
            for k in range(6):
                f[p, k] += f[i, k]


@njit(cache=True, nogil=True)
def coriolis_transpose(model, ws, qd, out):
    """Cᵀ(q, q̇) q̇ = ∂K/∂q (docs/model.md §9.1, §10.4), what the momentum residual needs.

    Parameters
    ----------
    model : tuple
        :attr:`ChainParams.arrays`.
    ws : tuple
        Workspace after :func:`update_pose` at q; fills v, a, f.
    qd : numpy.ndarray
        Joint velocities [rad/s or m/s], shape (n,).
    out : numpy.ndarray
        Output [N*m or N], shape (n,): (v_p × S_i)ᵀ H^C_i, the rate of joint i's axis dotted
        with the momentum of body i's subtree (H_k = I_k v_k).
    """
    parent, mass = model[0], model[5]
    S, hb, Ib, v, f = ws[2], ws[3], ws[4], ws[8], ws[10]
    _velocities(model, ws, qd, False)
    n = qd.shape[0]
    for i in range(n):
        f[i, 0], f[i, 1], f[i, 2], f[i, 3], f[i, 4], f[i, 5] = _inertia_apply(
            mass[i], hb, Ib, i, v[i, 0], v[i, 1], v[i, 2], v[i, 3], v[i, 4], v[i, 5])
    for i in range(n - 1, -1, -1):
        p = parent[i]
        if p < 0:
            out[i] = 0.0
            continue
        wx, wy, wz, ux, uy, uz = v[p, 0], v[p, 1], v[p, 2], v[p, 3], v[p, 4], v[p, 5]
        ax, ay, az = _cross(wx, wy, wz, S[i, 0], S[i, 1], S[i, 2])
        bx, by, bz = _cross(wx, wy, wz, S[i, 3], S[i, 4], S[i, 5])
        cx, cy, cz = _cross(ux, uy, uz, S[i, 0], S[i, 1], S[i, 2])
        out[i] = (ax * f[i, 0] + ay * f[i, 1] + az * f[i, 2]
                  + (bx + cx) * f[i, 3] + (by + cy) * f[i, 4] + (bz + cz) * f[i, 5])
        for k in range(6):
            f[p, k] += f[i, k]


@njit(cache=True, nogil=True)
def point_position(ws, body, local, out):
    """World position [m] of the point ``local`` [m] fixed to ``body`` (−1: the base)."""
    if body < 0:
        out[0], out[1], out[2] = local[0], local[1], local[2]
        return
    R, o = ws[0], ws[1]
    for r in range(3):
        out[r] = o[body, r] + R[body, r, 0] * local[0] + R[body, r, 1] * local[1] \
            + R[body, r, 2] * local[2]


@njit(cache=True, nogil=True)
def frame_pose(ws, body, rot, trans, R_out, p_out):
    """World rotation [-] and origin [m] of a frame placed at (rot, trans) in ``body``'s
    frame (−1: the base, at the world origin)."""
    point_position(ws, body, trans, p_out)
    if body < 0:
        for r in range(3):
            for c in range(3):
                R_out[r, c] = rot[r, c]
        return
    R = ws[0]
    for r in range(3):
        for c in range(3):
            R_out[r, c] = (R[body, r, 0] * rot[0, c] + R[body, r, 1] * rot[1, c]
                           + R[body, r, 2] * rot[2, c])


@njit(cache=True, nogil=True)
def point_jacobian(model, ws, body, p, J):
    """Translational Jacobian of a point fixed to ``body`` (docs/model.md §10.4).

    Parameters
    ----------
    model : tuple
        :attr:`ChainParams.arrays`.
    ws : tuple
        Workspace after :func:`update_pose` at q.
    body : int
        The body the point is fixed to (−1: the base, J = 0).
    p : numpy.ndarray
        The point's world position [m] (:func:`point_position`), shape (3,).
    J : numpy.ndarray
        Output, shape (3, n): column j = z_j × (p − o_j) [m/rad] for a revolute joint on the
        path base → body, z_j [-] for a prismatic one, 0 for every other joint.
    """
    parent = model[0]
    S = ws[2]
    for r in range(3):
        for j in range(J.shape[1]):
            J[r, j] = 0.0
    j = body
    while j >= 0:
        cx, cy, cz = _cross(S[j, 0], S[j, 1], S[j, 2], p[0], p[1], p[2])
        J[0, j] = S[j, 3] + cx
        J[1, j] = S[j, 4] + cy
        J[2, j] = S[j, 5] + cz
        j = parent[j]


@njit(cache=True, nogil=True)
def point_bias_acceleration(model, ws, qd, body, local, out):
    """J̇ q̇ of a point fixed to ``body``: its acceleration at q̈ = 0 [m/s^2], gravity not
    included (docs/model.md §10.4): p̈ = u̇ + ω̇ × p + ω × (u + ω × p) with (ω, u) and
    (ω̇, u̇) the body's spatial velocity and acceleration at the world origin.

    Parameters
    ----------
    model : tuple
        :attr:`ChainParams.arrays`.
    ws : tuple
        Workspace after :func:`update_pose` at q; fills v, a.
    qd : numpy.ndarray
        Joint velocities [rad/s or m/s], shape (n,).
    body : int
        The body the point is fixed to (−1: the base, J̇ q̇ = 0).
    local : numpy.ndarray
        The point in the body's frame [m], shape (3,).
    out : numpy.ndarray
        Output [m/s^2], shape (3,).
    """
    if body < 0:
        out[0], out[1], out[2] = 0.0, 0.0, 0.0
        return
    _velocities(model, ws, qd, False)
    v, a = ws[8], ws[9]
    point_position(ws, body, local, out)
    px, py, pz = out[0], out[1], out[2]
    wx, wy, wz = v[body, 0], v[body, 1], v[body, 2]
    c1 = _cross(wx, wy, wz, px, py, pz)
    vx, vy, vz = v[body, 3] + c1[0], v[body, 4] + c1[1], v[body, 5] + c1[2]
    c2 = _cross(a[body, 0], a[body, 1], a[body, 2], px, py, pz)
    c3 = _cross(wx, wy, wz, vx, vy, vz)
    out[0] = a[body, 3] + c2[0] + c3[0]
    out[1] = a[body, 4] + c2[1] + c3[1]
    out[2] = a[body, 5] + c2[2] + c3[2]


@njit(cache=True, nogil=True)
def total_energy(model, ws, q, qd):
    """Kinetic plus potential energy K + V [J] at (q [rad or m], q̇ [rad/s or m/s]):
    K = ½ Σ v_iᵀ I_i v_i, V = −γ · Σ m_i c_i (docs/model.md §10.4)."""
    mass, gravity = model[5], model[8]
    update_pose(model, q, ws)
    _velocities(model, ws, qd, False)
    hb, Ib, v = ws[3], ws[4], ws[8]
    kin = 0.0
    pot = 0.0
    for i in range(q.shape[0]):
        n0, n1, n2, f0, f1, f2 = _inertia_apply(mass[i], hb, Ib, i, v[i, 0], v[i, 1], v[i, 2],
                                                v[i, 3], v[i, 4], v[i, 5])
        kin += v[i, 0] * n0 + v[i, 1] * n1 + v[i, 2] * n2 + v[i, 3] * f0 + v[i, 4] * f1 \
            + v[i, 5] * f2
        pot -= gravity[0] * hb[i, 0] + gravity[1] * hb[i, 1] + gravity[2] * hb[i, 2]
    return 0.5 * kin + pot


@njit(cache=True, nogil=True)
def cholesky(A, L):
    """Lower Cholesky factor L (A = L Lᵀ) of a symmetric positive definite A into L.

    Returns
    -------
    ok : bool
        False (L incomplete) if a pivot is not > 0: A is not positive definite.
    """
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
            L[j, i] = 0.0
    return True


@njit(cache=True, nogil=True)
def cholesky_solve(L, b, x):
    """x = (L Lᵀ)⁻¹ b by forward and back substitution (``x`` may be ``b``)."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit(cache=True, nogil=True)
def joint_acceleration(model, ws, q, qd, tau, M, L, qdd):
    """Forward dynamics q̈ = M(q)⁻¹ (τ − h(q, q̇)) into ``qdd`` [rad/s^2 or m/s^2] for τ
    [N*m or N]; M and L are (n, n) buffers (left holding M and its Cholesky factor).
    Returns False if M is not positive definite (``qdd`` then undefined)."""
    update_pose(model, q, ws)
    mass_matrix(model, ws, M)
    bias_torque(model, ws, qd, qdd)
    for i in range(q.shape[0]):
        qdd[i] = tau[i] - qdd[i]
    if not cholesky(M, L):
        return False
    cholesky_solve(L, qdd, qdd)
    return True


@njit(cache=True, nogil=True)
def free_energy_history(model, ws, q0, qd0, dt, steps):
    """Integrate the unforced chain (τ = 0) by classical 4th-order Runge-Kutta.

    Parameters
    ----------
    model : tuple
        :attr:`ChainParams.arrays`.
    ws : tuple
        :func:`make_workspace` buffers.
    q0, qd0 : numpy.ndarray
        Initial state [rad or m, rad/s or m/s], shape (n,).
    dt : float
        Step [s].
    steps : int
        Number of steps.

    Returns
    -------
    energy : numpy.ndarray
        Total energy K + V [J] at each of the steps + 1 instants.
    """
    n = q0.shape[0]
    q = q0.copy()
    w = qd0.copy()
    M = np.empty((n, n))
    L = np.empty((n, n))
    tau = np.zeros(n)
    kq = np.empty((4, n))
    kw = np.empty((4, n))
    qs = np.empty(n)
    ws_ = np.empty(n)
    out = np.empty(steps + 1)
    out[0] = total_energy(model, ws, q, w)
    for step in range(steps):
        for s in range(4):
            c = 0.0 if s == 0 else (0.5 * dt if s < 3 else dt)
            for i in range(n):
                qs[i] = q[i] + (c * kq[s - 1, i] if s > 0 else 0.0)
                ws_[i] = w[i] + (c * kw[s - 1, i] if s > 0 else 0.0)
            for i in range(n):
                kq[s, i] = ws_[i]
            if not joint_acceleration(model, ws, qs, ws_, tau, M, L, kw[s]):
                out[step + 1:] = np.nan
                return out
        for i in range(n):
            q[i] += dt / 6.0 * (kq[0, i] + 2.0 * kq[1, i] + 2.0 * kq[2, i] + kq[3, i])
            w[i] += dt / 6.0 * (kw[0, i] + 2.0 * kw[1, i] + 2.0 * kw[2, i] + kw[3, i])
        out[step + 1] = total_energy(model, ws, q, w)
    return out
