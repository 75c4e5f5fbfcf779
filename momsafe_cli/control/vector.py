"""The control blocks over vectors: n joints, an m-axis task (docs/model.md §11.4).

One function per block of :mod:`.controller`, :mod:`.observer`, :mod:`.adjustment`,
:mod:`.residual` and :mod:`.bounded`, with the same name, the same equation and the same
argument order, the per-axis scalars replaced by arrays: task vectors (m,) [m, m/s, N*s],
joint vectors (n,) [rad, N*m], matrices (k, k).  Outputs go into caller-owned arrays (the last
arguments), so nothing is allocated per step; a block returning a flag or a scalar returns it.
For n = m = 2 each reduces to the scalar block (tested to 1e-12 on random inputs against it).

Blocks that were never 2R-specific are used as they are: ``residual.model_scale``,
``bounded.retreat_goal``, ``bounded.retreat_rate``.  The operational-space quantities (M̄,
its regularisation, the null-space posture, the end-effector maps J_λ⁻ᵀ) are in :mod:`.task`;
∂K/∂q = Cᵀ(q, q̇) q̇ is :func:`momsafe_cli.robot.chain.coriolis_transpose` (docs/model.md §11.4).
"""

from __future__ import annotations

import math

from numba import njit

from momsafe_cli.control.bounded import APPROACH_SPEED_MIN

# Controller (eqs. 2–10, 19, 20, 26; docs/model.md §4) -------------------------------------


@njit(cache=True, nogil=True)
def tracking_error(xd, xadj, x, e):
    """Eq. 20: e = x_d − x_adj − x [m], each (m,), into ``e``."""
    for i in range(e.shape[0]):
        e[i] = xd[i] - xadj[i] - x[i]


@njit(cache=True, nogil=True)
def reference_velocity(vd, vadj, e, ie, kd, kp, v):
    """Eqs. 4, 19: v_ref = x_d' − x_adj' + K_d e + K_p ∫e dt [m/s] into ``v`` (m,).

    ``vd``, ``vadj`` [m/s], ``e`` [m], ``ie`` [m*s], diagonals ``kd`` [1/s], ``kp`` [1/s^2].
    """
    for i in range(v.shape[0]):
        v[i] = vd[i] - vadj[i] + kd[i] * e[i] + kp[i] * ie[i]


@njit(cache=True, nogil=True)
def momentum_reference(Mbar, v, lh, compensate, p):
    """p_ref = M̄ v_ref − L̂_ext [N*s] into ``p`` (m,); ``compensate`` False: p_ref = M̄ v_ref.

    ``Mbar`` the (regularised) M̄ (m, m) [kg], ``v`` v_ref [m/s], ``lh`` L̂_ext [N*s].
    """
    m = p.shape[0]
    for r in range(m):
        s = 0.0
        for c in range(m):
            s += Mbar[r, c] * v[c]
        p[r] = s - lh[r] if compensate else s


@njit(cache=True, nogil=True)
def pseudo_derivative(u, z, gc, tref):
    """Eqs. 2, 26: τ_ref = g_c (u − z) [N*m] into ``tref`` (n,), the output of
    D_gc(s) = g_c s/(g_c + s) on u = Jᵀ p_ref [N*m*s] with state z [N*m*s] (z' = τ_ref),
    ``gc`` [rad/s]."""
    for i in range(tref.shape[0]):
        tref[i] = gc * (u[i] - z[i])


@njit(cache=True, nogil=True)
def compensator_torque(tref, dk, g, tau):
    """Eq. 10 (C_ff): τ = τ_ref − ∂K/∂q + g(q) [N*m] into ``tau`` (n,); ``dk`` = Cᵀq̇ [N*m],
    ``g`` the gravity torque [N*m]."""
    for i in range(tau.shape[0]):
        tau[i] = tref[i] - dk[i] + g[i]


# External-momentum observer (eqs. 13–17; docs/model.md §4) --------------------------------


@njit(cache=True, nogil=True)
def observer_outputs(Mbar, x, xh, ix, k1, lh, fh):
    """L̂_ext = M̄ K1 ∫x̃ [N*s] into ``lh`` and F̂ = M̄ K1 x̃ [N] into ``fh`` (m,).

    Parameters
    ----------
    Mbar : numpy.ndarray
        M̄ (m, m) [kg].
    x, xh : numpy.ndarray
        Measured task position and the observer's x̂ (m,) [m].
    ix : numpy.ndarray
        ∫x̃ dt (m,) [m*s].
    k1 : numpy.ndarray
        Diagonal of K1 (m,) [1/s^2].
    """
    m = lh.shape[0]
    for r in range(m):
        a = 0.0
        b = 0.0
        for c in range(m):
            a += Mbar[r, c] * (k1[c] * ix[c])
            b += Mbar[r, c] * (k1[c] * (x[c] - xh[c]))
        lh[r] = a
        fh[r] = b


@njit(cache=True, nogil=True)
def observer_rates(Ar, p, x, xh, ix, k1, k2, dxh, dix):
    """Rates of eqs. 13–14 into ``dxh`` (x̂' [m/s]) and ``dix`` (∫x̃' = x̃ [m]), each (m,).

    ``Ar`` is M̄⁻¹ (the regularised J M⁻¹ Jᵀ, (m, m) [1/kg]), ``p`` p_ref [N*s], ``x``, ``xh``
    [m], ``ix`` [m*s], diagonals ``k1`` [1/s^2], ``k2`` [1/s]:
    x̂' = M̄⁻¹ p_ref + K2 x̃ + K1 ∫x̃ dt.
    """
    m = dxh.shape[0]
    for r in range(m):
        s = 0.0
        for c in range(m):
            s += Ar[r, c] * p[c]
        e = x[r] - xh[r]
        dxh[r] = s + k2[r] * e + k1[r] * ix[r]
        dix[r] = e


@njit(cache=True, nogil=True)
def lag_corrected_momentum(lh, fh, k1, k2, out):
    """L̂_ext + K2 K1⁻¹ F̂ [N*s] into ``out`` (m,): eq. 17's steady lag put back (``lh``
    L̂_ext [N*s], ``fh`` F̂ [N], diagonals ``k1`` [1/s^2], ``k2`` [1/s])."""
    for i in range(out.shape[0]):
        out[i] = lh[i] + k2[i] / k1[i] * fh[i]


# Adjustment loop (eq. 18; docs/model.md §4) -----------------------------------------------


@njit(cache=True, nogil=True)
def adjustment_rate(Ar, lh, li, rate):
    """x_adj' [m/s] of eq. 18 into ``rate`` (m,); returns whether any axis is engaged.

    Per axis i, with L̂_c = −L̂_ext: x_adj,i' = (M̄⁻¹ L̂_c)_i if |L̂_c,i| > L_index,i, else 0.
    ``Ar`` M̄⁻¹ (m, m) [1/kg], ``lh`` L̂_ext [N*s], ``li`` L_index per axis [N*s], > 0.
    """
    m = rate.shape[0]
    engaged = False
    for r in range(m):
        s = 0.0
        for c in range(m):
            s -= Ar[r, c] * lh[c]
        if abs(lh[r]) > li[r]:
            rate[r] = s
            engaged = True
        else:
            rate[r] = 0.0
    return engaged


# Residual observer and contact monitor (docs/model.md §9.1) -------------------------------


@njit(cache=True, nogil=True)
def generalized_momentum(M, qd, p):
    """p = M(q) q̇ [N*m*s] into ``p`` (n,) for M (n, n) [kg*m^2] and q̇ (n,) [rad/s]."""
    n = p.shape[0]
    for r in range(n):
        s = 0.0
        for c in range(n):
            s += M[r, c] * qd[c]
        p[r] = s


@njit(cache=True, nogil=True)
def residual_output(p, p0, i, ko, r):
    """r = K_O (p − p(0) − I) [N*m] into ``r`` (n,): p, p(0) [N*m*s], the observer state
    I [N*m*s], the gains K_O [1/s]."""
    for k in range(r.shape[0]):
        r[k] = ko[k] * (p[k] - p0[k] - i[k])


@njit(cache=True, nogil=True)
def residual_rate(tau, dk, g, r, out):
    """Rate of the state I: τ + ∂K/∂q − g + r [N*m] into ``out`` (n,): τ the commanded
    torque, ∂K/∂q = Cᵀq̇ and g the controller's model, r the residual, all [N*m]."""
    for k in range(out.shape[0]):
        out[k] = tau[k] + dk[k] - g[k] + r[k]


@njit(cache=True, nogil=True)
def torque_filter_rate(tf, tau, ko, out):
    """Rate [N*m/s] of τ_f = K_O/(s + K_O) τ into ``out`` (n,): state τ_f [N*m], commanded
    τ [N*m], K_O [1/s]."""
    for k in range(out.shape[0]):
        out[k] = ko[k] * (tau[k] - tf[k])


@njit(cache=True, nogil=True)
def _norm(v):
    s = 0.0
    for k in range(v.shape[0]):
        s += v[k] * v[k]
    return math.sqrt(s)


@njit(cache=True, nogil=True)
def fit_weight(r, on, off):
    """Weight [-] of the present sample in the fit r ≈ ε̂ τ_f: 1 while |r| (n,) [N*m] is below
    ``off`` [N*m], falling linearly to 0 at ``on`` [N*m]."""
    return max(0.0, min(1.0, (on - _norm(r)) / (on - off)))


@njit(cache=True, nogil=True)
def model_scale_rates(s1, s2, r, tf, window):
    """Rates of S1 = ⟨r, τ_f⟩ and S2 = ⟨τ_f, τ_f⟩ [N^2*m^2] with forgetting time ``window``
    [s]; ``r``, ``tf`` (n,) [N*m].  Returns (S1', S2') [N^2*m^2/s]."""
    a = 0.0
    b = 0.0
    for k in range(r.shape[0]):
        a += r[k] * tf[k]
        b += tf[k] * tf[k]
    return (a - s1) / window, (b - s2) / window


@njit(cache=True, nogil=True)
def compensated_residual(r, eps, tf, out):
    """r_c = r − ε̂ τ_f [N*m] into ``out`` (n,): the residual with the fitted model-error part
    removed (ε̂ [-] from ``residual.model_scale``, τ_f [N*m])."""
    for k in range(out.shape[0]):
        out[k] = r[k] - eps * tf[k]


@njit(cache=True, nogil=True)
def contact_monitor(detected, r, on, off):
    """Contact detection with hysteresis on |r| (n,) [N*m]: detected when |r| > ``on``,
    released when |r| < ``off`` [N*m] (on > off > 0); ``detected`` the previous state."""
    n2 = 0.0
    for k in range(r.shape[0]):
        n2 += r[k] * r[k]
    if detected:
        return n2 >= off * off
    return n2 > on * on


@njit(cache=True, nogil=True)
def lag_free_impulse(h, r, ko, detected, out):
    """ĥ = ∫_contact r dt + r/K_O [N*m*s] into ``out`` (n,) while ``detected``, else
    ∫_contact r dt (``h`` [N*m*s], ``r`` [N*m], ``ko`` [1/s])."""
    for k in range(out.shape[0]):
        out[k] = h[k] + r[k] / ko[k] if detected else h[k]


# The bounded strategy (docs/model.md §9.2–9.3) --------------------------------------------


@njit(cache=True, nogil=True)
def momentum_bound(gain, h, r, depth, reaction, speed):
    """Λ = gain (|ĥ| + |r| (T_r + d/(2 v_r))) [N*s] and its horizon [s].

    ``gain`` ‖J_λ⁻ᵀ‖ [1/m] (:func:`momsafe_cli.control.task.inverse_transpose_bound`), ``h``
    ĥ (n,) [N*m*s], ``r`` (n,) [N*m], ``depth`` d [m], ``reaction`` T_r [s], ``speed`` v_r
    [m/s].
    """
    horizon = reaction + 0.5 * depth / speed
    return gain * (_norm(h) + horizon * _norm(r)), horizon


@njit(cache=True, nogil=True)
def integral_handover(ie, e, kd, kp, out):
    """∫e after the trigger, ∫e + K_p⁻¹ K_d e [m*s], into ``out`` (m,) (``ie`` [m*s], ``e``
    [m], ``kd`` [1/s], ``kp`` [1/s^2]; ``out`` may be ``ie``)."""
    for i in range(out.shape[0]):
        out[i] = ie[i] + kd[i] / kp[i] * e[i]


@njit(cache=True, nogil=True)
def retreat_direction(v, f, w):
    """Unit retreat direction [-] into ``w`` (m,): −ẋ/|ẋ| for the task velocity ``v`` [m/s]
    at detection if |ẋ| ≥ APPROACH_SPEED_MIN, else along the estimated force ``f`` [N]
    (0 if both vanish)."""
    m = w.shape[0]
    s = _norm(v)
    if s >= APPROACH_SPEED_MIN:
        for i in range(m):
            w[i] = -v[i] / s
        return
    s = _norm(f)
    for i in range(m):
        w[i] = f[i] / s if s > 0.0 else 0.0


@njit(cache=True, nogil=True)
def retreat_length(x, xq, w, clearance, cap):
    """Arc length [m] of a retreat from ``x`` [m] along the unit ``w`` [-]: back to the quiet
    point ``xq`` [m] and ``clearance`` [m] further, at most ``cap`` [m]."""
    s = 0.0
    for i in range(x.shape[0]):
        s += (xq[i] - x[i]) * w[i]
    return min(cap, clearance + max(0.0, s))
