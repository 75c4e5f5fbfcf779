"""Non-idealities of the plant and its sensors as block functions (docs/model.md §5.5).

The closed loop composes them around the controller: the controller reads the joint angles
through :func:`encoder_reading`; the torque it commands reaches the joints through
:func:`applied_torque` (the delay, then actuator noise); the plant's joints resist with
:func:`friction_torque`.  All are off by default (zero resolution, no noise, no delay, no
friction), and then each leaves its input exactly as it is.  Their parameters are
``SimConfig.nonideal`` (:class:`momsafe_cli.sim.config.NonIdeal`).
"""

from __future__ import annotations

import math

from numba import njit

#: Smoothing speed of the Coulomb friction, τ_c tanh(θ'/ω_ε) [rad/s].
FRICTION_SMOOTHING = 0.01


@njit(cache=True, inline="always")
def friction_torque(w1, w2, coulomb, viscous):
    """Joint friction of the plant, τ_f,i = τ_c tanh(θ'_i/ω_ε) + b θ'_i [N*m] (it opposes the
    motion: the joints receive τ − τ_f).

    Parameters
    ----------
    w1, w2 : float
        Joint velocities θ' [rad/s].
    coulomb : float
        Coulomb friction τ_c of each joint [N*m], smoothed over ω_ε =
        :data:`FRICTION_SMOOTHING`.
    viscous : float
        Viscous friction b of each joint [N*m*s/rad].

    Returns
    -------
    f1, f2 : float
        τ_f [N*m].
    """
    return (coulomb * math.tanh(w1 / FRICTION_SMOOTHING) + viscous * w1,
            coulomb * math.tanh(w2 / FRICTION_SMOOTHING) + viscous * w2)


@njit(cache=True, inline="always")
def encoder_reading(th1, th2, noise, k, resolution):
    """The joint angles the controller reads at step ``k``: θ plus the step's encoder noise,
    rounded to multiples of the encoder's resolution.

    Parameters
    ----------
    th1, th2 : float
        True joint angles θ [rad].
    noise : numpy.ndarray
        Shape (n + 1, 2): white noise per step [rad]; shape (0, 2) for none.
    k : int
        Control step [-].
    resolution : float
        Quantisation step [rad]; 0: exact.

    Returns
    -------
    t1, t2 : float
        Measured angles [rad].
    """
    t1, t2 = th1, th2
    if noise.shape[0] > 0:
        t1 += noise[k, 0]
        t2 += noise[k, 1]
    if resolution > 0.0:
        t1 = resolution * round(t1 / resolution)
        t2 = resolution * round(t2 / resolution)
    return t1, t2


@njit(cache=True, inline="always")
def applied_torque(tau1, tau2, buf, k, delay, noise):
    """The joint torque that reaches the joints at step ``k``: the one commanded ``delay`` steps
    earlier (the first one before that), plus the step's actuator noise.

    Parameters
    ----------
    tau1, tau2 : float
        Torque commanded at step ``k`` [N*m].
    buf : numpy.ndarray
        Shape (delay + 1, 2): the ring buffer of the last commands [N*m] (updated in place).
    k : int
        Control step [-].
    delay : int
        Delay [control steps].
    noise : numpy.ndarray
        Shape (n + 1, 2): white noise per step [N*m]; shape (0, 2) for none.

    Returns
    -------
    a1, a2 : float
        Applied torque [N*m].
    """
    a1, a2 = tau1, tau2
    if delay > 0:
        buf[k % (delay + 1), 0] = tau1
        buf[k % (delay + 1), 1] = tau2
        back = k - delay if k >= delay else 0
        a1 = buf[back % (delay + 1), 0]
        a2 = buf[back % (delay + 1), 1]
    if noise.shape[0] > 0:
        a1 += noise[k, 0]
        a2 += noise[k, 1]
    return a1, a2
