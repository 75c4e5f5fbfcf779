"""Nonlinear 5-element viscoelastic tissue (docs/model.md §1; paper §III-A, eqs. 21–25, Fig. 3).

A spring k1 in parallel with two Maxwell branches (k2–c2 and k3–c3) whose stiffnesses grow with
compression δ:  k1 = γ1 δ²,  k2 = γ2 δ³,  k3 = γ3 δ³.  Units are the paper's Table I system:
δ in [mm], force in [N], time in [s]; γ1 [N/mm^3], γ2 and γ3 [N/mm^4], c2 and c3 [N*s/mm].

Two forms are offered:

* **rate form** (default, ``"ode"``) for any measured compression history::

      F1 = γ1 δ³
      dF_i/dt = k_i(δ) δ' − (k_i(δ)/c_i) F_i        (i = 2, 3;  F_i(0) = 0)
      F  = max(0, F1 + F2 + F3)

  integrated by an exact exponential update with δ' and k_i (at the interval's mid-point
  compression) held over each sample interval — second order in the sample interval and
  unconditionally stable.  The branch states reset to 0 whenever δ returns to 0
  (docs/model.md §1 decision: the tissue has recovered).

* **closed form** (``"closed-form"``): the paper's eq. 22 for the ideal ramp-hold of eq. 21,
  with k_i evaluated at the current compression x_c(t) (eqs. 23–25).  Valid only for that input.

The per-sample kernels are numba-compiled; :func:`tissue_step` is the single step shared by
the fit (here) and the closed-loop simulation core.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from momsafe_cli.errors import ParameterError, quote

#: Parameter order used by every array interface.
PARAM_NAMES = ("gamma1", "gamma2", "gamma3", "c2", "c3")
#: Units of each parameter (Table I system: mm, N, s).
PARAM_UNITS = {"gamma1": "N/mm^3", "gamma2": "N/mm^4", "gamma3": "N/mm^4",
               "c2": "N*s/mm", "c3": "N*s/mm"}
#: Stiffness exponents n_i in k_i = γ_i δ^n_i (paper: 2, 3, 3).
DEFAULT_EXPONENTS = (2.0, 3.0, 3.0)


@dataclass(frozen=True)
class TissueParams:
    """Parameters of the nonlinear 5-element model.

    Parameters
    ----------
    gamma1 : float
        Elastic spring coefficient, k1 = γ1 δ² [N/mm^3].
    gamma2 : float
        Slow Maxwell branch stiffness coefficient, k2 = γ2 δ³ [N/mm^4].
    gamma3 : float
        Fast Maxwell branch stiffness coefficient, k3 = γ3 δ³ [N/mm^4].
    c2 : float
        Slow branch damping [N*s/mm].
    c3 : float
        Fast branch damping [N*s/mm].
    """

    gamma1: float
    gamma2: float
    gamma3: float
    c2: float
    c3: float

    def __post_init__(self):
        for name in PARAM_NAMES:
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value)
                    and value > 0):
                raise ParameterError(
                    f"tissue parameter {name} must be a finite positive number "
                    f"[{PARAM_UNITS[name]}], got {quote(value)}")

    def as_array(self) -> np.ndarray:
        """Parameters as a float array in :data:`PARAM_NAMES` order."""
        return np.array([getattr(self, n) for n in PARAM_NAMES], dtype=float)

    @classmethod
    def from_array(cls, values) -> TissueParams:
        """Build from a sequence in :data:`PARAM_NAMES` order."""
        return cls(*(float(v) for v in values))

    def to_dict(self) -> dict:
        """Plain ``{name: value}`` mapping."""
        return asdict(self)

    def relaxation_times(self, delta_mm: float) -> tuple[float, float]:
        """Maxwell time constants τ_i = c_i / k_i(δ) [s] at compression ``delta_mm`` [mm]."""
        d3 = delta_mm ** 3
        return self.c2 / (self.gamma2 * d3), self.c3 / (self.gamma3 * d3)


#: Paper Table I (32 mm compression at 250 mm/s).
TABLE_I = TissueParams(gamma1=3.11e-4, gamma2=3.27e-6, gamma3=1.48e-5, c2=0.3934, c3=0.0415)


@njit(cache=True, inline="always")
def _maxwell_update(force, stiffness, damping, rate, dt):
    """Exact update of dF/dt = k δ' − (k/c) F over dt with k, δ' held constant [N]."""
    # F(dt) = F + (c δ' − F)(1 − e^{−k dt / c}); expm1 keeps it exact as k -> 0.
    return force - (damping * rate - force) * math.expm1(-stiffness / damping * dt)


@njit(cache=True)
def tissue_step(f2, f3, d0, d1, dt, g1, g2, g3, c2, c3, n1, n2, n3):
    """Advance the tissue over one interval from compression d0 to d1 [mm] in dt [s].

    Parameters
    ----------
    f2, f3 : float
        Maxwell branch forces at the start of the interval [N].
    d0, d1 : float
        Compression at the start and the end of the interval [mm] (0 when not in contact).
    dt : float
        Interval length [s], > 0.
    g1, g2, g3 : float
        γ1 [N/mm^(n1+1)], γ2 and γ3 [N/mm^(n+1)].
    c2, c3 : float
        Branch dampings [N*s/mm].
    n1, n2, n3 : float
        Stiffness exponents (paper: 2, 3, 3).

    Returns
    -------
    force, f2, f3 : float
        Contact force max(0, F1 + F2 + F3) at d1 [N] and the new branch forces [N].
    """
    if d1 <= 0.0:
        # Out of contact: the tissue has recovered (docs/model.md §1 decision).
        return 0.0, 0.0, 0.0
    d0 = max(d0, 0.0)
    dm = 0.5 * (d0 + d1)
    rate = (d1 - d0) / dt
    f2 = _maxwell_update(f2, g2 * dm ** n2, c2, rate, dt)
    f3 = _maxwell_update(f3, g3 * dm ** n3, c3, rate, dt)
    total = g1 * d1 ** (n1 + 1.0) + f2 + f3
    return max(total, 0.0), f2, f3


@njit(cache=True)
def _rate_form_kernel(t, delta, g1, g2, g3, c2, c3, n1, n2, n3, out):
    f2 = 0.0
    f3 = 0.0
    d0 = max(delta[0], 0.0)
    out[0] = g1 * d0 ** (n1 + 1.0) if d0 > 0.0 else 0.0
    for i in range(1, t.shape[0]):
        out[i], f2, f3 = tissue_step(f2, f3, delta[i - 1], delta[i], t[i] - t[i - 1],
                                     g1, g2, g3, c2, c3, n1, n2, n3)
    return out


def _as_params(params) -> np.ndarray:
    if isinstance(params, TissueParams):
        return params.as_array()
    arr = np.asarray(params, dtype=float)
    if arr.shape != (5,):
        raise ParameterError(f"expected 5 tissue parameters {PARAM_NAMES}, got shape {arr.shape}")
    return arr


def rate_form_force(t, delta, params=TABLE_I, exponents=DEFAULT_EXPONENTS) -> np.ndarray:
    """Contact force of the rate form for a sampled compression history (docs/model.md §1).

    Parameters
    ----------
    t : array_like
        Sample times, strictly increasing [s].
    delta : array_like
        Compression at each sample [mm]; values <= 0 mean no contact.
    params : TissueParams or array_like
        Tissue parameters (γ1, γ2, γ3, c2, c3) [N/mm^3, N/mm^4, N/mm^4, N*s/mm, N*s/mm].
    exponents : tuple of float
        Stiffness exponents (n1, n2, n3) with k_i = γ_i δ^n_i [-]; the paper's (2, 3, 3).

    Returns
    -------
    numpy.ndarray
        Force on the impactor, >= 0 [N].
    """
    t = np.ascontiguousarray(t, dtype=float)
    delta = np.ascontiguousarray(delta, dtype=float)
    if t.shape != delta.shape or t.ndim != 1 or t.size == 0:
        raise ParameterError("t and delta must be 1-D arrays of the same, non-zero length")
    p = _as_params(params)
    n1, n2, n3 = (float(e) for e in exponents)
    out = np.empty_like(t)
    return _rate_form_kernel(t, delta, *p, n1, n2, n3, out)  # type: ignore[call-arg]


def ramp_hold_compression(t, velocity_mm_s=250.0, max_compression_mm=32.0) -> np.ndarray:
    """The ideal ramp-hold compression x_c(t) of the paper's eq. 21 [mm].

    Parameters
    ----------
    t : array_like
        Time since contact [s]; negative times give 0.
    velocity_mm_s : float
        Ramp velocity v_c [mm/s].
    max_compression_mm : float
        Compression held after the ramp [mm].
    """
    t = np.asarray(t, dtype=float)
    return np.clip(velocity_mm_s * t, 0.0, max_compression_mm)


def closed_form_force(t, params=TABLE_I, velocity_mm_s=250.0, max_compression_mm=32.0,
                      exponents=DEFAULT_EXPONENTS) -> np.ndarray:
    """The paper's closed-form ramp-hold response (eq. 22 with eqs. 23–25).

    For constant k_i the 5-element model under the ramp-hold of eq. 21 (ramp at v up to
    x_max at t_r = x_max / v, then hold) gives

        t <= t_r:  F = k1 v t + Σ_i c_i v (1 − exp(−k_i t / c_i))
        t >  t_r:  F = k1 x_max + Σ_i c_i v (exp(−k_i (t − t_r) / c_i) − exp(−k_i t / c_i))

    and the paper evaluates k_i at the current compression x_c(t) (eqs. 23–25).  This is
    exact only for constant k_i; for the nonlinear model it is the paper's approximation and
    differs from the rate form during the ramp.  Valid only for the ideal ramp-hold input.

    Parameters
    ----------
    t : array_like
        Time since contact [s].
    params : TissueParams or array_like
        Tissue parameters [N/mm^3, N/mm^4, N/mm^4, N*s/mm, N*s/mm].
    velocity_mm_s : float
        Ramp velocity v [mm/s].
    max_compression_mm : float
        Held compression x_max [mm].
    exponents : tuple of float
        Stiffness exponents (n1, n2, n3) [-].

    Returns
    -------
    numpy.ndarray
        Force [N] (0 before contact).
    """
    t = np.asarray(t, dtype=float)
    g1, g2, g3, c2, c3 = _as_params(params)
    n1, n2, n3 = exponents
    v = float(velocity_mm_s)
    xmax = float(max_compression_mm)
    if v <= 0 or xmax <= 0:
        raise ParameterError("velocity_mm_s and max_compression_mm must be > 0")
    tr = xmax / v
    xc = ramp_hold_compression(t, v, xmax)
    tt = np.maximum(t, 0.0)
    force = g1 * xc ** (n1 + 1.0)
    for g, c, n in ((g2, c2, n2), (g3, c3, n3)):
        a = g * xc ** n / c  # k_i(x_c(t)) / c_i  [1/s]
        ramp = c * v * -np.expm1(-a * tt)
        # the hold branch only where it is used: before tr its exp(+a (tr - t)) overflows
        hold = c * v * (np.exp(-a * np.maximum(tt - tr, 0.0)) - np.exp(-a * tt))
        force = force + np.where(tt <= tr, ramp, hold)
    return np.where(t > 0, np.maximum(force, 0.0), 0.0)
