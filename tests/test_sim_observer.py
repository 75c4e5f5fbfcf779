"""The external-momentum observer block alone against eqs. 16 and 17 (docs/model.md §4)."""

import numpy as np

from momsafe_cli.control.observer import observer_outputs, observer_rates

K1, K2 = 400.0, 40.0
LAM = np.array([[1.7, 0.3], [0.3, 2.4]])      # a constant M̄ [kg] (constant J)
A = np.linalg.inv(LAM)


def _drive(L_of_t, T=2.0, dt=5e-5, vcmd=(0.05, -0.02)):
    """True plant with constant J, M̄: x' = v_cmd + M̄⁻¹ L_ext; the observer sees x and p_ref."""
    n = round(T / dt)
    t = np.arange(n + 1) * dt
    L = np.array([L_of_t(tt) for tt in t])
    p = LAM @ np.asarray(vcmd)                 # p_ref with v_cmd = M̄⁻¹ p_ref
    x = np.zeros(2)
    xh = np.zeros(2)
    ix = np.zeros(2)
    Lhat = np.empty((n + 1, 2))
    Fhat = np.empty((n + 1, 2))
    for k in range(n + 1):
        lx, ly, fx, fy = observer_outputs(LAM[0, 0], LAM[0, 1], LAM[1, 1], x[0], x[1], xh[0],
                                          xh[1], ix[0], ix[1], K1, K1)
        Lhat[k] = lx, ly
        Fhat[k] = fx, fy
        if k == n:
            break
        r = observer_rates(A[0, 0], A[0, 1], A[1, 1], p[0], p[1], x[0], x[1], xh[0], xh[1],
                           ix[0], ix[1], K1, K1, K2, K2)
        # exact plant step for this (piecewise-linear) L: trapezoid
        x = x + dt * (np.asarray(vcmd) + A @ (0.5 * (L[k] + L[k + 1])))
        xh = xh + dt * np.array(r[:2])
        ix = ix + dt * np.array(r[2:])
    return t, L, Lhat, Fhat


def test_matches_eq16_transfer_function():
    def L_of_t(t):
        return np.array([-3.0 * np.sin(2.0 * t) - 2.0 * min(t, 1.0), 1.5 * (1 - np.cos(3 * t))])
    from scipy import signal  # here: importing it takes a second, on every worker

    t, L, Lhat, _ = _drive(L_of_t)
    sys = signal.lti([K1], [1.0, K2, K1])
    for i in range(2):
        _, ref, _ = signal.lsim(sys, L[:, i], t)
        np.testing.assert_allclose(Lhat[:, i], ref, atol=2e-3 * np.abs(L[:, i]).max())


def test_constant_force_steady_error_eq17():
    F = np.array([-8.0, 3.0])
    _t, L, Lhat, Fhat = _drive(lambda tt: F * tt, T=1.5)
    # eq. 17: L_ext − L̂ -> K2 K1⁻¹ F_ext; the force estimate -> F
    np.testing.assert_allclose(L[-1] - Lhat[-1], K2 / K1 * F, rtol=1e-3)
    np.testing.assert_allclose(Fhat[-1], F, rtol=2e-3)


def test_no_external_momentum_no_estimate():
    _, _, Lhat, _ = _drive(lambda tt: np.zeros(2), T=0.5, vcmd=(0.2, 0.1))
    assert np.abs(Lhat).max() < 1e-9
