"""Contact geometry: where the arm touches the human, and in which direction (docs/model.md §5.3).

Two geometries, both in the arm's plane:

* ``plane`` (the paper's): the end-effector point against a plane surface through the point s
  with inward unit normal u (the direction into the human).  Penetration δ = (x − s)·u; in
  ``paper-clamp`` s = (x_s, 0), u = (1, 0), so δ = x − x_s (docs/model.md §5).
* ``circle``: a limb cross-section, a circle of centre c and radius R, that any point of either
  link can strike.  For each link segment the closest point q to c gives δ = R − |c − q| and the
  normal n = (c − q)/|c − q|; the deeper of the two links is the contact (**Decision:** one
  contact point: the limb is one body and the link nearest it carries the load).

The environment pushes back along −n with the force of its law (:mod:`.environment`); on a link
the joint torque is τ_ext = J_cᵀ F with J_c the Jacobian of the contact point
(:func:`momsafe_cli.robot.arm.point_jacobian_sc`).  A free human (a mass behind the environment)
moves along the scenario's normal by s_H, which shifts the surface (or the limb's centre).
"""

from __future__ import annotations

import math

from numba import njit

from momsafe_cli.robot.arm import (
    elbow_sc,
    forward_kinematics_sc,
    jacobian_transpose_apply,
    point_jacobian_sc,
)

#: Geometry codes of the compiled core.
PLANE = 0
CIRCLE = 1
#: A limb capsule in 3-D struck by the tool point (the loop over a URDF chain only,
#: docs/model.md §12).
CAPSULE = 2
GEOMETRIES = {"plane": PLANE, "circle": CIRCLE, "capsule": CAPSULE}


@njit(cache=True, inline="always")
def plane_penetration(px, py, sx, sy, ux, uy):
    """Penetration δ = (p − s)·u [m] of the point p [m] past the plane through s [m] with inward
    unit normal u [-] (negative: not in contact)."""
    return (px - sx) * ux + (py - sy) * uy


@njit(cache=True, inline="always")
def segment_circle(ax, ay, bx, by, cx, cy, r):
    """Penetration of the segment a–b [m] into the circle of centre c [m] and radius r [m].

    Returns
    -------
    pen : float
        r − |c − q| [m] (negative: not in contact).
    frac : float
        Position of q along the segment, 0 at a, 1 at b [-].
    qx, qy : float
        The segment's closest point to c [m].
    nx, ny : float
        Unit normal from q towards c [-] (the direction the arm pushes the limb).
    """
    dx = bx - ax
    dy = by - ay
    frac = ((cx - ax) * dx + (cy - ay) * dy) / (dx * dx + dy * dy)
    frac = min(1.0, max(0.0, frac))
    qx = ax + frac * dx
    qy = ay + frac * dy
    wx = cx - qx
    wy = cy - qy
    dist = math.sqrt(wx * wx + wy * wy)
    if dist > 0.0:
        return r - dist, frac, qx, qy, wx / dist, wy / dist
    ln = math.sqrt(dx * dx + dy * dy)        # centre on the segment: either side's normal
    return r, frac, qx, qy, -dy / ln, dx / ln


@njit(cache=True, inline="always")
def arm_circle_contact(s1, c1, s12, c12, C, cx, cy, r):
    """The deeper of the two links' contacts with the circle (c [m], r [m]).

    Parameters
    ----------
    s1, c1, s12, c12 : float
        sin/cos of θ1 and θ1 + θ2 [-].
    C : tuple
        :func:`momsafe_cli.robot.arm.arm_constants`.

    Returns
    -------
    pen : float
        Penetration [m] (negative: not in contact).
    link : int
        1 or 2.
    s : float
        Distance of the contact point from the link's joint [m].
    qx, qy, nx, ny : float
        Contact point [m] and unit normal into the limb [-].
    """
    ex, ey = elbow_sc(s1, c1, C)
    tx, ty = forward_kinematics_sc(s1, c1, s12, c12, C)
    p1, f1, q1x, q1y, n1x, n1y = segment_circle(0.0, 0.0, ex, ey, cx, cy, r)
    p2, f2, q2x, q2y, n2x, n2y = segment_circle(ex, ey, tx, ty, cx, cy, r)
    if p1 > p2:
        return p1, 1, f1 * C[0], q1x, q1y, n1x, n1y
    return p2, 2, f2 * C[1], q2x, q2y, n2x, n2y


@njit(cache=True, inline="always")
def arm_contact(geometry, x, y, s1, c1, s2, c2, C, sx, sy, ux, uy, lcx, lcy, lr, shift):
    """Where the arm at its pose touches the environment.

    Parameters
    ----------
    geometry : int
        :data:`PLANE` or :data:`CIRCLE`.
    x, y : float
        End-effector position [m].
    s1, c1, s2, c2 : float
        sin/cos of θ1 and θ2 [-].
    C : tuple
        :func:`momsafe_cli.robot.arm.arm_constants`.
    sx, sy, ux, uy : float
        The plane: its point s [m] and inward unit normal u [-].
    lcx, lcy, lr : float
        The circle: the limb's centre [m] and radius [m].
    shift : float
        A free human's displacement s_H along u [m]: it moves the surface (or the centre).

    Returns
    -------
    pen : float
        Penetration [m] (negative: not in contact).
    link : int
        Link of the contact point (2 with s = l2 for the end effector on a plane).
    s : float
        Distance of the contact point from the link's joint [m].
    qx, qy, nx, ny : float
        Contact point [m] and inward unit normal [-].
    """
    if geometry == PLANE:
        pen = plane_penetration(x, y, sx, sy, ux, uy) - shift
        return pen, 2, C[1], x, y, ux, uy
    s12 = s1 * c2 + c1 * s2
    c12 = c1 * c2 - s1 * s2
    return arm_circle_contact(s1, c1, s12, c12, C, lcx + shift * ux, lcy + shift * uy, lr)


@njit(cache=True, inline="always")
def end_effector_equivalent(j11, j12, j21, j22, t1, t2):
    """The end-effector force f = J⁻ᵀ τ [N] that has the joint torque τ [N*m] (J [m/rad], the
    end effector's Jacobian); (0, 0) where J is singular."""
    detj = j11 * j22 - j12 * j21
    if detj != 0.0:
        return (j22 * t1 - j21 * t2) / detj, (j11 * t2 - j12 * t1) / detj
    return 0.0, 0.0


@njit(cache=True, inline="always")
def contact_load(geometry, force, nx, ny, link, s, s1, c1, s2, c2, C, j11, j12, j21, j22):
    """The environment's load on the arm: the force at the contact point, its joint torque and
    its end-effector equivalent.

    The environment pushes back along −n with the force of its law.  On a plane the contact
    point is the end effector, τ_ext = Jᵀ F; on a link τ_ext = J_cᵀ F with J_c the Jacobian of
    the contact point (:func:`~momsafe_cli.robot.arm.point_jacobian_sc`), and the end-effector
    equivalent J⁻ᵀ τ_ext (:func:`end_effector_equivalent`) is what the observer estimates.

    Parameters
    ----------
    geometry : int
        :data:`PLANE` or :data:`CIRCLE`.
    force : float
        Normal contact force [N], >= 0.
    nx, ny : float
        Inward unit normal [-].
    link : int
        Link of the contact point (1 or 2).
    s : float
        Distance of the contact point from the link's joint [m].
    s1, c1, s2, c2 : float
        sin/cos of θ1 and θ2 [-].
    C : tuple
        :func:`momsafe_cli.robot.arm.arm_constants`.
    j11, j12, j21, j22 : float
        The end effector's Jacobian J [m/rad].

    Returns
    -------
    fcx, fcy : float
        Force on the arm at the contact point [N].
    t1, t2 : float
        Its joint torque τ_ext [N*m].
    fx, fy : float
        The end-effector equivalent force F_ext [N].
    """
    fcx = -force * nx
    fcy = -force * ny
    if geometry == PLANE:
        t1, t2 = jacobian_transpose_apply(j11, j12, j21, j22, fcx, fcy)
        return fcx, fcy, t1, t2, fcx, fcy
    s12 = s1 * c2 + c1 * s2
    c12 = c1 * c2 - s1 * s2
    jc11, jc12, jc21, jc22 = point_jacobian_sc(link, s, s1, c1, s12, c12, C)
    t1, t2 = jacobian_transpose_apply(jc11, jc12, jc21, jc22, fcx, fcy)
    fx, fy = end_effector_equivalent(j11, j12, j21, j22, t1, t2)
    return fcx, fcy, t1, t2, fx, fy
