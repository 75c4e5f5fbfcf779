"""The generalized-momentum residual observer and its contact monitor (docs/model.md §9.1):
the block alone against its transfer function r = K_O/(s + K_O) τ_ext on the arm's exact
dynamics, the run's residual against the recorded true τ_ext, no phantom at the singular
start, the free-motion fit of a mass error, the hysteresis and the floored end-effector map."""

import math

import numpy as np
import pytest

from momsafe_cli.control.residual import (
    FIT_FLOOR,
    ResidualParams,
    contact_monitor,
    floored_transpose_solve,
    generalized_momentum,
    inverse_transpose_bound,
    lag_free_impulse,
    model_scale,
    model_scale_rates,
    residual_output,
    residual_rate,
)
from momsafe_cli.errors import ParameterError
from momsafe_cli.robot.arm import TABLE_II
from momsafe_cli.sim import SimConfig, case_config, get_scenario, simulate
from momsafe_cli.sim.config import NonIdeal

KO = 100.0


def _drive(tau_of_t, text_of_t, T=1.0, dt=5e-5, arm=TABLE_II, q0=(-1.2, 1.4)):
    """The arm's dynamics M θ'' + C θ' + G = τ + τ_ext (RK4) under a digital controller (τ
    held over each step, as in the compiled loop), the residual observer on it at every step
    (forward Euler, as the compiled loop); returns t, τ_ext, r."""
    n = round(T / dt)
    t = np.arange(n + 1) * dt

    def acc(q, w, tt):
        rhs = tau + text_of_t(tt) - arm.coriolis(q, w) - arm.gravity(q)
        return np.linalg.solve(arm.mass_matrix(q), rhs)

    q = np.array(q0, float)
    w = np.zeros(2)
    p0 = arm.mass_matrix(q) @ w
    state = np.zeros(2)
    r = np.empty((n + 1, 2))
    text = np.empty((n + 1, 2))
    for k in range(n + 1):
        tt = t[k]
        m = arm.mass_matrix(q)
        p = generalized_momentum(m[0, 0], m[0, 1], m[1, 1], w[0], w[1])
        r[k] = residual_output(p[0], p[1], p0[0], p0[1], state[0], state[1], KO, KO)
        text[k] = text_of_t(tt)
        if k == n:
            break
        tau = tau_of_t(tt, q, w)
        dk = arm.dkinetic_dtheta(q, w)
        g = arm.gravity(q)
        state = state + dt * np.array(residual_rate(tau[0], tau[1], dk[0], dk[1], g[0], g[1],
                                                    r[k, 0], r[k, 1]))
        # RK4 of the plant over the step, τ held
        k1q, k1w = w, acc(q, w, tt)
        k2q, k2w = w + 0.5 * dt * k1w, acc(q + 0.5 * dt * k1q, w + 0.5 * dt * k1w, tt + dt / 2)
        k3q, k3w = w + 0.5 * dt * k2w, acc(q + 0.5 * dt * k2q, w + 0.5 * dt * k2w, tt + dt / 2)
        k4q, k4w = w + dt * k3w, acc(q + dt * k3q, w + dt * k3w, tt + dt)
        q = q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
        w = w + dt / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
    return t, text, r


def _pd(tt, q, w):
    """A joint PD around a moving target plus gravity: the arm moves (M, C vary)."""
    target = np.array([-1.2 + 0.4 * math.sin(3 * tt), 1.4 + 0.3 * math.cos(2 * tt)])
    return 30.0 * (target - q) - 3.0 * w + TABLE_II.gravity(q)


def test_residual_is_a_first_order_lag_of_tau_ext():
    """r = K_O/(s + K_O) τ_ext per joint while the arm moves: M(θ), C, G all varying."""
    from scipy import signal  # here: importing it takes a second, on every worker

    def text(tt):
        return np.array([0.8 * math.sin(5 * tt) + (0.5 if tt > 0.6 else 0.0),
                         -0.6 * (1 - math.cos(7 * tt))])
    t, tau_ext, r = _drive(_pd, text)
    lag = signal.lti([KO], [1.0, KO])
    for j in range(2):
        _, ref, _ = signal.lsim(lag, tau_ext[:, j], t)
        err = np.abs(r[:, j] - ref).max()
        assert err < 5e-3 * np.abs(tau_ext[:, j]).max(), (j, err)


def test_residual_step_response_and_its_lag_free_impulse():
    """A torque step: r rises as 1 − exp(−K_O t); ∫r dt + r/K_O is the exact impulse."""
    step = np.array([0.7, -0.4])
    t, tau_ext, r = _drive(_pd, lambda tt: step if tt >= 0.5 else np.zeros(2), T=0.7)
    after = t >= 0.5
    expected = step * (1 - np.exp(-KO * (t[after] - 0.5)))[:, None]
    np.testing.assert_allclose(r[after], expected, atol=5e-3)
    h = np.cumsum(r, axis=0) * (t[1] - t[0])
    impulse = step * (t[-1] - 0.5)
    lag_free = h[-1] + r[-1] / KO
    np.testing.assert_allclose(lag_free, impulse, rtol=2e-3)
    assert np.all(np.abs(h[-1] - impulse) > 0.9 * np.abs(step) / KO)   # ∫r alone lags


def _lag(u, t):
    """K_O/(s + K_O) applied to ``u`` sampled at the uniform times ``t`` from rest: the transfer
    function's first-order-hold discretization, the one ``signal.lsim`` steps through (to
    rounding, checked on the first 2 s; lsim's step-by-step loop takes 0.6 s for the 200,001
    samples of a 20 s run at 0.1 ms)."""
    from scipy import signal

    dt = t[1] - t[0]
    np.testing.assert_allclose(np.diff(t), dt, rtol=1e-9)
    num, den, _ = signal.cont2discrete(([KO], [1.0, KO]), dt, method="foh")
    y = signal.lfilter(np.ravel(num), den, u)
    n = min(len(t), round(2.0 / dt) + 1)
    _, ref, _ = signal.lsim(signal.lti([KO], [1.0, KO]), u[:n], t[:n])   # causal: a prefix
    np.testing.assert_allclose(y[:n], ref, rtol=0, atol=1e-9 * max(np.abs(u).max(), 1.0))
    return y


@pytest.mark.parametrize("name", ["paper-clamp", "link-clamp", "iso-clamp"])
def test_run_residual_follows_the_true_tau_ext(name):
    """In the closed loop the recorded residual is K_O/(s + K_O) applied to the recorded true
    τ_ext (the contact's joint torque), on the end effector and on a link."""
    res = simulate(case_config("none", SimConfig(
        scenario=get_scenario(name), observer="residual", record_dt=1e-4,
        residual=ResidualParams(model_uncertainty=0.0))))     # the observer alone, no fit
    t = res.t
    scale = np.abs(res.signals["tau_ext"]).max()
    for j in range(2):
        pred = _lag(res.signals["tau_ext"][:, j], t)
        err = res.signals["tau_hat"][:, j] - pred
        assert np.sqrt(np.mean(err ** 2)) < 1e-3 * scale, (name, j)
        assert np.abs(err).max() < 1e-2 * scale, (name, j)


@pytest.mark.parametrize("name", ["paper-clamp", "oblique-clamp", "link-clamp"])
def test_lag_free_estimate_misses_only_the_impulse_before_detection(name):
    """L̂ = J_λ⁻ᵀ ĥ follows ∫J⁻ᵀτ_ext dt (L_ext) without eq. 17's lag K2 K1⁻¹ F: until the
    trigger it misses only the impulse delivered before the contact was detected."""
    res = simulate(case_config("bounded", SimConfig(
        scenario=get_scenario(name), residual=ResidualParams(model_uncertainty=0.0))))
    sig, t, s = res.signals, res.t, res.summary
    window = (t > s["first_contact_s"]) & (t < s["engaged_s"])
    err = np.linalg.norm(sig["L_hat"][window] - sig["L_ext"][window], axis=1)
    before = np.linalg.norm(sig["L_ext"][np.searchsorted(
        t, res.diagnostics["contact_detected_s"])])
    peak = np.linalg.norm(sig["L_ext"][window], axis=1).max()
    assert before < 0.03 * peak
    assert err.max() <= before + 0.01 * peak


def test_no_phantom_at_the_singular_start():
    """The paper's observer shows a phantom of 5.8 N·s leaving the singular start; the residual
    observer shows none (joint space, integrated only in contact)."""
    paper = simulate(case_config("none", SimConfig())).summary
    residual = simulate(case_config("none", SimConfig(observer="residual"))).summary
    assert paper["free_motion_peak_estimated_momentum_Ns"] > 5.0
    assert residual["free_motion_peak_estimated_momentum_Ns"] == 0.0


@pytest.mark.parametrize("error", [0.1, -0.1])
def test_a_mass_error_is_fitted_in_free_motion_not_detected(error):
    """With the controller's masses off by ±10 % the raw residual reaches 1.5 N·m leaving the
    singular start (ε τ_f); after the free-motion fit, from the first second on nothing in
    free motion comes near the detection threshold and no contact is detected before the
    real one."""
    res = simulate(case_config("bounded", SimConfig(nonideal=NonIdeal(model_error=error))))
    t = res.t
    free = (t > 1.0) & (t < res.summary["first_contact_s"])
    tau_hat = np.linalg.norm(res.signals["tau_hat"][free], axis=1)
    assert tau_hat.max() < 0.5 * ResidualParams().contact_on
    assert res.diagnostics["contact_detected_s"] >= res.summary["first_contact_s"]


def test_model_scale_fit_recovers_the_scale():
    rng = np.random.default_rng(3)
    s1 = s2 = 0.0
    dt, window = 1e-3, 1.0
    for _ in range(3000):
        tf = rng.normal(0.0, 3.0, 2)
        r = 0.07 * tf
        d1, d2 = model_scale_rates(s1, s2, r[0], r[1], tf[0], tf[1], window)
        s1 += dt * d1
        s2 += dt * d2
    assert model_scale(s1, s2, 0.2, FIT_FLOOR) == pytest.approx(0.07, rel=0.01)
    assert model_scale(10.0, 1.0, 0.2, FIT_FLOOR) == 0.2          # clipped to ±ε_max
    assert model_scale(0.0, 0.0, 0.2, FIT_FLOOR) == 0.0           # not excited: no fit


def test_contact_monitor_hysteresis():
    on, off = 0.3, 0.15
    assert not contact_monitor(False, 0.2, 0.2, on, off)          # |r| = 0.28
    assert contact_monitor(False, 0.3, 0.1, on, off)
    assert contact_monitor(True, 0.12, 0.1, on, off)              # held above off
    assert not contact_monitor(True, 0.1, 0.1, on, off)


def test_lag_free_impulse_only_in_contact():
    assert lag_free_impulse(1.0, 2.0, 5.0, -10.0, 100.0, 50.0, True) == (1.05, 1.8)
    assert lag_free_impulse(1.0, 2.0, 5.0, -10.0, 100.0, 50.0, False) == (1.0, 2.0)


@pytest.mark.parametrize("theta", [(-1.2, 1.4), (0.3, 2.1), (-math.pi / 2, 1e-6),
                                   (-math.pi / 2, 0.0), (0.0, 0.0)])
def test_floored_map_and_the_bound(theta):
    """J⁻ᵀ exactly where σ_min(J) ≥ λ; J's singular values floored at λ near a singular pose
    (the paper's start and the arm stretched along x); never longer than the bound."""
    J = TABLE_II.jacobian(theta)
    lam = 0.02
    U, sv, Vt = np.linalg.svd(J)
    bound = inverse_transpose_bound(*J.ravel(), lam)
    assert bound == pytest.approx(1 / max(sv[-1], lam), rel=1e-6)
    for a in np.linspace(0.0, np.pi, 7):
        v = np.array([math.cos(a), math.sin(a)])
        f = np.array(floored_transpose_solve(*J.ravel(), lam, *v))
        floored = U @ np.diag(1 / np.maximum(sv, lam) ** 2) @ U.T @ J
        np.testing.assert_allclose(f, floored @ v, rtol=1e-8, atol=1e-10)
        assert np.linalg.norm(f) <= bound * (1 + 1e-9)
        if sv[-1] >= lam:
            np.testing.assert_allclose(f, np.linalg.solve(J.T, v), rtol=1e-9)


@pytest.mark.parametrize("kw,match", [
    ({"gain": 0.0}, "gain"), ({"contact_on": 0.1, "contact_off": 0.2}, "hysteresis"),
    ({"singular_floor": -1.0}, "singular_floor"),
    ({"model_uncertainty": -0.1}, "model_uncertainty"),
    ({"fit_window": float("nan")}, "fit_window")])
def test_bad_residual_parameters(kw, match):
    with pytest.raises(ParameterError, match=match):
        ResidualParams(**kw)


def test_observer_gain_enters_the_step_bound():
    with pytest.raises(ParameterError, match="too large for stability"):
        SimConfig(observer="residual", residual=ResidualParams(gain=5000.0))
    SimConfig(residual=ResidualParams(gain=5000.0))   # the paper's observer does not use it
