"""Momentum controller with pseudo-derivative and compensator C_ff (paper eqs. 2–10, 19, 20, 26).

Per control step (docs/model.md §4)::

    e      = x_d − x_adj − x                                     (eq. 20)
    v_ref  = x_d' − x_adj' + K_d e + K_p ∫e dt                   (eqs. 4, 19: v_ref = ∫ẍ_ref dt)
    p_ref  = M̄ v_ref − L̂_ext                                     (external-momentum compensator)
    τ_ref  = D_gc[Jᵀ p_ref],   D_gc(s) = g_c s / (g_c + s)        (eqs. 2, 26)
    τ      = τ_ref − ∂K/∂θ + G(θ)                                 (compensator C_ff, eq. 10)

With C_ff the joint momentum obeys d(M θ')/dt = τ_ref + Jᵀ F_ext, so the arm's momentum follows
the commanded one.  The pseudo-derivative is realised with one state z per joint,
``z' = g_c (u − z)``, output ``τ_ref = g_c (u − z) = z'``; z is advanced by the same forward
step as the arm so that Σ τ_ref Δt equals the change of z exactly (the commanded momentum is
delivered without a discretisation leak).  z(0) = u(0) gives τ_ref(0) = 0 (no start-up kick).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from momsafe_cli.errors import ParameterError, positive, quote


def _pair(name, v, unit):
    arr = np.broadcast_to(np.asarray(v, dtype=float), (2,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ParameterError(f"gain {name} must be finite and > 0 [{unit}], got {quote(v)}")
    return tuple(float(a) for a in arr)


@dataclass(frozen=True)
class Gains:
    """Controller and observer gains (diagonal matrices given per axis).

    Parameters
    ----------
    kp : float or (float, float)
        Integral gain K_p on ∫e [1/s^2].
    kd : float or (float, float)
        Proportional gain K_d on e [1/s].
    k1 : float or (float, float)
        Observer integral gain K1 [1/s^2].
    k2 : float or (float, float)
        Observer proportional gain K2 [1/s].
    gc : float
        Pseudo-derivative cut-off g_c [rad/s].
    alpha : float
        Regularisation threshold α of eq. 27 on det(J M⁻¹ Jᵀ) [1/kg^2].
    safe_stop_force : float
        |F̂| threshold of the safe-stop baseline [N].
    """

    kp: tuple = (1600.0, 1600.0)
    kd: tuple = (80.0, 80.0)
    k1: tuple = (400.0, 400.0)
    k2: tuple = (40.0, 40.0)
    gc: float = 100.0
    alpha: float = 0.0645
    safe_stop_force: float = 10.0

    def __post_init__(self):
        for name, unit in (("kp", "1/s^2"), ("kd", "1/s"), ("k1", "1/s^2"), ("k2", "1/s")):
            object.__setattr__(self, name, _pair(name, getattr(self, name), unit))
        for name, unit in (("gc", "rad/s"), ("alpha", "1/kg^2"), ("safe_stop_force", "N")):
            object.__setattr__(self, name, positive(getattr(self, name), f"gain {name}", unit))

    def max_rate(self) -> float:
        """Fastest rate of the loop [1/s]: max(g_c, K_d, K2, √K_p, √K1)."""
        return max(self.gc, *self.kd, *self.k2, *(math.sqrt(k) for k in self.kp),
                   *(math.sqrt(k) for k in self.k1))

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


#: The paper's gains (docs/model.md §4).
PAPER_GAINS = Gains()


@njit(cache=True)
def tracking_error(xd, yd, xadj, yadj, x, y):
    """Eq. 20: e = x_d − x_adj − x [m]."""
    return xd - xadj - x, yd - yadj - y


@njit(cache=True)
def reference_velocity(vxd, vyd, vxadj, vyadj, ex, ey, iex, iey, kdx, kdy, kpx, kpy):
    """Eqs. 4, 19: v_ref = x_d' − x_adj' + K_d e + K_p ∫e dt [m/s]."""
    return (vxd - vxadj + kdx * ex + kpx * iex, vyd - vyadj + kdy * ey + kpy * iey)


@njit(cache=True)
def momentum_reference(l11, l12, l22, vx, vy, lhx, lhy, compensate):
    """p_ref = M̄ v_ref − L̂_ext [N*s]; the L̂ term is the external-momentum compensator.

    ``l11, l12, l22`` are the entries of the (regularised) M̄ [kg]; ``compensate`` switches the
    compensator (False: p_ref = M̄ v_ref).
    """
    px = l11 * vx + l12 * vy
    py = l12 * vx + l22 * vy
    if compensate:
        px -= lhx
        py -= lhy
    return px, py


@njit(cache=True)
def pseudo_derivative(u1, u2, z1, z2, gc):
    """Eqs. 2, 26: output of D_gc(s) = g_c s/(g_c + s) with state z: τ_ref = g_c (u − z) [N*m].

    The state rate is z' = τ_ref (advance z with the caller's step).
    """
    return gc * (u1 - z1), gc * (u2 - z2)


@njit(cache=True)
def compensator_torque(tref1, tref2, dk1, dk2, g1, g2):
    """Eq. 10 (C_ff): τ = τ_ref − ∂K/∂θ + G(θ) [N*m] (τ_dis = 0 nominal)."""
    return tref1 - dk1 + g1, tref2 - dk2 + g2
