"""External-momentum observer (paper eqs. 13–17; docs/model.md §4).

::

    x̃   = x − x̂
    x̂'  = v_cmd + K2 x̃ + K1 ∫x̃ dt,     v_cmd = M̄⁻¹ p_ref            (eqs. 13, 14)
    L̂_ext = M̄ K1 ∫x̃ dt                                              (eq. 15)
    F̂    = M̄ K1 x̃                       (estimated external force, used by safe-stop)

**Decision (docs/model.md §4):** the input is the velocity actually commanded, v_cmd = M̄⁻¹ p_ref
(it includes the compensator term).  With constant J and M̄ this gives eq. 16,
L̂ = K1 (s² + K2 s + K1)⁻¹ L_ext, and for a constant force the steady error
L_ext − L̂ = K2 K1⁻¹ F_ext (eq. 17).  States x̂(0) = x(0), ∫x̃(0) = 0, advanced by forward Euler.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def observer_outputs(l11, l12, l22, x, y, xh, yh, ix, iy, k1x, k1y):
    """L̂_ext = M̄ K1 ∫x̃ [N*s] and F̂ = M̄ K1 x̃ [N] from the observer state.

    Parameters
    ----------
    l11, l12, l22 : float
        Entries of M̄ [kg].
    x, y : float
        Measured end-effector position [m].
    xh, yh : float
        Observer position x̂ [m].
    ix, iy : float
        Integral ∫x̃ dt [m*s].
    k1x, k1y : float
        Diagonal of K1 [1/s^2].
    """
    ax, ay = k1x * ix, k1y * iy
    bx, by = k1x * (x - xh), k1y * (y - yh)
    return (l11 * ax + l12 * ay, l12 * ax + l22 * ay,
            l11 * bx + l12 * by, l12 * bx + l22 * by)


@njit(cache=True)
def observer_rates(a11, a12, a22, px, py, x, y, xh, yh, ix, iy, k1x, k1y, k2x, k2y):
    """Rates (x̂', ∫x̃') of eqs. 13–14 [m/s, m].

    ``a11, a12, a22`` are the entries of M̄⁻¹ [1/kg]; ``px, py`` is p_ref [N*s].
    """
    ex, ey = x - xh, y - yh
    vx = a11 * px + a12 * py
    vy = a12 * px + a22 * py
    return vx + k2x * ex + k1x * ix, vy + k2y * ey + k1y * iy, ex, ey


@njit(cache=True, inline="always")
def lag_corrected_momentum(lhx, lhy, fhx, fhy, k1x, k1y, k2x, k2y):
    """L̂_ext + K2 K1⁻¹ F̂ [N*s]: the estimate with eq. 17's steady lag K2 K1⁻¹ F_ext put back
    (the lag-free impulse the ``bounded`` strategy reads from the paper's observer,
    docs/model.md §9.2), from L̂_ext [N*s], F̂ [N] and the diagonals of K1 [1/s^2], K2 [1/s]."""
    return lhx + k2x / k1x * fhx, lhy + k2y / k1y * fhy
