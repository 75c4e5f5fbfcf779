"""Numbers the report derives from the recorded signals (observer validation, fit comparison).

Observer validation per run (:func:`observer_metrics`):

* whole-run RMS / peak of |L̂_ext − L_ext| come from the run summary (accumulated at every
  control step, so they include the phantom momentum of the singular start);
* contact-phase RMS / peak of |L̂_ext − L_ext| (t ≥ first contact) from the recorded signals;
* the eq. 16 prediction L̂ = K1 (s² + K2 s + K1)⁻¹ L_ext applied per axis to the recorded true
  L_ext.  It is computed with the exact first-order-hold discretisation of eq. 16 (the same
  solution ``scipy.signal.lsim`` gives for a piecewise-linear input, to 1e-10 N*s, 500× faster;
  the coefficients and the recursion are those of ``scipy.signal`` without importing it)
  and compared with L̂ over the contact phase: RMS and peak of |L̂ − eq. 16|;
* the observer lag, measured: the shift τ ∈ [0, 0.5] s that minimises the RMS of
  L̂_c,x(t) − L_c,x(t − τ) over the contact phase (a least-squares cross-correlation on the
  contact normal x), to the record spacing; and predicted: the low-frequency group delay of
  eq. 16, K2/K1 (= 0.1 s for the paper's gains), which is also the ramp lag of eq. 17.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from momsafe_cli.jsonsafe import finite_or_none

#: Longest lag searched [s].
MAX_LAG_S = 0.5


@functools.lru_cache(maxsize=16)    # one gain pair and record step per study: compute it once
def eq16_coefficients(k1: float, k2: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete transfer function (b, a) of eq. 16, K1 / (s² + K2 s + K1), first-order hold.

    The arithmetic of ``scipy.signal.cont2discrete((num, den), dt, method="foh")`` (controller
    canonical form, the FOH block-matrix exponential, back to a transfer function by
    characteristic polynomials), step for step, so the coefficients are identical to the bit
    (tested) without importing scipy.signal, which alone takes 0.7 s.

    Parameters
    ----------
    k1 : float
        Observer integral gain of one axis [1/s^2].
    k2 : float
        Observer proportional gain of that axis [1/s].
    dt : float
        Sample spacing [s].

    Returns
    -------
    b, a : numpy.ndarray, shape (3,)
        Numerator and denominator in powers of z⁻¹ (``a[0] == 1``), read-only.
    """
    from scipy.linalg import block_diag, expm

    den = np.array([1.0, float(k2), float(k1)])
    num = np.array([[0.0, 0.0, float(k1)]])               # K1 padded to the order of den
    a = np.r_[-np.array([den[1:]]), np.eye(1, 2)]          # controller canonical form
    b = np.eye(2, 1)
    c = num[:, 1:] - np.outer(num[:, 0], den[1:])
    d = np.atleast_2d(num[:, 0]).reshape((1, 1))
    em = np.block([[block_diag(np.block([a, b]) * dt, np.eye(1))], [np.zeros((1, 4))]])
    ms = expm(em)
    ad, ms12, ms13 = ms[:2, 0:2], ms[:2, 2:3], ms[:2, 3:]
    bd = ms12 - ms13 + ad @ ms13
    dd = d + c @ ms13
    a_z = np.poly(ad)
    b_z = np.poly(ad - np.dot(bd, np.atleast_2d(c[0, :]))) + (dd[0] - 1) * a_z
    b_z.setflags(write=False)
    a_z.setflags(write=False)
    return b_z, a_z


def _lfilter2_py(b, a, x):
    # Direct form II transposed, the recursion (and operation order) of scipy.signal.lfilter.
    y = np.empty_like(x)
    z0 = 0.0
    z1 = 0.0
    b0, b1, b2 = b[0] / a[0], b[1] / a[0], b[2] / a[0]
    a1, a2 = a[1] / a[0], a[2] / a[0]
    for k in range(x.shape[0]):
        xn = x[k]
        yn = z0 + b0 * xn
        z0 = z1 + xn * b1 - yn * a1
        z1 = xn * b2 - yn * a2
        y[k] = yn
    return y


@functools.cache
def _lfilter2():
    """The compiled filter (numba is imported on first use: the page workers, which only
    decimate, never need it)."""
    from numba import njit

    return njit(cache=True)(_lfilter2_py)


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
    t = np.asarray(t, float)
    u = np.asarray(l_ext, float)
    out = np.zeros_like(u)
    if t.size < 2:
        return out
    dt = float(t[1] - t[0])
    for i in range(u.shape[1]):
        b, a = eq16_coefficients(float(k1[i]), float(k2[i]), dt)
        out[:, i] = _lfilter2()(np.ravel(b), a, np.ascontiguousarray(u[:, i]))
    return out


def least_squares_lag(t, estimate, truth, max_lag_s: float = MAX_LAG_S):
    """Shift τ ≥ 0 [s] minimising RMS(estimate(t) − truth(t − τ)); None if undefined.

    Parameters
    ----------
    t : array_like, shape (n,)
        Uniform sample times [s].
    estimate, truth : array_like, shape (n,)
        The two signals [any unit, the same].
    max_lag_s : float
        Longest shift searched [s].
    """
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
    # mean over i of (a[k+i] - b[i])^2 for every k, from cumulative sums and one FFT correlation
    ca = np.concatenate([[0.0], np.cumsum((a * a)[::-1])])[::-1]     # ca[k] = sum a[k:]^2
    cb = np.concatenate([[0.0], np.cumsum(b * b)])                   # cb[m] = sum b[:m]^2
    m = 1 << (2 * n - 1).bit_length()                                # no circular wrap
    cross = np.fft.irfft(np.fft.rfft(a, m) * np.conj(np.fft.rfft(b, m)), m)[:kmax + 1]
    cost = (ca[ks] + cb[n - ks] - 2.0 * cross) / (n - ks)
    best_k = int(np.argmin(cost))
    return round(best_k * dt, 9)


def observer_metrics(run) -> tuple[dict, np.ndarray]:
    """Observer-validation figures of one :class:`~momsafe_cli.report.collect.CaseRun`, and
    the eq. 16 prediction [N*s] they compare with."""
    t = np.asarray(run.t, float)
    l_ext = np.asarray(run.signals["L_ext"], float)
    l_hat = np.asarray(run.signals["L_hat"], float)
    gains = run.config.get("gains", {})
    k1 = gains.get("k1", [400.0, 400.0])
    k2 = gains.get("k2", [40.0, 40.0])
    eq16 = eq16_prediction(t, l_ext, k1, k2)
    t_c = run.diagnostics.get("first_contact_s")
    out = {
        "rms_error_Ns": finite_or_none(run.summary.get("observer_rms_error_Ns")),
        "peak_error_Ns": finite_or_none(run.diagnostics.get("observer_peak_error_Ns")),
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


def decimate(t, *ys, max_points: int = 2000):
    """Thin samples to the plotted resolution while keeping every extreme: the samples are cut
    into equal bins and each bin keeps its first sample and, for every signal, the samples of
    its minimum and maximum (an envelope, so a 1-sample spike or the noise band survives).

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times [s] (or any abscissa).
    *ys : array_like, shape (n,)
        Signals sharing ``t`` [any unit].
    max_points : int
        Most samples kept (about two per pixel column of a 7-inch axis at 150 dpi).

    Returns
    -------
    tuple of numpy.ndarray
        ``t`` and each signal at the kept samples (shared, in time order).
    """
    t = np.asarray(t)
    n = len(t)
    if n <= max_points or not ys:
        return (t,) + tuple(np.asarray(y) for y in ys)
    bins = max(1, max_points // (1 + 2 * len(ys)))
    width = math.ceil(n / bins)
    starts = np.arange(0, n, width)
    keep = [starts, np.array([n - 1])]
    pad = width * len(starts) - n
    for y in ys:
        block = np.pad(np.asarray(y, float), (0, pad), mode="edge").reshape(len(starts), width)
        nan = np.isnan(block)         # ignored (a bin of NaN only keeps its first sample)
        keep.append(np.minimum(starts + np.argmin(np.where(nan, np.inf, block), axis=1), n - 1))
        keep.append(np.minimum(starts + np.argmax(np.where(nan, -np.inf, block), axis=1), n - 1))
    idx = np.unique(np.concatenate(keep))
    return (t[idx],) + tuple(np.asarray(y)[idx] for y in ys)


def fit_model_force(trial, params, model: str = "ode", protocol=None,
                    exponents=(2.0, 3.0, 3.0)):
    """(t [s], measured force [N], model force [N]) over a trial's fit window, exactly as the
    fit evaluated it (same window, same contact-instant alignment, same model)."""
    from momsafe_cli.tissue.fit import _model_force, _series

    s = _series(trial, model, protocol or {})
    return s.t, s.force, _model_force(s, params.as_array(), model, protocol or {},
                                      tuple(exponents))


def peak_estimated_force(run) -> float | None:
    """Largest estimated contact force |F̂| = |M̄ K1 x̃| [N] once the safe stop is armed
    (``scenario.safe_stop_armed_from_s``, docs/model.md §4): what the safe stop compares with its
    threshold, at the record spacing.  None without the ``F_hat`` signal or samples."""
    f_hat = run.signals.get("F_hat")
    if f_hat is None:
        return None
    t = np.asarray(run.t, float)
    armed = float(run.config.get("scenario", {}).get("safe_stop_armed_from_s", 0.0) or 0.0)
    m = t >= armed
    if not np.any(m):
        return None
    f = np.asarray(f_hat, float)[m]
    return float(np.max(np.hypot(f[:, 0], f[:, 1])))
