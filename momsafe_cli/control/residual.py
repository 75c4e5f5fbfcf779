"""Generalized-momentum residual observer (docs/model.md §9.1; not in the paper).

The collision-detection observer of De Luca and Mattone and of Haddadin, De Luca and
Albu-Schäffer ("Robot Collisions", 2017), in joint space.  With the generalized momentum
p = M(θ) θ' the arm obeys (Lagrange, docs/model.md §3)::

    p' = τ + τ_ext + Cᵀ(θ, θ') θ' − G(θ),        Cᵀ θ' = ∂K/∂θ         (Ṁ = C + Cᵀ)

so the residual::

    r = K_O ( p − p(0) − ∫ (τ + ∂K/∂θ − G + r) dt )

obeys r' = K_O (τ_ext − r): r = K_O/(s + K_O) τ_ext per joint, a first-order lag of time
constant 1/K_O, with no Jacobian, no operational-space inertia and hence no phantom at the
singular start (the paper's observer, eqs. 13–15, maps through M̄ and the constant-Jacobian
step of eq. 12).  M, ∂K/∂θ and G are the controller's own model of the arm (docs/model.md §4:
the measured angles, the true joint velocities), τ the torque the controller commands.

The momentum residual itself, q = p − p(0) − ∫(τ + ∂K/∂θ − G) dt = ∫τ_ext dt, is the joint
impulse with no lag at all; r/K_O is the part of it the integral ∫r dt has not caught up
with yet (q = ∫r dt + r/K_O exactly).

Around it (all in joint space, composed by the compiled loop):

* a free-motion least-squares fit r ≈ ε̂ τ_f of a relative mass error of the model
  (:func:`model_scale_rates`, :func:`model_scale`, :func:`fit_weight`); downstream everything
  uses the compensated residual r_c = r − ε̂ τ_f;
* a contact monitor with hysteresis on |r_c| (:func:`contact_monitor`);
* the gated, lag-free impulse ĥ = ∫_contact r_c dt + r_c/K_O (:func:`lag_free_impulse`):
  integrated only while a contact is detected, so a constant model-error residual never
  accumulates in free motion;
* the end-effector equivalents through J's singular values floored at λ
  (:func:`floored_transpose_solve`) and the bound on them (:func:`inverse_transpose_bound`).

States: the integral I = ∫(τ + ∂K/∂θ − G + r) dt (I(0) = 0), advanced by the caller with the
same forward step as the controller's states; p(0) the momentum at the start (0 at rest).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from momsafe_cli.errors import ParameterError, quote


@dataclass(frozen=True)
class ResidualParams:
    """Parameters of the residual observer and of its contact monitor (docs/model.md §9.1).

    Parameters
    ----------
    gain : float or (float, float)
        Observer gain K_O per joint [1/s]: r = K_O/(s + K_O) τ_ext.
    contact_on : float
        |r| above which a contact is detected [N*m].
    contact_off : float
        |r| below which it is released [N*m], < ``contact_on``.
    model_uncertainty : float
        ε_max: the largest relative mass error of the controller's arm model the free-motion
        fit r ≈ ε̂ τ_f may explain [-] (:func:`model_scale_rates`).
    fit_window : float
        Forgetting time constant of that fit [s].
    singular_floor : float
        λ: the smallest singular value of J the end-effector maps trust [m]
        (:func:`floored_transpose_solve`, :func:`inverse_transpose_bound`).
    """

    gain: tuple = (100.0, 100.0)
    contact_on: float = 0.3
    contact_off: float = 0.15
    model_uncertainty: float = 0.2
    fit_window: float = 3.0
    singular_floor: float = 0.02

    def __post_init__(self):
        g = np.broadcast_to(np.asarray(self.gain, dtype=float), (2,))
        if not np.all(np.isfinite(g)) or np.any(g <= 0):
            raise ParameterError(f"residual observer gain K_O must be finite and > 0 [1/s], "
                                 f"got {quote(self.gain)}")
        object.__setattr__(self, "gain", (float(g[0]), float(g[1])))
        for name, unit in (("contact_on", "N*m"), ("contact_off", "N*m"), ("singular_floor", "m"),
                           ("model_uncertainty", "-"), ("fit_window", "s")):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (
                    v == 0 and name != "model_uncertainty"):
                raise ParameterError(f"residual observer {name} must be finite and > 0 "
                                     f"(>= 0 for model_uncertainty) [{unit}], got {quote(v)}")
            object.__setattr__(self, name, float(v))
        if self.contact_off >= self.contact_on:
            raise ParameterError(f"contact_off ({self.contact_off:g} N*m) must be below "
                                 f"contact_on ({self.contact_on:g} N*m): the hysteresis")

    def max_rate(self) -> float:
        """Fastest rate of the observer [1/s] (the step bound of docs/model.md §4)."""
        return max(self.gain)

    def to_dict(self) -> dict:
        return {"gain": list(self.gain), "contact_on_Nm": self.contact_on,
                "contact_off_Nm": self.contact_off,
                "model_uncertainty": self.model_uncertainty, "fit_window_s": self.fit_window,
                "singular_floor_m": self.singular_floor}

    @classmethod
    def from_dict(cls, d: dict | None) -> ResidualParams:
        if not d:
            return cls()
        return cls(gain=tuple(d["gain"]), contact_on=d["contact_on_Nm"],
                   contact_off=d["contact_off_Nm"],
                   model_uncertainty=d["model_uncertainty"], fit_window=d["fit_window_s"],
                   singular_floor=d["singular_floor_m"])


#: The residual observer's default parameters (docs/model.md §9.4).
RESIDUAL_DEFAULTS = ResidualParams()


@njit(cache=True)
def generalized_momentum(m11, m12, m22, w1, w2):
    """p = M(θ) θ' [N*m*s] for M [kg*m^2] (symmetric: m11, m12, m22) and θ' [rad/s]."""
    return m11 * w1 + m12 * w2, m12 * w1 + m22 * w2


@njit(cache=True)
def residual_output(p1, p2, p01, p02, i1, i2, ko1, ko2):
    """The residual r = K_O (p − p(0) − I) [N*m], the estimate of τ_ext.

    Parameters
    ----------
    p1, p2 : float
        Generalized momentum M θ' now [N*m*s].
    p01, p02 : float
        Generalized momentum at the start [N*m*s].
    i1, i2 : float
        Observer state I = ∫(τ + ∂K/∂θ − G + r) dt [N*m*s].
    ko1, ko2 : float
        Observer gain K_O per joint [1/s].
    """
    return ko1 * (p1 - p01 - i1), ko2 * (p2 - p02 - i2)


@njit(cache=True)
def residual_rate(tau1, tau2, dk1, dk2, g1, g2, r1, r2):
    """Rate of the state I: τ + ∂K/∂θ − G + r [N*m].

    Parameters
    ----------
    tau1, tau2 : float
        Commanded joint torque τ [N*m].
    dk1, dk2 : float
        ∂K/∂θ = Cᵀ θ' of the controller's model [N*m].
    g1, g2 : float
        Gravity torque G(θ) of the controller's model [N*m].
    r1, r2 : float
        Residual r [N*m].
    """
    return tau1 + dk1 - g1 + r1, tau2 + dk2 - g2 + r2


@njit(cache=True)
def torque_filter_rate(tf1, tf2, tau1, tau2, ko1, ko2):
    """Rate [N*m/s] of τ_f = K_O/(s + K_O) τ: the commanded torque τ [N*m] through the
    observer's lag (state τ_f [N*m], gain K_O [1/s])."""
    return ko1 * (tau1 - tf1), ko2 * (tau2 - tf2)


@njit(cache=True)
def fit_weight(r1, r2, on, off):
    """Weight [-] of the present sample in the fit r ≈ ε̂ τ_f: 1 while the compensated residual
    (r1, r2) [N*m] is below the release threshold ``off`` [N*m], falling linearly to 0 at the
    detection threshold ``on`` [N*m], so a contact building up below ``on`` is not learnt as
    a model error (fitted away) before it is detected."""
    n = math.sqrt(r1 * r1 + r2 * r2)
    return max(0.0, min(1.0, (on - n) / (on - off)))


@njit(cache=True)
def model_scale_rates(s1, s2, r1, r2, tf1, tf2, window):
    """Rates of the exponentially weighted sums S1 = ⟨r, τ_f⟩ [N^2*m^2] and S2 = ⟨τ_f, τ_f⟩
    [N^2*m^2] (time constant ``window`` [s]) of the least-squares fit r ≈ ε τ_f.

    If the controller's model is the plant's with every mass and inertia scaled by 1 + ε
    (M, C, G and ∂K/∂θ are linear in them) then p_model = (1 + ε) p and the residual's input
    is ṗ_model − (τ + (1 + ε)(∂K/∂θ − G)) = ε τ + (1 + ε) τ_ext: in free motion r = ε τ_f
    exactly (τ_f the commanded torque through the observer's lag), and a gravity error at rest
    is its constant part.  Fitted only while no contact is detected.

    Parameters
    ----------
    s1, s2 : float
        The sums [N^2*m^2].
    r1, r2 : float
        Residual r [N*m].
    tf1, tf2 : float
        τ_f [N*m].
    window : float
        Forgetting time constant [s].
    """
    return (r1 * tf1 + r2 * tf2 - s1) / window, (tf1 * tf1 + tf2 * tf2 - s2) / window


#: |τ_f| below which the fit r ≈ ε̂ τ_f is not trusted (ε̂ → 0) [N*m].
FIT_FLOOR = 0.1


@njit(cache=True)
def model_scale(s1, s2, eps_max, floor):
    """ε̂ = S1 / (S2 + floor²) [-], clipped to ±``eps_max`` [-]; ``floor`` [N*m] keeps ε̂ at 0
    while the arm is not yet excited (hanging at rest G = 0, τ = 0)."""
    e = s1 / (s2 + floor * floor)
    return max(-eps_max, min(eps_max, e))


@njit(cache=True, inline="always")
def model_corrected_residual(r1, r2, s1, s2, tf1, tf2, eps_max):
    """The residual with the model-error part ε̂ τ_f removed, r − ε̂ τ_f [N*m]: the joint-space
    estimate of τ_ext (ε̂ of :func:`model_scale` from the fit's sums S1, S2 [N^2*m^2] with the
    floor :data:`FIT_FLOOR`; r and τ_f [N*m]; ``eps_max`` [-])."""
    eh = model_scale(s1, s2, eps_max, FIT_FLOOR)
    return r1 - eh * tf1, r2 - eh * tf2


@njit(cache=True)
def contact_monitor(detected, r1, r2, on, off):
    """Contact detection with hysteresis on the joint-space torque estimate.

    A contact is detected when |r| passes ``on`` and released when it falls below ``off``
    (< ``on``), so a residual below ``on`` (what is left of a model error after the ε̂ τ_f
    correction) never counts as contact.  Joint space: no Jacobian, so nothing blows up near
    the singular start.

    Parameters
    ----------
    detected : bool
        Whether a contact was detected at the previous step.
    r1, r2 : float
        Estimate of τ_ext [N*m].
    on, off : float
        Detection and release thresholds on |r| [N*m], on > off > 0.
    """
    n2 = r1 * r1 + r2 * r2
    if detected:
        return n2 >= off * off
    return n2 > on * on


@njit(cache=True)
def lag_free_impulse(h1, h2, r1, r2, ko1, ko2, detected):
    """Joint impulse estimate ĥ = ∫_contact r dt + r/K_O [N*m*s] (docs/model.md §9.1).

    ``h1, h2`` is ∫r dt accumulated while a contact was detected [N*m*s]; the r/K_O term is
    the part of the impulse the first-order lag has not delivered to ∫r yet (added only in
    contact, so free motion shows 0).  ``r1, r2`` [N*m], ``ko1, ko2`` [1/s].
    """
    if detected:
        return h1 + r1 / ko1, h2 + r2 / ko2
    return h1, h2


@njit(cache=True)
def floored_transpose_solve(j11, j12, j21, j22, lam, v1, v2):
    """f = (J Jᵀ)_λ⁻¹ J v: the end-effector equivalent of a joint vector, Jᵀ f = v, with the
    singular values σ of J floored at λ.

    (J Jᵀ)_λ is J Jᵀ with its eigenvalues σ² raised to at least λ².  Where σ_min(J) ≥ λ this is
    J⁻ᵀ v exactly; near a singular pose (the paper's start) the weak direction's gain is
    σ/λ² ≤ 1/λ instead of 1/σ → ∞.  Its norm never exceeds
    :func:`inverse_transpose_bound`.

    Parameters
    ----------
    j11, j12, j21, j22 : float
        End-effector Jacobian J [m/rad].
    lam : float
        Floor λ of the singular values [m], > 0.
    v1, v2 : float
        Joint-space vector: a torque [N*m] (f a force [N]) or an impulse [N*m*s] (f [N*s]).
    """
    a11 = j11 * j11 + j12 * j12                       # J Jᵀ
    a12 = j11 * j21 + j12 * j22
    a22 = j21 * j21 + j22 * j22
    b1 = j11 * v1 + j12 * v2                          # J v
    b2 = j21 * v1 + j22 * v2
    half = 0.5 * (a11 + a22)
    disc = math.sqrt(0.25 * (a11 - a22) * (a11 - a22) + a12 * a12)
    e1 = half + disc                                  # eigenvalues e1 >= e2
    e2 = half - disc
    floor = lam * lam
    if e2 < floor:
        if a12 != 0.0:                                # eigenvector of e2
            u1, u2 = a12, e2 - a11
            n = math.sqrt(u1 * u1 + u2 * u2)
            u1 /= n
            u2 /= n
        elif a11 <= a22:
            u1, u2 = 1.0, 0.0
        else:
            u1, u2 = 0.0, 1.0
        d2 = floor - e2                               # raise e2 to λ² along u
        a11 += d2 * u1 * u1
        a12 += d2 * u1 * u2
        a22 += d2 * u2 * u2
        if e1 < floor:                                # and e1 along the other axis
            d1 = floor - e1
            a11 += d1 * u2 * u2
            a12 -= d1 * u1 * u2
            a22 += d1 * u1 * u1
    idet = 1.0 / (a11 * a22 - a12 * a12)
    return (a22 * b1 - a12 * b2) * idet, (a11 * b2 - a12 * b1) * idet


@njit(cache=True)
def inverse_transpose_bound(j11, j12, j21, j22, lam):
    """1 / max(σ_min(J), λ) [1/m]: the largest end-effector force (momentum) a unit joint
    torque (impulse) can stand for, over every direction: |J⁻ᵀ v| ≤ |v| / σ_min(J).

    σ_min is floored at λ [m] so the bound stays finite near singular poses
    (where it is conservative: 1/λ).  ``j11 .. j22`` is J [m/rad].
    """
    fro = j11 * j11 + j12 * j12 + j21 * j21 + j22 * j22
    det = j11 * j22 - j12 * j21
    disc = math.sqrt(max(fro * fro - 4.0 * det * det, 0.0))
    smin = math.sqrt(max(0.5 * (fro - disc), 0.0))
    return 1.0 / max(smin, lam)
