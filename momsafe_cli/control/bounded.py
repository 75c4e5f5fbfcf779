"""The ``bounded`` strategy: a trigger on the delivered momentum and a retreat the arm can
follow (docs/model.md §9.2–9.4; not in the paper).

The paper's adjustment (eq. 18) bounds the observer's estimate L̂, which lags the delivered
momentum by K2 K1⁻¹ F (eq. 17), and commands a retreat velocity M̄⁻¹ L̂ the arm cannot follow
against a stiff contact.  ``bounded``, on the residual observer of :mod:`.residual`:

1. switches the external-momentum compensator off from the first detected contact on
   (latched: it destabilises stiff contacts, docs/model.md §5.6, §9.3);
2. bounds the momentum the human will have received once the contact is unloaded, for an
   unknown contact point (:func:`momentum_bound`, §9.2)::

       Λ = ( |ĥ| + |r| (T_r + d / (2 v_r)) ) / max(σ_min(J), λ)

   ĥ the lag-free joint impulse of the contact, 1/max(σ_min, λ) the largest end-effector
   momentum a unit joint impulse can stand for in any direction, T_r the time the force
   persists after the trigger (1/g_c), d/(2 v_r) the impulse of unloading the penetration d
   (the travel into the contact along the approach) at the retreat speed v_r under a force
   falling linearly to 0;
3. triggers once, when Λ ≥ min(L_index) while a contact is detected: the trigger latches;
4. retreats (§9.3): the setpoint restarts at the arm and backs off along the approach
   (:func:`retreat_direction`) at v_r, braking exponentially (:func:`retreat_rate`), to
   ``clearance`` beyond where the monitor last saw no contact and for as long as the contact
   is still detected (:func:`retreat_length`, :func:`retreat_goal`); the controller's
   integral takes over its proportional term (:func:`integral_handover`) so the commanded
   momentum stays continuous; then it holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from numba import njit

from momsafe_cli.errors import positive


@dataclass(frozen=True)
class BoundedParams:
    """Parameters of the ``bounded`` strategy (docs/model.md §9.4): one set for every
    environment (no tissue, stiffness or contact-time knowledge).

    Parameters
    ----------
    reaction_time : float
        T_r: how long the contact force persists after the trigger (the pseudo-derivative's
        1/g_c, the arm's reversal) [s].
    retreat_speed : float
        v_r: the retreat speed of the setpoint [m/s].
    clearance : float
        How far the retreat goes on after the contact monitor has released the contact [m].
    brake_time : float
        Time constant of the exponential approach to the retreat goal [s].
    max_retreat : float
        Longest retreat [m] (against a contact that follows the arm).
    """

    reaction_time: float = 0.01
    retreat_speed: float = 0.25
    clearance: float = 0.03
    brake_time: float = 0.05
    max_retreat: float = 0.2

    def __post_init__(self):
        for name, unit in (("reaction_time", "s"), ("retreat_speed", "m/s"),
                           ("clearance", "m"), ("brake_time", "s"), ("max_retreat", "m")):
            object.__setattr__(self, name, positive(getattr(self, name),
                                                    f"bounded strategy {name}", unit))

    def to_dict(self) -> dict:
        return {"reaction_time_s": self.reaction_time, "retreat_speed_m_s": self.retreat_speed,
                "clearance_m": self.clearance, "brake_time_s": self.brake_time,
                "max_retreat_m": self.max_retreat}

    @classmethod
    def from_dict(cls, d: dict | None) -> BoundedParams:
        if not d:
            return cls()
        return cls(reaction_time=d["reaction_time_s"], retreat_speed=d["retreat_speed_m_s"],
                   clearance=d["clearance_m"], brake_time=d["brake_time_s"],
                   max_retreat=d["max_retreat_m"])


#: The strategy's default parameters (docs/model.md §9.4).
BOUNDED_DEFAULTS = BoundedParams()


@njit(cache=True)
def momentum_bound(gain, h1, h2, r1, r2, depth, reaction, speed):
    """Λ [N*s]: the bound on the momentum delivered by the end of unloading (module docstring).

    Parameters
    ----------
    gain : float
        ‖J_λ⁻ᵀ‖ (:func:`~momsafe_cli.control.residual.inverse_transpose_bound`) [1/m].
    h1, h2 : float
        Lag-free joint impulse ĥ of the contact [N*m*s].
    r1, r2 : float
        Joint torque estimate r [N*m].
    depth : float
        d: the end effector's travel since the contact was detected [m].
    reaction : float
        T_r [s].
    speed : float
        v_r [m/s].

    Returns
    -------
    bound, horizon : float
        Λ [N*s] and the horizon T_r + d/(2 v_r) [s] over which |r| still acts.
    """
    horizon = reaction + 0.5 * depth / speed
    return gain * (math.sqrt(h1 * h1 + h2 * h2) + horizon * math.sqrt(r1 * r1 + r2 * r2)), horizon


@njit(cache=True)
def integral_handover(iex, iey, ex, ey, kdx, kdy, kpx, kpy):
    """∫e [m*s] after the trigger: it takes over the proportional term, ∫e + K_p⁻¹ K_d e.

    The setpoint restarts at the arm (e → 0); with this the commanded momentum
    p_ref = M̄ (x_d' + K_d e + K_p ∫e) keeps what the contact has absorbed (M̄x' ≈ p_ref +
    L_ext: in a blocked contact p_ref ≈ −L_ext) and changes only by the retreat's own
    M̄ v_r.  Clearing ∫e, or dropping K_d e (≈ 4 N·s against a wall, where e reaches the
    32 mm the path goes beyond it), would fling the arm back with that momentum.

    Parameters
    ----------
    iex, iey : float
        ∫e before the trigger [m*s].
    ex, ey : float
        e = x_d − x_adj − x on the path at the trigger [m].
    kdx, kdy : float
        K_d [1/s].
    kpx, kpy : float
        K_p [1/s^2].
    """
    return iex + kdx / kpx * ex, iey + kdy / kpy * ey


#: End-effector speed at detection below which the approach direction is undefined and the
#: retreat follows the estimated impulse instead [m/s].
APPROACH_SPEED_MIN = 0.01


@njit(cache=True)
def retreat_direction(vx, vy, fx, fy):
    """Unit direction [-] of the retreat, chosen when the contact is detected.

    Back along the approach, −x'/|x'| with x' = (vx, vy) [m/s] the end effector's velocity
    at detection: for the planar 2R arm on one elbow branch the pose is a function of the
    end effector's position, so retracing its path retraces every link and unloads a contact
    wherever it is on the arm.  When the arm was (nearly) at rest (the human moving into it),
    along the end-effector equivalent (fx, fy) [N] of the estimated contact force instead
    (away from a contact at the end effector).  (0, 0) if both vanish.
    """
    v = math.sqrt(vx * vx + vy * vy)
    if v >= APPROACH_SPEED_MIN:
        return -vx / v, -vy / v
    n = math.sqrt(fx * fx + fy * fy)
    if n > 0.0:
        return fx / n, fy / n
    return 0.0, 0.0


@njit(cache=True)
def retreat_length(x, y, xq, yq, wx, wy, clearance, cap):
    """Arc length [m] of a retreat from the end effector at (x, y) [m] along the unit
    direction (wx, wy) [-]: back to where the contact monitor last saw no contact before the
    detection, (xq, yq) [m], and ``clearance`` [m] further; at most ``cap`` [m].  With no
    clearance it is the depth d of the momentum bound: the travel into the contact along the
    approach (sliding along the contact does not count)."""
    return min(cap, clearance + max(0.0, (xq - x) * wx + (yq - y) * wy))


@njit(cache=True)
def retreat_goal(s, goal, detected, clearance, cap):
    """Arc length [m] the retreat is heading for, from its arc length ``s`` [m] so far and the
    ``goal`` [m] so far.

    While the contact is still detected the goal stays at least ``clearance`` [m] ahead (the
    retreat coasts on); once released it stays where it is; never beyond ``cap`` [m] (a
    contact that follows the arm is yielded to that far, no further).
    """
    if detected:
        return max(goal, min(cap, s + clearance))
    return goal


@njit(cache=True)
def retreat_rate(s, goal, speed, brake):
    """s' [m/s] of the retreat: the speed v_r [m/s] until v_r · ``brake`` [s] before the
    ``goal`` [m], then an exponential approach, s' = (goal − s)/brake (continuous at the
    switch; never negative: the retreat does not come back)."""
    return max(0.0, min(speed, (goal - s) / brake))
