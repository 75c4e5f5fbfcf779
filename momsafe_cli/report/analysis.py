"""Numbers the report derives from the recorded signals (observer validation, fit comparison).

Observer validation per run (:func:`observer_metrics`):

* whole-run RMS / peak of |L̂_ext − L_ext| come from the run summary (accumulated at every
  control step, so they include the phantom momentum of the singular start);
* contact-phase RMS / peak of |L̂_ext − L_ext| (t ≥ first contact) from the recorded signals;
* the eq. 16 prediction L̂ = K1 (s² + K2 s + K1)⁻¹ L_ext applied per axis to the recorded true
  L_ext.  It is computed with the exact first-order-hold discretisation of eq. 16 (the same
  solution ``scipy.signal.lsim`` gives for a piecewise-linear input, to 1e-10 N*s, 500× faster)
  and compared with L̂ over the contact phase: RMS and peak of |L̂ − eq. 16|;
* the observer lag, measured: the shift τ ∈ [0, 0.5] s that minimises the RMS of
  L̂_c,x(t) − L_c,x(t − τ) over the contact phase (a least-squares cross-correlation on the
  contact normal x), to the record spacing; and predicted: the low-frequency group delay of
  eq. 16, K2/K1 (= 0.1 s for the paper's gains), which is also the ramp lag of eq. 17.
"""

from __future__ import annotations

import math

import numpy as np

#: Longest lag searched [s].
MAX_LAG_S = 0.5


def _finite(v):
    return None if v is None or not math.isfinite(float(v)) else float(v)


def eq16_prediction(t, l_ext, k1, k2) -> np.ndarray:
    """Eq. 16, L̂ = K1 (s² + K2 s + K1)⁻¹ L_ext, per axis, from zero initial state.

    Parameters
    ----------
    t : array_like, shape (n,)
        Uniform sample times [s].
    l_ext : array_like, shape (n, 2)
        True external momentum [N*s].
    k1, k2 : (float, float)
        Observer gains per axis [1/s^2], [1/s].

    Returns
    -------
    numpy.ndarray, shape (n, 2)
        Predicted estimate [N*s] (first-order hold: exact for a piecewise-linear input).
    """
    from scipy import signal

    t = np.asarray(t, float)
    u = np.asarray(l_ext, float)
    out = np.zeros_like(u)
    if t.size < 2:
        return out
    dt = float(t[1] - t[0])
    for i in range(u.shape[1]):
        num, den, _ = signal.cont2discrete(([k1[i]], [1.0, k2[i], k1[i]]), dt, method="foh")
        out[:, i] = signal.lfilter(np.ravel(num), den, u[:, i])
    return out


def least_squares_lag(t, estimate, truth, max_lag_s: float = MAX_LAG_S):
    """Shift τ ≥ 0 [s] minimising RMS(estimate(t) − truth(t − τ)); None if undefined."""
    n = len(t)
    if n < 4:
        return None
    dt = float(t[1] - t[0])
    kmax = min(round(max_lag_s / dt), n // 2)
    if kmax < 1 or float(np.ptp(truth)) == 0.0:
        return None
    a = np.asarray(estimate, float)
    b = np.asarray(truth, float)
    ks = np.arange(kmax + 1)
    # mean over i of (a[k+i] - b[i])^2 for every k, from cumulative sums and one correlation
    ca = np.concatenate([[0.0], np.cumsum((a * a)[::-1])])[::-1]     # ca[k] = sum a[k:]^2
    cb = np.concatenate([[0.0], np.cumsum(b * b)])                   # cb[m] = sum b[:m]^2
    from scipy.signal import correlate

    cross = correlate(a, b, mode="full", method="fft")[n - 1:n + kmax]  # sum a[k+i] b[i]
    cost = (ca[ks] + cb[n - ks] - 2.0 * cross) / (n - ks)
    best_k = int(np.argmin(cost))
    return round(best_k * dt, 9)


def observer_metrics(run) -> dict:
    """Observer-validation figures of one :class:`~momsafe_cli.report.collect.CaseRun`."""
    t = np.asarray(run.t, float)
    l_ext = np.asarray(run.signals["L_ext"], float)
    l_hat = np.asarray(run.signals["L_hat"], float)
    gains = run.config.get("gains", {})
    k1 = gains.get("k1", [400.0, 400.0])
    k2 = gains.get("k2", [40.0, 40.0])
    eq16 = eq16_prediction(t, l_ext, k1, k2)
    t_c = run.diagnostics.get("first_contact_s")
    out = {
        "rms_error_Ns": _finite(run.summary.get("observer_rms_error_Ns")),
        "peak_error_Ns": _finite(run.diagnostics.get("observer_peak_error_Ns")),
        "contact_rms_error_Ns": None, "contact_peak_error_Ns": None,
        "contact_eq16_rms_Ns": None, "contact_eq16_peak_Ns": None,
        "lag_measured_s": None, "lag_eq16_s": float(k2[0]) / float(k1[0]),
    }
    if t_c is not None:
        m = t >= t_c
        if np.count_nonzero(m) >= 2:
            e = np.linalg.norm(l_hat[m] - l_ext[m], axis=1)
            out["contact_rms_error_Ns"] = float(np.sqrt(np.mean(e * e)))
            out["contact_peak_error_Ns"] = float(e.max())
            q = np.linalg.norm(l_hat[m] - eq16[m], axis=1)
            out["contact_eq16_rms_Ns"] = float(np.sqrt(np.mean(q * q)))
            out["contact_eq16_peak_Ns"] = float(q.max())
            out["lag_measured_s"] = least_squares_lag(t[m], -l_hat[m, 0], -l_ext[m, 0])
    return out, eq16


def decimate(t, *ys, max_points: int = 4000):
    """Every k-th sample so that at most ``max_points`` remain (plots stay light)."""
    n = len(t)
    k = max(1, math.ceil(n / max_points))
    return (t[::k],) + tuple(y[::k] for y in ys)


def fit_model_force(trial, params, model: str = "ode", protocol=None,
                    exponents=(2.0, 3.0, 3.0)):
    """(t [s], measured force [N], model force [N]) over a trial's fit window, exactly as the
    fit evaluated it (same window, same contact-instant alignment, same model)."""
    from momsafe_cli.tissue.fit import _model_force, _series

    s = _series(trial, model, protocol or {})
    return s.t, s.force, _model_force(s, params.as_array(), model, protocol or {},
                                      tuple(exponents))
