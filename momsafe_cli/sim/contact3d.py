"""Contact geometry in 3-D: the arm's links and the limb as capsules (docs/model.md §11.5).

A capsule is a segment (its axis) swept by a sphere of radius r.  The limb is one capsule
(its axis, the body region's radius); each moving body i of the arm is the capsule from its
joint's origin to the next joint's origin (the last body: to the tool point), with a radius
per body.  Two capsules touch where their axes come closer than the sum of the radii:

    (s*, t*) = argmin |a(s) − b(t)|,  s, t ∈ [0, 1]     (closest points of the axes)
    d = |a(s*) − b(t*)|,  δ = r_a + r_b − d             (penetration; < 0: apart)
    n = (b(t*) − a(s*)) / d                              (unit normal, arm → limb)
    c = a(s*) + r_a n                                     (the contact point, on the arm)

Over the arm the deepest body is the contact (**Decision**, as the planar ``circle``
geometry of :mod:`.contact`: the limb is one body and the link nearest it carries the load).
The force the limb puts on the arm, −F n, gives τ_ext = J_cᵀ (−F n) with J_c the Jacobian of
c on that body (:func:`contact_torque`); any point on the force's line c + λ n gives the same
torque (a force has no moment about its own line), so the choice of c along n is immaterial.

Every function is ``@njit(cache=True, nogil=True)`` writing into caller-owned arrays.  The
planar 2R kernel keeps :mod:`.contact`; this is the geometry of the n-joint loop.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from momsafe_cli.errors import ParameterError
from momsafe_cli.robot.chain import point_jacobian, point_position

#: Axis distance [m] below which two axes count as meeting (the rounding of metre-scale
#: coordinates is ~1e-16 m; (b − a)/d would then point anywhere).
AXES_MEET = 1e-12


@njit(cache=True, nogil=True, inline="always")
def _clamp01(x):
    return min(1.0, max(0.0, x))


@njit(cache=True, nogil=True)
def _unit_or_zero(x, y, z):
    """(x, y, z) normalised, or 0 if shorter than :data:`AXES_MEET` (a point axis)."""
    ln = math.sqrt(x * x + y * y + z * z)
    if not ln > AXES_MEET:
        return 0.0, 0.0, 0.0
    return x / ln, y / ln, z / ln


@njit(cache=True, nogil=True)
def _dist2(p1, d1, s, p2, d2, t):
    s2 = 0.0
    for k in range(3):
        w = p1[k] + s * d1[k] - p2[k] - t * d2[k]
        s2 += w * w
    return s2


@njit(cache=True, nogil=True)
def segment_closest(p1, q1, p2, q2, ca, cb):
    """Closest points of the segments p1–q1 and p2–q2 [m] (any of them may be a point).

    The squared distance is a convex quadratic in (s, t) on [0, 1]²: its minimum is the
    unconstrained one (the lines' common perpendicular) if that lies inside, else on an edge,
    where it is a point-to-segment projection.  Every candidate is evaluated and the nearest
    kept, so parallel and degenerate segments need no special case beyond skipping the
    perpendicular when a e − b² ≤ 1e-14 a e (the lines are parallel to rounding).

    Parameters
    ----------
    p1, q1, p2, q2 : numpy.ndarray
        Segment end points (3,) [m].
    ca, cb : numpy.ndarray
        Output: the closest points on p1–q1 and on p2–q2 (3,) [m].

    Returns
    -------
    dist : float
        |ca − cb| [m].
    s, t : float
        Their positions along each segment, 0 at p, 1 at q [-].
    """
    d1x, d1y, d1z = q1[0] - p1[0], q1[1] - p1[1], q1[2] - p1[2]
    d2x, d2y, d2z = q2[0] - p2[0], q2[1] - p2[1], q2[2] - p2[2]
    rx, ry, rz = p1[0] - p2[0], p1[1] - p2[1], p1[2] - p2[2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    b = d1x * d2x + d1y * d2y + d1z * d2z
    c = d1x * rx + d1y * ry + d1z * rz
    f = d2x * rx + d2y * ry + d2z * rz
    d1 = (d1x, d1y, d1z)
    d2 = (d2x, d2y, d2z)
    best_s, best_t, best = 0.0, 0.0, math.inf
    # edges: s = 0, s = 1 (t projected), t = 0, t = 1 (s projected); a point segment has
    # a = 0 (or e = 0) and its edges are the whole square
    for k in range(4):
        if k < 2:
            s = float(k)
            t = _clamp01((b * s + f) / e) if e > 0.0 else 0.0
        else:
            t = float(k - 2)
            s = _clamp01((b * t - c) / a) if a > 0.0 else 0.0
        v = _dist2(p1, d1, s, p2, d2, t)
        if v < best:
            best_s, best_t, best = s, t, v
    den = a * e - b * b
    if a > 0.0 and e > 0.0 and den > 1e-14 * a * e:
        s = (b * f - c * e) / den
        t = (a * f - b * c) / den
        if 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0:
            v = _dist2(p1, d1, s, p2, d2, t)
            if v < best:
                best_s, best_t, best = s, t, v
    for k in range(3):
        ca[k] = p1[k] + best_s * d1[k]
        cb[k] = p2[k] + best_t * d2[k]
    return math.sqrt(best), best_s, best_t


@njit(cache=True, nogil=True)
def capsule_contact(a0, a1, ra, b0, b1, rb, point, normal, ca, cb):
    """Penetration of capsule a (axis a0–a1 [m], radius ``ra`` [m]) into capsule b (b0–b1,
    ``rb``): δ = r_a + r_b − d [m] (negative: apart by −δ), the contact point on a's surface
    into ``point`` (3,) [m] and the unit normal from a towards b into ``normal`` (3,) [-].

    Where the axes meet (d ≤ :data:`AXES_MEET`) the normal is perpendicular to both axes (to
    a's if they are within 1e-6 rad of parallel, to b's if a is a point; +z if both are
    points).  ``ca``, ``cb`` (3,) receive
    the axes' closest points [m].
    """
    d, _, _ = segment_closest(a0, a1, b0, b1, ca, cb)
    if d > AXES_MEET:
        for k in range(3):
            normal[k] = (cb[k] - ca[k]) / d
    else:
        ux, uy, uz = _unit_or_zero(a1[0] - a0[0], a1[1] - a0[1], a1[2] - a0[2])
        vx, vy, vz = _unit_or_zero(b1[0] - b0[0], b1[1] - b0[1], b1[2] - b0[2])
        if ux == 0.0 and uy == 0.0 and uz == 0.0:     # a is a point: use b's axis
            ux, uy, uz, vx, vy, vz = vx, vy, vz, 0.0, 0.0, 0.0
        nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        if nx * nx + ny * ny + nz * nz <= 1e-12:      # within 1e-6 rad of parallel: ⟂ u
            if ux == 0.0 and uy == 0.0 and uz == 0.0:
                nx, ny, nz = 0.0, 0.0, 1.0
            elif abs(ux) <= abs(uy) and abs(ux) <= abs(uz):   # ⟂ u, with u's smallest
                nx, ny, nz = 0.0, -uz, uy                      # component left out
            elif abs(uy) <= abs(uz):
                nx, ny, nz = uz, 0.0, -ux
            else:
                nx, ny, nz = -uy, ux, 0.0
        ln = math.sqrt(nx * nx + ny * ny + nz * nz)
        normal[0], normal[1], normal[2] = nx / ln, ny / ln, nz / ln
    for k in range(3):
        point[k] = ca[k] + ra * normal[k]
    return ra + rb - d


@njit(cache=True, nogil=True)
def arm_segments(model, ws, tool_body, tool_local, seg0, seg1):
    """Each moving body's capsule axis, in the world [m], into ``seg0``, ``seg1`` (n, 3).

    Body i's axis goes from its frame's origin (joint i's axis point) to the next joint's
    origin (the placement ``model[3][i + 1]`` of joint i + 1 in body i), the last body's to
    the tool point ``tool_local`` [m] in ``tool_body``'s frame.  A zero-length axis (two
    joints at one origin, as the Panda's first two) is a sphere.  ``ws`` after
    :func:`~momsafe_cli.robot.chain.update_pose`; the chain must be serial (parent[i] =
    i − 1: the path base → tool that :class:`~momsafe_cli.robot.chain.ChainParams` holds).
    """
    trans = model[3]
    o = ws[1]
    n = seg0.shape[0]
    for i in range(n):
        for k in range(3):
            seg0[i, k] = o[i, k]
        if i + 1 < n:
            point_position(ws, i, trans[i + 1], seg1[i])
        elif tool_body == i:
            point_position(ws, i, tool_local, seg1[i])
        else:
            for k in range(3):
                seg1[i, k] = o[i, k]


@njit(cache=True, nogil=True)
def arm_capsule_contact(seg0, seg1, radii, b0, b1, rb, point, normal, ca, cb, cp, cn):
    """The deepest of the arm's capsules against the limb's capsule (axis b0–b1 [m], radius
    ``rb`` [m]).

    Parameters
    ----------
    seg0, seg1 : numpy.ndarray
        The bodies' axes (n, 3) [m] (:func:`arm_segments`).
    radii : numpy.ndarray
        Each body's capsule radius (n,) [m].
    point, normal : numpy.ndarray
        Output (3,): the contact point on the deepest body [m] and the unit normal into the
        limb [-].
    ca, cb, cp, cn : numpy.ndarray
        Scratch (3,).

    Returns
    -------
    pen : float
        Its penetration [m] (negative: no body touches; then the nearest body's values).
    body : int
        The body.
    """
    best = -math.inf
    body = 0
    for i in range(seg0.shape[0]):
        pen = capsule_contact(seg0[i], seg1[i], radii[i], b0, b1, rb, cp, cn, ca, cb)
        if pen > best:
            best = pen
            body = i
            for k in range(3):
                point[k] = cp[k]
                normal[k] = cn[k]
    return best, body


@njit(cache=True, nogil=True)
def contact_torque(model, ws, body, point, force, Jc, tau):
    """τ_ext = J_cᵀ F [N*m]: the joint torque of the force ``force`` (3,) [N] on the arm at
    the world point ``point`` (3,) [m] fixed to ``body``; J_c (3, n) [m/rad] is left in
    ``Jc`` (the reflected mass of :func:`momsafe_cli.control.task.effective_mass` uses it),
    τ_ext in ``tau`` (n,)."""
    point_jacobian(model, ws, body, point, Jc)
    for c in range(tau.shape[0]):
        tau[c] = Jc[0, c] * force[0] + Jc[1, c] * force[1] + Jc[2, c] * force[2]


def link_radii(chain, radius) -> np.ndarray:
    """Capsule radii (n,) [m] of a chain's bodies from one radius or one per body [m]
    (each finite and >= 0); ``ParameterError`` naming the chain otherwise."""
    r = np.broadcast_to(np.asarray(radius, dtype=float), (chain.n,)).copy() \
        if np.ndim(radius) == 0 or np.size(radius) == chain.n else None
    if r is None or not np.all(np.isfinite(r)) or np.any(r < 0):
        raise ParameterError(f"link radii of {chain.name} must be one number or {chain.n} "
                         f"numbers, finite and >= 0 [m], got {radius!r}")
    if np.any(chain.parent != np.arange(-1, chain.n - 1)):
        raise ParameterError(f"{chain.name}: the capsule model needs a serial chain")
    return r
