"""Identification of the 5-element tissue model from compression trials (docs/model.md §1).

One **global fit** per subject: all its trials share one parameter set (γ1, γ2, γ3, c2, c3), the
residual vector is the concatenation of every trial's force residual over its fit window
(contact through the end of the hold; the retraction is excluded, docs/model.md §1.2).  Plus one
fit per trial to show the trial-to-trial spread.

Bounded least squares (``scipy.optimize.least_squares``, trust-region reflective) on the
log-parameters, which scales the problem (the parameters span five orders of magnitude) and
keeps them positive.  Uncertainty:

* ``jacobian-ess`` (default): cov(log p) = s² (JᵀJ)⁻¹ with s² = SSR / (n − 5), inflated by the
  residuals' integrated autocorrelation time τ_int = 1 + 2 Σ ρ_k (n_eff = n / τ_int).  Plain
  Jacobian intervals are optimistic for autocorrelated force traces (they assume n independent
  samples); the uncorrected ones are kept as ``ci95_jacobian_iid``.
* ``bootstrap`` (``n_bootstrap > 0``): moving-block resampling of the residuals of each trial
  (blocks longer than the autocorrelation, plus a random bias error) or resampling whole
  trials, refitted; normal interval in log-parameter with the bootstrap standard error
  (percentile interval reported alongside).

95 % intervals are symmetric in log-parameter (positive, multiplicative).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from momsafe_cli.errors import ConfigError, FitError, InputError
from momsafe_cli.jsonsafe import json_ready
from momsafe_cli.rawdata import HOLD_DROP_FRACTION, find_hold
from momsafe_cli.tissue.model import (
    DEFAULT_EXPONENTS,
    PARAM_NAMES,
    PARAM_UNITS,
    TABLE_I,
    TissueParams,
    closed_form_force,
    rate_form_force,
)

#: Model names accepted by :func:`fit_subject` and in fit.json.
MODELS = ("ode", "closed-form")
FIT_FORMAT = "momsafe-tissue-fit"
FIT_FORMAT_VERSION = 1
#: Search bounds: this factor below and above Table I for every parameter.
BOUND_FACTOR = 1e3
#: Two-sided 95 % normal quantile.
Z95 = 1.959963984540054
#: Relative half-width of a 95 % CI above which a parameter is flagged poorly identified.
WIDE_CI = 0.5
#: A log-parameter this close to a bound counts as "at the bound".
AT_BOUND_LOG = 1e-3
#: Human soft tissue lies within this factor of Table I (below or above) in every parameter; a
#: fit beyond it, though inside the search range, is a unit or a column mistake (a force in kN
#: read as N scales every parameter by about 1000) and is refused whichever model fitted it.
PLAUSIBLE_FACTOR = 100.0
#: Fewest residual samples per parameter a fit accepts (with fewer, s² and the CIs mean nothing).
MIN_RESIDUALS_PER_PARAM = 10
#: Smallest singular value of the log-parameter Jacobian, relative to its largest, for the
#: parameters to count as separately identifiable.
JACOBIAN_RTOL = 1e-9

CI_NOTE_JACOBIAN = (
    "95 % CI from the Jacobian, cov = s^2 (J^T J)^-1 in log-parameters, inflated by the residual "
    "integrated autocorrelation time (effective sample size n/tau_int), plus the propagated "
    "uncertainty of each trial's removed sensor bias. Plain Jacobian CIs "
    "(ci95_jacobian_iid) assume independent samples and are optimistic for autocorrelated force "
    "traces; use --bootstrap N for resampling intervals.")
CI_NOTE_BOOTSTRAP = (
    "95 % CI: exp(log estimate +/- 1.96 SE) with the SE of {n} refits on {method} resamples "
    "(percentile interval in bootstrap.ci95_percentile). Jacobian CIs (ESS-corrected: "
    "ci95_jacobian; iid: ci95_jacobian_iid) are kept for comparison; the iid ones are optimistic "
    "for autocorrelated force traces.")


@dataclass
class _Series:
    """One trial's fit window."""

    name: str
    t: np.ndarray
    delta: np.ndarray
    force: np.ndarray
    tau: np.ndarray | None = None  # time since contact (closed form) [s]
    xmax: float = 0.0
    keep: np.ndarray | None = None  # residual samples kept after decimation
    velocity: float = 0.0  # protocol ramp velocity (closed form) [mm/s]


def _series(trial, model: str, protocol: dict, decimate: int = 1) -> _Series:
    # a trial recorded with its own protocol ([trials.<name>] in subject.toml) uses it
    protocol = getattr(trial, "protocol", None) or protocol
    w = trial.fit_window
    t = np.asarray(trial.t[w], float)
    d = np.asarray(trial.delta[w], float)
    f = np.asarray(trial.force[w], float)
    if t.size < 10:
        raise InputError(f"trial {trial.name}: only {t.size} samples in contact", path=trial.source)
    # Contact instant by linear interpolation of the first crossing of δ = 0: the window's
    # first sample (the last one before contact) is moved onto it, so the first integration
    # interval starts at contact instead of smearing the ramp over a pre-contact interval.
    d0, d1 = d[0], d[1]
    tc = t[0] + (0.0 - d0) / (d1 - d0) * (t[1] - t[0]) if d1 > d0 and d0 <= 0 else t[0]
    if tc < t[1]:
        t = t.copy()
        d = d.copy()
        t[0], d[0] = tc, 0.0
    s = _Series(trial.name, t, d, f, xmax=float(d.max()),
                velocity=float(protocol.get("velocity_mm_s", math.nan)))
    if model == "closed-form":
        s.tau = t - tc
    if decimate > 1:
        # keep the full-rate integration of the ODE; decimate only the residual samples
        s.keep = np.arange(0, t.size, decimate)
    return s


def _model_force(s: _Series, p: np.ndarray, model: str, protocol: dict | None = None,
                 exponents=DEFAULT_EXPONENTS) -> np.ndarray:
    # ``protocol`` is kept for callers (the report): the series carries its trial's velocity
    if model == "ode":
        return rate_form_force(s.t, s.delta, p, exponents)
    return closed_form_force(s.tau, p, s.velocity, s.xmax, exponents)


def _autocorr(r: np.ndarray, max_lag: int) -> np.ndarray:
    """Sample autocorrelation ρ_0..ρ_max_lag of one residual series [-]."""
    r = r - r.mean()
    n = r.size
    max_lag = min(max_lag, n - 1)
    nfft = 1 << math.ceil(math.log2(2 * n))
    spec = np.fft.rfft(r, nfft)
    acov = np.fft.irfft(spec * np.conj(spec), nfft)[: max_lag + 1]
    if acov[0] <= 0:
        return np.zeros(max_lag + 1)
    return acov / acov[0]


def residual_autocorrelation(residuals, max_lag: int = 500):
    """Pooled residual autocorrelation of several trials.

    Parameters
    ----------
    residuals : sequence of numpy.ndarray
        One residual series per trial [N].
    max_lag : int
        Largest lag considered [samples].

    Returns
    -------
    rho1 : float
        Lag-1 autocorrelation [-].
    tau_int : float
        Integrated autocorrelation time 1 + 2 Σ_k ρ_k, summed until ρ_k first drops below
        0.02 (initial-positive-sequence rule) [samples], >= 1.
    """
    lens = np.array([r.size for r in residuals], float)
    rhos = [_autocorr(np.asarray(r, float), max_lag) for r in residuals]
    m = min(x.size for x in rhos)
    rho = np.average(np.vstack([x[:m] for x in rhos]), axis=0, weights=lens)
    rho1 = float(rho[1]) if m > 1 else 0.0
    tau = 1.0
    for k in range(1, m):
        if rho[k] < 0.02:
            break
        tau += 2.0 * rho[k]
    return rho1, max(tau, 1.0)


@dataclass
class FitResult:
    """Result of a tissue fit; :meth:`to_dict` is the fit.json / ``--json`` schema."""

    subject: str
    model: str
    params: TissueParams
    ci95: dict
    rmse_N: float
    r2: float
    n_trials: int
    warnings: list = field(default_factory=list)
    truth: dict | None = None
    extras: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The fit.json document (the issue's schema first, then documented extras)."""
        doc = {
            "subject": self.subject,
            "model": self.model,
            "params": {n: {"value": float(getattr(self.params, n)), "unit": PARAM_UNITS[n],
                           "ci95": [float(self.ci95[n][0]), float(self.ci95[n][1])]}
                       for n in PARAM_NAMES},
            "rmse_N": float(self.rmse_N),
            "r2": float(self.r2),
            "n_trials": int(self.n_trials),
            "warnings": list(self.warnings),
            "truth": None if self.truth is None else {n: float(self.truth[n]) for n in PARAM_NAMES},
        }
        doc.update(self.extras)
        return doc

    def to_json(self) -> str:
        """fit.json text (strict JSON: a non-finite number is written as null)."""
        return json.dumps(json_ready(self.to_dict()), indent=2, allow_nan=False) + "\n"


def _ci_from_log(x: np.ndarray, se: np.ndarray) -> dict:
    """95 % intervals exp(x ± 1.96 se); an end beyond the float range is 0 or inf (a
    parameter the data do not identify, see :func:`_identification_problem`)."""
    return {n: (_exp(x[i] - Z95 * se[i]), _exp(x[i] + Z95 * se[i]))
            for i, n in enumerate(PARAM_NAMES)}


def _exp(v: float) -> float:
    try:
        return math.exp(v)
    except OverflowError:
        return math.inf


def _log_bounds():
    p0 = np.log(TABLE_I.as_array())
    return p0 - math.log(BOUND_FACTOR), p0 + math.log(BOUND_FACTOR)


def _initial_guess(series) -> np.ndarray:
    """Table I rescaled so that the spring matches the end-of-hold force [log units]."""
    ratios = []
    for s in series:
        tail = slice(max(0, s.t.size - max(5, s.t.size // 50)), s.t.size)
        d = s.delta[tail]
        f = s.force[tail]
        ok = d > 0
        if ok.any():
            ratios.append(np.mean(f[ok]) / np.mean(d[ok] ** 3))
    g1 = np.median(ratios) * 0.97 if ratios else TABLE_I.gamma1
    scale = g1 / TABLE_I.gamma1 if g1 > 0 and math.isfinite(g1) else 1.0
    lo, hi = _log_bounds()
    x0 = np.log(TABLE_I.as_array() * np.array([scale, scale, scale, scale, scale]))
    return np.clip(x0, lo + 1e-6, hi - 1e-6)


def _least_squares(series, model, x0, max_nfev, exponents):
    # Imported here, the one place that fits: scipy.optimize takes about 0.5 s to import, and
    # everything that only reads a fit (the report, simulate, planning a run) imports this module.
    from scipy.optimize import least_squares

    lo, hi = _log_bounds()
    forces = [s.force if s.keep is None else s.force[s.keep] for s in series]

    def fun(x):
        p = np.exp(x)
        parts = []
        for s, f in zip(series, forces):
            m = _model_force(s, p, model, exponents=exponents)
            if s.keep is not None:
                m = m[s.keep]
            parts.append(m - f)
        return np.concatenate(parts)

    try:
        res = least_squares(fun, x0, bounds=(lo, hi), method="trf", x_scale=1.0,
                            max_nfev=max_nfev, xtol=1e-10, ftol=1e-10, gtol=1e-10)
    except (ValueError, FloatingPointError) as exc:
        raise FitError(f"optimiser failed: {exc}") from None
    if not res.success or res.status <= 0 or not np.all(np.isfinite(res.fun)):
        raise FitError(f"fit did not converge after {res.nfev} evaluations: {res.message}")
    return res, forces


def _split(vec, forces):
    out, i = [], 0
    for f in forces:
        out.append(vec[i:i + f.size])
        i += f.size
    return out


def fit_trials(trials, protocol: dict, model: str = "ode", *, max_nfev: int | None = None,
               exponents=DEFAULT_EXPONENTS, decimate: int = 1, x0=None):
    """Global least-squares fit of one parameter set to several trials.

    Parameters
    ----------
    trials : sequence of Trial
        Validated trials (t [s], delta [mm], bias-free force [N], fit window).
    protocol : dict
        ``velocity_mm_s`` [mm/s] (used by the closed form); a trial's own ``protocol`` (set by
        ``[trials.<name>]`` in subject.toml) takes precedence.
    model : {"ode", "closed-form"}
        Rate form (any compression history) or the paper's closed form (ideal ramp-hold).
    max_nfev : int, optional
        Cap on model evaluations; hitting it raises FitError.
    exponents : tuple of float
        Stiffness exponents (n1, n2, n3) [-].
    decimate : int
        Use every ``decimate``-th sample in the residual (the model is still integrated at the
        full rate) [-].
    x0 : array_like, optional
        Starting log-parameters.

    Returns
    -------
    dict
        ``x`` (log-params), ``params`` (TissueParams), ``residuals`` (list per trial [N]),
        ``forces`` (list per trial [N]), ``jac`` (n × 5), ``nfev``, ``message``.

    Raises
    ------
    FitError
        The optimiser did not converge (its message is included).
    InputError
        Unknown model, no trials, or so few residual samples left after ``decimate`` that the
        fit is not determined (fewer than :data:`MIN_RESIDUALS_PER_PARAM` per parameter).
    """
    if model not in MODELS:
        raise InputError(f"unknown model {model!r} (known: {', '.join(MODELS)})")
    if not trials:
        raise InputError("no trials to fit")
    series = [_series(tr, model, protocol, decimate) for tr in trials]
    n_res = sum(s.t.size if s.keep is None else s.keep.size for s in series)
    need = MIN_RESIDUALS_PER_PARAM * len(PARAM_NAMES)
    if n_res < need:
        raise InputError(f"only {n_res} residual samples to fit {len(PARAM_NAMES)} parameters "
                         f"(need {need})" + (f"; use a smaller --decimate than {decimate}"
                                             if decimate > 1 else ""))
    if x0 is None:
        x0 = _initial_guess(series)
    res, forces = _least_squares(series, model, np.asarray(x0, float), max_nfev, exponents)
    return {"x": res.x, "params": TissueParams.from_array(np.exp(res.x)),
            "residuals": _split(res.fun, forces), "forces": forces, "jac": res.jac,
            "nfev": int(res.nfev), "message": str(res.message), "series": series,
            "active_mask": res.active_mask}


def _stats(residuals, forces):
    r = np.concatenate(residuals)
    f = np.concatenate(forces)
    ssr = float(r @ r)
    sst = float(((f - f.mean()) ** 2).sum())
    return math.sqrt(ssr / r.size), 1.0 - ssr / sst if sst > 0 else float("nan"), ssr, r.size


def _jacobian_se(jac, ssr, n, tau_int, bias_var=None, sizes=None):
    """Standard errors of the log-parameters.

    Returns ``se_iid`` (plain Jacobian), ``se`` (ESS-inflated, plus the propagated uncertainty
    of each trial's removed sensor bias when ``bias_var`` is given) and the correlation matrix.
    A bias error b_k in trial k shifts its force data by b_k; to first order the estimate moves
    by g_k b_k with g_k = (JᵀJ)⁻¹ J_kᵀ 1, so cov += Σ_k var(b_k) g_k g_kᵀ.
    """
    p = jac.shape[1]
    s2 = ssr / max(n - p, 1)
    jtj = jac.T @ jac
    try:
        inv = np.linalg.inv(jtj)
    except np.linalg.LinAlgError:
        inv = np.linalg.pinv(jtj)
    var_iid = np.clip(np.diag(inv * s2), 0.0, None)
    cov = inv * s2 * tau_int
    if bias_var is not None and sizes is not None:
        i = 0
        for vb, m in zip(bias_var, sizes):
            g = inv @ jac[i:i + m].sum(axis=0)
            cov = cov + vb * np.outer(g, g)
            i += m
    var = np.clip(np.diag(cov), 0.0, None)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.sqrt(np.outer(var, var))
    return np.sqrt(var_iid), np.sqrt(var), np.nan_to_num(corr)


def _bias_variance(trials, tau_int):
    """Variance of each trial's bias estimate: noise² τ_int / n_pre-contact [N²]."""
    out = []
    for tr in trials:
        noise = tr.noise_N if math.isfinite(tr.noise_N) else 0.0
        out.append(noise ** 2 * tau_int / max(tr.fit_start + 1, 1))
    return out


def _bootstrap(fit, trials, protocol, model, n_boot, method, seed, exponents, decimate, tau_int):
    rng = np.random.default_rng(seed)
    series = fit["series"]
    fitted = [f + r for f, r in zip(fit["forces"], fit["residuals"])]
    block = int(max(20, math.ceil(5 * tau_int)))
    bias_var = _bias_variance(trials, tau_int)
    xs, failed = [], 0
    for _ in range(n_boot):
        if method == "trials":
            idx = rng.integers(0, len(trials), len(trials))
            boot_trials = [trials[i] for i in idx]
            try:
                b = fit_trials(boot_trials, protocol, model, exponents=exponents,
                               decimate=decimate, x0=fit["x"], max_nfev=200)
                xs.append(b["x"])
            except FitError:
                failed += 1
            continue
        new_series = []
        for s, fh, r, vb in zip(series, fitted, fit["residuals"], bias_var):
            n = r.size
            nb = math.ceil(n / block)
            starts = rng.integers(0, n, nb)
            idx = (starts[:, None] + np.arange(block)[None, :]).ravel()[:n] % n
            # plus a random error of the removed sensor bias, as in the Jacobian covariance
            # residual r = model - data, so a resampled data set is fitted - r*
            data = fh - r[idx] + rng.normal(0.0, math.sqrt(vb))
            ns = dataclasses.replace(s, force=data)
            if s.keep is not None:
                # forces are compared at kept samples only; rebuild a full-length array
                full = np.zeros_like(s.t)
                full[s.keep] = data
                ns.force = full
            new_series.append(ns)
        try:
            res, _ = _least_squares(new_series, model, fit["x"], 200, exponents)
            xs.append(res.x)
        except FitError:
            failed += 1
    if len(xs) < max(2, n_boot // 2):
        raise FitError(f"bootstrap failed: only {len(xs)} of {n_boot} refits converged")
    xs = np.array(xs)
    lo = np.percentile(xs, 2.5, axis=0)
    hi = np.percentile(xs, 97.5, axis=0)
    se = np.std(xs, axis=0, ddof=1)
    # Normal interval in log-parameter with the bootstrap standard error: far less noisy than
    # raw percentiles for the modest N a user runs; the percentiles are reported alongside.
    ci = _ci_from_log(fit["x"], se)
    return ci, {"n": int(n_boot), "n_failed": int(failed),
                "method": ("moving-block residual + bias error" if method == "blocks"
                           else "trial resampling"),
                "block_samples": block if method == "blocks" else None, "seed": int(seed),
                "interval": "exp(log estimate +/- 1.96 bootstrap SE of log parameter)",
                "se_log": {n: float(se[i]) for i, n in enumerate(PARAM_NAMES)},
                "ci95_percentile": {n: [math.exp(lo[i]), math.exp(hi[i])]
                                    for i, n in enumerate(PARAM_NAMES)}}


def ci_extent(value: float, lo: float, hi: float) -> float:
    """Largest relative distance of a 95 % CI end from the estimate [-].

    max(hi / value − 1, 1 − lo / value): above :data:`WIDE_CI` the parameter is flagged poorly
    identified (here and in the report's verdict).
    """
    return max(hi / value - 1.0, 1.0 - lo / value)


def _identification_problem(x, se, jac, r2: float) -> str | None:
    """Why a fit does not identify the parameters, or None.

    Parameters
    ----------
    x : numpy.ndarray
        Fitted log-parameters [log of PARAM_UNITS].
    se : numpy.ndarray
        Their standard errors (Jacobian or bootstrap) [-].
    jac : numpy.ndarray
        Residual Jacobian in log-parameters at the optimum [N].
    r2 : float
        Coefficient of determination of the fit [-].

    Returns
    -------
    str or None
        The reason: no force variation, a model worse than the mean (R² < 0), a parameter at a
        search bound, a rank-deficient Jacobian, or a 95 % CI wider than the search range.
    """
    if not math.isfinite(r2):
        return ("the force does not vary over the fit windows (no load measured? check "
                "[columns] force)")
    if r2 < 0:
        return (f"the model fits worse than a constant force (R^2 = {r2:.3g}): check the "
                "force sign and the units (momsafe ingest --check)")
    lo, hi = _log_bounds()
    at = [_at_bound(n, x[i] - lo[i] < AT_BOUND_LOG, lo[i], hi[i])
          for i, n in enumerate(PARAM_NAMES)
          if x[i] - lo[i] < AT_BOUND_LOG or hi[i] - x[i] < AT_BOUND_LOG]
    if at:
        return (f"{', '.join(at)}: check the units and the force sign, and that the hold is long "
                "enough")
    implausible = _implausible(x)
    if implausible:
        return implausible
    sv = np.linalg.svd(np.asarray(jac, float), compute_uv=False)
    if not np.all(np.isfinite(sv)) or sv[-1] <= JACOBIAN_RTOL * sv[0]:
        return "the parameters are not separately identifiable (rank-deficient Jacobian)"
    span = math.log(BOUND_FACTOR)
    wide = [n for i, n in enumerate(PARAM_NAMES)
            if not math.isfinite(se[i]) or Z95 * se[i] > span]
    if wide:
        return (f"the 95 % CI of {', '.join(wide)} is wider than the whole search range "
                f"(x/÷ {BOUND_FACTOR:g}): the trials do not constrain them (too short a hold, "
                "too coarse a --decimate?)")
    return None


def _at_bound(name: str, lower: bool, lo: float, hi: float) -> str:
    """"gamma3 at the search bound (upper: 0.0123 N/mm^4 = Table I x 1000)"."""
    value = math.exp(lo if lower else hi)
    return (f"{name} at the search bound ({'lower' if lower else 'upper'}: {value:.4g} "
            f"{PARAM_UNITS[name]} = Table I {'÷' if lower else 'x'} {BOUND_FACTOR:g})")


def _implausible(x) -> str | None:
    """Why fitted log-parameters ``x`` are no human soft tissue (beyond PLAUSIBLE_FACTOR of
    Table I), or None; the one plausibility check of every model's fit."""
    ratio = np.exp(np.asarray(x, float)) / TABLE_I.as_array()
    off = [i for i, r in enumerate(ratio) if not 1.0 / PLAUSIBLE_FACTOR <= r <= PLAUSIBLE_FACTOR]
    if not off:
        return None
    listed = ", ".join(f"{PARAM_NAMES[i]} = {ratio[i]:.3g} x Table I" for i in off)
    scale = float(np.exp(np.mean(np.log(ratio))))
    hint = ""
    if 300.0 <= scale <= 3000.0:
        hint = ("; every parameter is scaled alike, as by a force 1000 times too large: is the "
                "force in kN read as N? (set [columns] force_unit)")
    elif 1.0 / 3000.0 <= scale <= 1.0 / 300.0:
        hint = ("; every parameter is scaled alike, as by a force 1000 times too small: is the "
                "force in mN read as N, or in N read as kN? (set [columns] force_unit)")
    return (f"{listed}: beyond the plausible range of human soft tissue (Table I x/÷ "
            f"{PLAUSIBLE_FACTOR:g}){hint}")


def fit_windows_text(series) -> str:
    """The fit windows of a fit's trials, for its messages: name, start–end [s], length, hold."""
    parts = []
    for s in series:
        hold = find_hold(s.t, s.delta)
        held = f", hold {hold.duration_s:.4g} s" if hold.has_hold else ", no hold"
        parts.append(f"{s.name} {s.t[0]:.4g}–{s.t[-1]:.4g} s ({s.t[-1] - s.t[0]:.4g} s{held})")
    return "fit window" + ("s " if len(parts) > 1 else " ") + "; ".join(parts)


def hold_duration(series) -> float:
    """The shortest hold among a fit's trials, found as ingest finds it [s] (0: no hold)."""
    holds = [find_hold(s.t, s.delta) for s in series]
    return min(h.duration_s if h.has_hold else 0.0 for h in holds)


def _warnings(params: TissueParams, ci: dict, hold_s: float) -> list:
    out = []
    for n in PARAM_NAMES:
        v = getattr(params, n)
        a, b = ci[n]
        if ci_extent(v, a, b) > WIDE_CI:
            out.append(f"{n}: 95 % CI [{a:.4g}, {b:.4g}] {PARAM_UNITS[n]} is wider than "
                       f"±{WIDE_CI * 100:.0f} % of the value {v:.4g} (poorly identified)")
    if hold_s <= 0.0:
        out.append("no hold (a load-unload test): the slow branch (tau2 ~ 3.7 s at 32 mm) is "
                   "seen only in the ramp, gamma2 and c2 are poorly identified")
    elif hold_s < 5.0:
        out.append(f"hold of {hold_s:.2f} s is short for the slow branch (tau2 ~ 3.7 s at 32 mm): "
                   f"gamma2 and c2 are poorly identified")
    return out


def _closed_form_warnings(series) -> list:
    """The closed form assumes the ideal ramp-hold (eq. 21): say where a trial departs from it
    (an overshoot the machine settled back from), which the rate form follows exactly."""
    out = []
    for s in series:
        hold = find_hold(s.t, s.delta)
        over = s.xmax / hold.level_mm - 1.0
        if hold.has_hold and over > HOLD_DROP_FRACTION:
            out.append(f"{s.name}: the ramp overshot the hold level {hold.level_mm:.4g} mm by "
                       f"{over:.1%} and settled back; the closed form assumes an ideal "
                       "ramp-hold (eq. 21): fit the rate form (--model ode)")
    return out


def _raise_if_unidentified(subject, x, se, jac, r2: float, series) -> None:
    problem = _identification_problem(x, np.asarray(se, float), jac, r2)
    if problem:
        raise FitError(f"subject {subject.subject_id}: the fit does not identify the tissue "
                       f"parameters: {problem} ({fit_windows_text(series)})",
                       path=subject.source or None)


def fit_subject(subject, model: str = "ode", *, n_bootstrap: int = 0,
                bootstrap_method: str = "blocks", seed: int = 0, per_trial: bool = True,
                max_nfev: int | None = None, exponents=DEFAULT_EXPONENTS,
                decimate: int = 1) -> FitResult:
    """Fit one subject: a global fit over all trials plus per-trial fits.

    Parameters
    ----------
    subject : Subject
        From :func:`momsafe_cli.rawdata.load_subjects`.
    model : {"ode", "closed-form"}
        Model to fit (rate form by default).
    n_bootstrap : int
        Number of bootstrap refits (0: ESS-corrected Jacobian CIs) [-].
    bootstrap_method : {"blocks", "trials"}
        Moving-block residual bootstrap or resampling of whole trials.
    seed : int
        Bootstrap random seed.
    per_trial : bool
        Also fit each trial alone (trial-to-trial spread).
    max_nfev : int, optional
        Cap on model evaluations of the global fit (FitError if reached).
    exponents : tuple of float
        Stiffness exponents (n1, n2, n3) [-].
    decimate : int
        Residual decimation factor [-] (1: every sample).

    Returns
    -------
    FitResult

    Raises
    ------
    FitError
        The global fit did not converge, or does not identify the parameters (no force
        variation, R² < 0, a parameter at a search bound, a rank-deficient Jacobian, a CI wider
        than the search range): such a fit is never returned, so it never feeds a simulation.
    InputError
        Bad options (bootstrap method, too large a ``decimate``).
    """
    if bootstrap_method not in ("blocks", "trials"):
        raise InputError(f"unknown bootstrap method {bootstrap_method!r} (blocks, trials)")
    if n_bootstrap < 0:
        raise InputError("--bootstrap must be >= 0")
    t0 = time.perf_counter()
    trials = list(subject.trials)
    if n_bootstrap > 0 and bootstrap_method == "trials" and len(trials) < 3:
        raise InputError(f"subject {subject.subject_id}: resampling trials needs at least 3 "
                         f"trials, got {len(trials)} (use --bootstrap-method blocks)")
    try:
        fit = fit_trials(trials, subject.protocol, model, max_nfev=max_nfev,
                         exponents=exponents, decimate=decimate)
    except (FitError, InputError) as exc:
        raise type(exc)(f"subject {subject.subject_id}: {exc.message}",
                        path=subject.source or None) from None
    rmse, r2, ssr, n = _stats(fit["residuals"], fit["forces"])
    rho1, tau_int = residual_autocorrelation(fit["residuals"])
    sizes = [f.size for f in fit["forces"]]
    se_iid, se_ess, corr = _jacobian_se(fit["jac"], ssr, n, tau_int,
                                        _bias_variance(trials, tau_int), sizes)
    _raise_if_unidentified(subject, fit["x"], se_ess, fit["jac"], r2, fit["series"])
    ci_iid = _ci_from_log(fit["x"], se_iid)
    ci_ess = _ci_from_log(fit["x"], se_ess)
    extras = {}
    boot = None
    if n_bootstrap > 0:
        ci, boot = _bootstrap(fit, trials, subject.protocol, model, n_bootstrap,
                              bootstrap_method, seed, exponents, decimate, tau_int)
        _raise_if_unidentified(subject, fit["x"], [boot["se_log"][n] for n in PARAM_NAMES],
                               fit["jac"], r2, fit["series"])
        ci_method, ci_note = "bootstrap", CI_NOTE_BOOTSTRAP.format(n=n_bootstrap,
                                                                   method=boot["method"])
    else:
        ci, ci_method, ci_note = ci_ess, "jacobian-ess", CI_NOTE_JACOBIAN
    warns = _warnings(fit["params"], ci, hold_duration(fit["series"]))
    if model == "closed-form":
        warns += _closed_form_warnings(fit["series"])

    trial_rows = []
    if per_trial and len(trials) > 1:
        for tr in trials:
            try:
                f1 = fit_trials([tr], subject.protocol, model, exponents=exponents,
                                decimate=decimate, x0=fit["x"], max_nfev=max_nfev)
            except FitError as exc:
                warns.append(f"per-trial fit of {tr.name} did not converge: {exc.message}")
                trial_rows.append({"trial": tr.name, "converged": False})
                continue
            r_, r2_, ssr_, n_ = _stats(f1["residuals"], f1["forces"])
            _, tau_ = residual_autocorrelation(f1["residuals"])
            _, se_, _ = _jacobian_se(f1["jac"], ssr_, n_, tau_, _bias_variance([tr], tau_),
                                     [f1["forces"][0].size])
            problem = _identification_problem(f1["x"], se_, f1["jac"], r2_)
            if problem:
                warns.append(f"per-trial fit of {tr.name} does not identify the parameters: "
                             f"{problem}")
                trial_rows.append({"trial": tr.name, "converged": True, "identified": False,
                                   "problem": problem})
                continue
            ci_ = _ci_from_log(f1["x"], se_)
            trial_rows.append({
                "trial": tr.name, "converged": True,
                "params": {k: float(v) for k, v in f1["params"].to_dict().items()},
                "ci95": {k: [float(a), float(b)] for k, (a, b) in ci_.items()},
                "rmse_N": float(r_), "r2": float(r2_)})
    spread = {}
    ok_rows = [row for row in trial_rows if "params" in row]
    if len(ok_rows) > 1:
        for name in PARAM_NAMES:
            vals = np.array([row["params"][name] for row in ok_rows])
            spread[name] = float(np.std(vals, ddof=1) / np.mean(vals))

    extras.update({
        "format": FIT_FORMAT,
        "format_version": FIT_FORMAT_VERSION,
        "body_region": subject.body_region,
        "synthetic": bool(subject.synthetic),
        "protocol": dict(subject.protocol),
        "exponents": [float(e) for e in exponents],
        "ci_method": ci_method,
        "ci_note": ci_note,
        "ci95_jacobian": {k: [float(a), float(b)] for k, (a, b) in ci_ess.items()},
        "ci95_jacobian_iid": {k: [float(a), float(b)] for k, (a, b) in ci_iid.items()},
        "correlation": [[float(c) for c in row] for row in corr],
        "residual_autocorr_lag1": float(rho1),
        "residual_tau_int_samples": float(tau_int),
        "n_samples": int(n),
        "decimation": int(decimate),
        "fit_window": "contact through end of hold (retraction excluded)",
        "per_trial": trial_rows,
        "trial_spread_cv": spread,
        "bootstrap": boot,
        "optimizer": {"method": f"trf, log-parameters, bounds Table I x/÷ {BOUND_FACTOR:g}",
                      "nfev": fit["nfev"], "message": fit["message"]},
        "sources": [{"trial": tr.name, "source": tr.source, "sha256": tr.sha256,
                     "bias_N": float(tr.bias_N), **({"protocol": dict(tr.protocol)}
                                                    if tr.protocol else {})}
                    for tr in trials],
        "elapsed_s": round(time.perf_counter() - t0, 4),
    })
    return FitResult(subject=subject.subject_id, model=model, params=fit["params"], ci95=ci,
                     rmse_N=rmse, r2=r2, n_trials=len(trials), warnings=warns,
                     truth=subject.truth, extras=extras)


def validate_fit_dict(doc, path="fit.json", require_model: str | None = None):
    """Check a fit document; return ``(TissueParams, doc)``.

    Raises
    ------
    ConfigError
        Not a tissue fit, unknown/other model, missing or non-positive parameters.
    """
    if not isinstance(doc, dict):
        raise ConfigError("fit file must hold a JSON object", path=path)
    if "format" in doc and doc["format"] != FIT_FORMAT:
        raise ConfigError(f"not a tissue fit (format {doc['format']!r})", path=path)
    model = doc.get("model")
    if model not in MODELS:
        raise ConfigError(f"unknown tissue model {model!r} (known: {', '.join(MODELS)})",
                          path=path)
    if require_model is not None and model != require_model:
        raise ConfigError(f"fit is for model {model!r}, expected {require_model!r}", path=path)
    params = doc.get("params")
    if not isinstance(params, dict):
        raise ConfigError("missing 'params' object", path=path)
    values = []
    for n in PARAM_NAMES:
        entry = params.get(n)
        if not isinstance(entry, dict) or "value" not in entry:
            raise ConfigError(f"missing parameter '{n}'", path=path)
        v = entry["value"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v <= 0:
            raise ConfigError(f"parameter '{n}' must be a finite positive number, got {v!r}",
                              path=path)
        unit = entry.get("unit", PARAM_UNITS[n])
        if unit != PARAM_UNITS[n]:
            raise ConfigError(f"parameter '{n}' has unit {unit!r}, expected {PARAM_UNITS[n]!r}",
                              path=path)
        values.append(float(v))
    return TissueParams.from_array(values), doc


def load_fit_json(path, require_model: str | None = None):
    """Read a fit.json written by ``momsafe fit``.

    Parameters
    ----------
    path : path-like
        The fit.json file.
    require_model : {"ode", "closed-form"}, optional
        If given, refuse a fit of another model.

    Returns
    -------
    params : TissueParams
        Fitted γ1 [N/mm^3], γ2, γ3 [N/mm^4], c2, c3 [N*s/mm].
    doc : dict
        The whole document (CIs, warnings, truth, ...).

    Raises
    ------
    ConfigError
        Missing file, malformed JSON, not a tissue fit, other model, bad parameters.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("no such fit file", path=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read fit file: {exc}", path=path) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"malformed JSON: {exc.msg}", path=path, line=exc.lineno,
                          column=exc.colno) from None
    return validate_fit_dict(doc, path, require_model)
