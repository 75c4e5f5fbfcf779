"""Adjustment loop (paper eq. 18; docs/model.md §4).

Per axis i, with the estimated momentum delivered to the human L̂_c = −L̂_ext::

    x_adj,i' = (M̄⁻¹ L̂_c)_i    if |L̂_c,i| > L_index,i
             = 0               otherwise  (x_adj holds: a decision of docs/model.md §4)

x_adj moves towards the delivered momentum, so the setpoint x_d − x_adj backs away from the
human.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def adjustment_rate(a11, a12, a22, lhx, lhy, lix, liy):
    """x_adj' [m/s] of eq. 18 and whether any axis is engaged.

    Parameters
    ----------
    a11, a12, a22 : float
        Entries of M̄⁻¹ [1/kg].
    lhx, lhy : float
        Estimated external momentum L̂_ext [N*s] (L̂_c = −L̂_ext).
    lix, liy : float
        Momentum limits L_index per axis [N*s], > 0.
    """
    lcx, lcy = -lhx, -lhy
    rx = a11 * lcx + a12 * lcy
    ry = a12 * lcx + a22 * lcy
    ex = abs(lcx) > lix
    ey = abs(lcy) > liy
    return (rx if ex else 0.0), (ry if ey else 0.0), (ex or ey)
