"""What the arm touches: the environment's force law (docs/model.md §1, §5.2).

* ``tissue``: the 5-element viscoelastic model of the upper arm (Table I or a fit), advanced by
  :func:`momsafe_cli.tissue.model.tissue_step` in its own unit system (δ in mm).
  ``tissue_scale`` multiplies the stiffness coefficients γ1, γ2, γ3, never c2, c3.
* ``spring``: an ISO/TS 15066 body region as a linear spring, F = k δ + c δ' (unilateral,
  F ≥ 0), k the region's effective spring constant (times ``tissue_scale``), c giving the
  damping ratio :data:`SPRING_DAMPING_RATIO` against the reference mass :data:`REFERENCE_MASS`.
* ``rigid``: a rigid obstacle as a stiff penalty contact of the same form with
  k = :data:`RIGID_STIFFNESS` (times ``tissue_scale``) and damping ratio
  :data:`RIGID_DAMPING_RATIO`; the step must resolve it, dt · √(k / m_ref) ≤
  :data:`MAX_CONTACT_STEP_RATE` (refused otherwise, naming the largest admissible step).

δ' is the change of δ over the step divided by dt, so the linear laws are evaluated from the
penetrations at the start and the end of the step like the tissue.

Behind the environment, a free human (docs/model.md §5.4) moves by :func:`free_human_step`.
"""

from __future__ import annotations

import math

from numba import njit

from momsafe_cli.tissue.model import tissue_step

#: Environment codes of the compiled core.
TISSUE = 0
LINEAR = 1
ENVIRONMENTS = ("tissue", "spring", "rigid")

#: Reference mass of the damping ratios [kg]: the Table II arm's effective mass along the
#: normal at the paper's contact pose, 1/(uᵀ J M⁻¹ Jᵀ u) = 1.54 kg at x = (250, 0) mm, rounded.
REFERENCE_MASS = 1.5
#: Damping ratio of the ISO/TS 15066 spring against :data:`REFERENCE_MASS` [-] (small: human
#: soft tissue is lightly damped at this scale; the spring alone is the body model's).
SPRING_DAMPING_RATIO = 0.1
#: Penalty stiffness of the rigid obstacle [N/m] (≥ 10⁶, docs/model.md §5.2).
RIGID_STIFFNESS = 1.0e6
#: Damping ratio of the rigid obstacle's penalty contact [-].
RIGID_DAMPING_RATIO = 0.2
#: Largest dt · √(k / m_ref) a linear contact may be integrated with [-] (≥ 60 steps per
#: period of the contact oscillation).
MAX_CONTACT_STEP_RATE = 0.1


def linear_damping(stiffness: float, ratio: float, mass: float = REFERENCE_MASS) -> float:
    """Damping c = 2 ζ √(k m) [N*s/m] for a stiffness k [N/m], a ratio ζ [-] and a mass m [kg]."""
    return 2.0 * ratio * math.sqrt(stiffness * mass)


@njit(cache=True, inline="always")
def linear_contact_force(d0, d1, dt, k, c):
    """Unilateral spring-damper F = max(0, k δ + c δ') [N] at the end of a step from penetration
    d0 to d1 [m] in dt [s] (0 out of contact), for k [N/m] and c [N*s/m]."""
    if d1 <= 0.0:
        return 0.0
    return max(0.0, k * d1 + c * (d1 - max(d0, 0.0)) / dt)


@njit(cache=True, inline="always")
def environment_force(kind, f2, f3, d0, d1, dt, E):
    """Normal contact force [N] and the tissue's Maxwell branch forces [N] after a step from
    penetration d0 to d1 [m] in dt [s].

    Parameters
    ----------
    kind : int
        :data:`TISSUE` or :data:`LINEAR`.
    f2, f3 : float
        Tissue branch forces at the start of the step [N] (ignored by the linear law).
    E : tuple
        (γ1, γ2, γ3, c2, c3, n1, n2, n3, k, c): the tissue in the Table I system
        [N/mm^(n+1), N*s/mm, -] and the linear law's k [N/m] and c [N*s/m].
    """
    if kind == TISSUE:
        return tissue_step(f2, f3, max(d0, 0.0) * 1000.0, max(d1, 0.0) * 1000.0, dt,
                           E[0], E[1], E[2], E[3], E[4], E[5], E[6], E[7])
    return linear_contact_force(d0, d1, dt, E[8], E[9]), 0.0, 0.0


@njit(cache=True, inline="always")
def free_human_step(shift, velocity, force, nx, ny, ux, uy, inv_mass, dt):
    """Advance a free human over one step (docs/model.md §5.4): a point mass m_H behind the
    environment moving along the scenario's normal u with no restoring force,
    m_H s_H'' = F (n·u), with F held over the step (so m_H Δv is the impulse delivered).

    Parameters
    ----------
    shift, velocity : float
        Displacement s_H along u [m] and its rate [m/s] at the start of the step.
    force : float
        Normal contact force F [N].
    nx, ny : float
        Inward contact normal n [-].
    ux, uy : float
        The scenario's normal u [-].
    inv_mass : float
        1/m_H [1/kg].
    dt : float
        Step [s].

    Returns
    -------
    shift, velocity : float
        At the end of the step [m, m/s] (the displacement by the trapezoid of the velocities).
    """
    v = velocity + dt * force * (nx * ux + ny * uy) * inv_mass
    return shift + 0.5 * dt * (velocity + v), v
