"""Planar two-link (2R) arm in the vertical plane (docs/model.md §3; paper §III-B, Table II).

Conventions (docs/model.md §3): x horizontal, y vertical up, base at the origin, gravity −y;
θ1 measured from +x, θ2 relative to link 1.  Link i has length l_i [m], mass m_i [kg], centre
of mass at distance r_i [m] from its joint along the link and rotational inertia I_i about its
centre of mass [kg*m^2].  The paper's arm (Table II) is the default preset with point masses at
the distal end of each link (r_i = l_i, I_i = 0; a decision of docs/model.md §3).

Equations of motion (Lagrange, K = ½ θ'ᵀ M(θ) θ')::

    M(θ) θ'' + C(θ, θ') θ' + G(θ) = τ + Jᵀ(θ) F_ext

with a = m1 r1² + I1 + m2 (l1² + r2²) + I2,  b = m2 l1 r2,  d = m2 r2² + I2::

    M   = [[a + 2 b cos θ2, d + b cos θ2], [d + b cos θ2, d]]
    Cθ' = [−b sin θ2 θ2' (2 θ1' + θ2'),  b sin θ2 θ1'²]
    G   = [(m1 r1 + m2 l1) g cos θ1 + m2 r2 g cos(θ1+θ2),  m2 r2 g cos(θ1+θ2)]
    ∂K/∂θ = [0,  −b sin θ2 θ1' (θ1' + θ2')]

The functions below are numba-compiled scalar kernels (callable from Python too) taking the
packed parameter vector of :meth:`ArmParams.as_array`; each formula is written once, in an
``*_sc`` helper that takes precomputed sines/cosines and the constants of :func:`arm_constants`
(what the closed loop of :mod:`momsafe_cli.sim.kernel` calls).  :class:`ArmParams` also offers
NumPy methods returning matrices for tests, analysis and the reference closed loop.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from momsafe_cli.errors import ParameterError, quote

#: Order of :meth:`ArmParams.as_array`.
ARM_FIELDS = ("l1", "l2", "m1", "m2", "r1", "r2", "I1", "I2", "g")
ARM_UNITS = {"l1": "m", "l2": "m", "m1": "kg", "m2": "kg", "r1": "m", "r2": "m",
             "I1": "kg*m^2", "I2": "kg*m^2", "g": "m/s^2"}


@dataclass(frozen=True)
class ArmParams:
    """Link parameters of a planar 2R arm.

    Parameters
    ----------
    l1, l2 : float
        Link lengths [m], > 0.
    m1, m2 : float
        Link masses [kg], > 0.
    r1, r2 : float
        Distance of each link's centre of mass from its joint [m], 0 <= r_i <= l_i is typical
        (any finite value >= 0 is accepted).
    I1, I2 : float
        Rotational inertia of each link about its centre of mass [kg*m^2], >= 0.
    g : float
        Gravitational acceleration [m/s^2], >= 0 (acts along −y).
    """

    l1: float = 0.160
    l2: float = 0.210
    m1: float = 1.580
    m2: float = 0.970
    r1: float | None = None
    r2: float | None = None
    I1: float = 0.0
    I2: float = 0.0
    g: float = 9.807

    def __post_init__(self):
        if self.r1 is None:
            object.__setattr__(self, "r1", self.l1)
        if self.r2 is None:
            object.__setattr__(self, "r2", self.l2)
        for name in ARM_FIELDS:
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
                raise ParameterError(f"arm parameter {name} must be a finite number "
                                     f"[{ARM_UNITS[name]}], got {quote(v)}")
        for name in ("l1", "l2", "m1", "m2"):
            if getattr(self, name) <= 0:
                raise ParameterError(f"arm parameter {name} must be > 0 "
                                     f"[{ARM_UNITS[name]}], got {quote(getattr(self, name))}")
        for name in ("r1", "r2", "I1", "I2", "g"):
            if getattr(self, name) < 0:
                raise ParameterError(f"arm parameter {name} must be >= 0 "
                                     f"[{ARM_UNITS[name]}], got {quote(getattr(self, name))}")
        if self.r2 == 0 and self.I2 == 0:
            raise ParameterError("link 2 has no inertia (r2 = 0 and I2 = 0): M would be singular")

    def as_array(self) -> np.ndarray:
        """Parameters packed in :data:`ARM_FIELDS` order (the compiled kernels' input)."""
        return np.array([float(getattr(self, n)) for n in ARM_FIELDS])

    def to_dict(self) -> dict:
        return asdict(self)

    # NumPy conveniences (tests, analysis) -------------------------------------------------
    def mass_matrix(self, theta) -> np.ndarray:
        """Joint-space inertia M(θ) [kg*m^2] as a 2x2 array."""
        m11, m12, m22 = mass_matrix(float(theta[1]), self.as_array())
        return np.array([[m11, m12], [m12, m22]])

    def coriolis(self, theta, dtheta) -> np.ndarray:
        """Coriolis/centrifugal torque C(θ, θ') θ' [N*m]."""
        return np.array(coriolis_torque(float(theta[1]), float(dtheta[0]), float(dtheta[1]),
                                        self.as_array()))

    def gravity(self, theta) -> np.ndarray:
        """Gravity torque G(θ) [N*m]."""
        return np.array(gravity_torque(float(theta[0]), float(theta[1]), self.as_array()))

    def dkinetic_dtheta(self, theta, dtheta) -> np.ndarray:
        """∂K/∂θ, partial of the kinetic energy with respect to the joint angles [N*m]."""
        return np.array(dkinetic_dtheta(float(theta[1]), float(dtheta[0]), float(dtheta[1]),
                                        self.as_array()))

    def forward_kinematics(self, theta) -> np.ndarray:
        """End-effector position x [m]."""
        return np.array(forward_kinematics(float(theta[0]), float(theta[1]), self.as_array()))

    def jacobian(self, theta) -> np.ndarray:
        """Translational Jacobian J(θ) [m/rad] (x' = J θ')."""
        j11, j12, j21, j22 = jacobian(float(theta[0]), float(theta[1]), self.as_array())
        return np.array([[j11, j12], [j21, j22]])

    def operational_inertia(self, theta, alpha: float = 0.0645) -> np.ndarray:
        """Regularised operational-space inertia M̄ = (J M⁻¹ Jᵀ)⁻¹ of eq. 27 [kg]."""
        a11, a12, a22 = inverse_operational_inertia(float(theta[0]), float(theta[1]),
                                                    self.as_array(), alpha)
        lam = np.linalg.inv(np.array([[a11, a12], [a12, a22]]))
        return lam

    def energy(self, theta, dtheta) -> float:
        """Total mechanical energy K + V [J] (V = 0 at y = 0 for each centre of mass)."""
        return float(total_energy(float(theta[0]), float(theta[1]), float(dtheta[0]),
                                  float(dtheta[1]), self.as_array()))


#: Paper Table II: point masses at the link ends (a decision of docs/model.md §3).
TABLE_II = ArmParams()

#: Named arm presets.
ARM_PRESETS = {"table2": TABLE_II}


# Compiled scalar kernels -------------------------------------------------------------------
#
# One home per formula: the ``*_sc`` helpers take the precomputed sines/cosines and the
# constants of :func:`arm_constants` (what the closed loop evaluates once per pose); the
# public functions below evaluate the trigonometry and compose the same helpers.

#: Positions in the packed arm vector (:data:`ARM_FIELDS`).
ARM_INDEX = {n: i for i, n in enumerate(ARM_FIELDS)}
N_ARM = len(ARM_FIELDS)
_L1 = ARM_INDEX["l1"]
_L2 = ARM_INDEX["l2"]
_M1 = ARM_INDEX["m1"]
_M2 = ARM_INDEX["m2"]
_R1 = ARM_INDEX["r1"]
_R2 = ARM_INDEX["r2"]
_I1 = ARM_INDEX["I1"]
_I2 = ARM_INDEX["I2"]
_G = ARM_INDEX["g"]


@njit(cache=True, inline="always")
def arm_constants(P):
    """The constants the equations of motion use (module docstring; docs/model.md §3).

    Parameters
    ----------
    P : numpy.ndarray
        Arm parameters in :data:`ARM_FIELDS` order [m, kg, kg*m^2, m/s^2].

    Returns
    -------
    C : tuple of float
        (l1 [m], l2 [m], a, b, d [kg*m^2], gk1 = (m1 r1 + m2 l1) g, gk2 = m2 r2 g [N*m]).
    """
    l1, l2, m1, m2 = P[_L1], P[_L2], P[_M1], P[_M2]
    r1, r2, i1, i2, g = P[_R1], P[_R2], P[_I1], P[_I2], P[_G]
    a = m1 * r1 * r1 + i1 + m2 * (l1 * l1 + r2 * r2) + i2
    b = m2 * l1 * r2
    d = m2 * r2 * r2 + i2
    return l1, l2, a, b, d, (m1 * r1 + m2 * l1) * g, m2 * r2 * g


@njit(cache=True, inline="always")
def forward_kinematics_sc(s1, c1, s12, c12, C):
    """End-effector position (x, y) [m] from sin/cos of θ1 and θ1+θ2 [-]."""
    l1, l2 = C[0], C[1]
    return l1 * c1 + l2 * c12, l1 * s1 + l2 * s12


@njit(cache=True, inline="always")
def jacobian_sc(s1, c1, s12, c12, C):
    """Jacobian entries (j11, j12, j21, j22) [m/rad] from sin/cos of θ1 and θ1+θ2 [-]."""
    l1, l2 = C[0], C[1]
    return -l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12


@njit(cache=True, inline="always")
def elbow_sc(s1, c1, C):
    """Elbow position (the end of link 1) [m] from sin/cos of θ1 [-]."""
    return C[0] * c1, C[0] * s1


@njit(cache=True, inline="always")
def point_jacobian_sc(link, s, s1, c1, s12, c12, C):
    """Jacobian J_c (j11, j12, j21, j22) [m/rad] of the point at distance s [m] along link
    ``link`` (1 or 2) from its joint, from sin/cos of θ1 and θ1+θ2 [-]: the map of a contact
    force on a link to joint torques, τ_ext = J_cᵀ F (docs/model.md §5.3).  ``link = 2, s = l2`` is
    the end effector's :func:`jacobian_sc`."""
    if link == 1:
        return -s * s1, 0.0, s * c1, 0.0
    l1 = C[0]
    return -l1 * s1 - s * s12, -s * s12, l1 * c1 + s * c12, s * c12


@njit(cache=True, inline="always")
def mass_matrix_sc(c2, C):
    """M(θ) entries (m11, m12, m22) [kg*m^2] from cos θ2 [-]."""
    b, d = C[3], C[4]
    return C[2] + 2.0 * b * c2, d + b * c2, d


@njit(cache=True, inline="always")
def gravity_torque_sc(c1, c12, C):
    """G(θ) [N*m] from cos θ1 and cos(θ1+θ2) [-]."""
    g2 = C[6] * c12
    return C[5] * c1 + g2, g2


@njit(cache=True, inline="always")
def coriolis_torque_sc(h, w1, w2):
    """C(θ, θ') θ' [N*m] from h = b sin θ2 [kg*m^2] and θ' [rad/s]."""
    return -h * w2 * (2.0 * w1 + w2), h * w1 * w1


@njit(cache=True, inline="always")
def dkinetic_dtheta_sc(h, w1, w2):
    """∂K/∂θ [N*m] from h = b sin θ2 [kg*m^2] and θ' [rad/s]."""
    return 0.0, -h * w1 * (w1 + w2)


@njit(cache=True, inline="always")
def pose_sc(s1, c1, s2, c2, C):
    """Everything that depends on the pose alone, from sin/cos of θ1 and θ2 [-].

    Returns
    -------
    x, y : float
        End-effector position [m].
    j11, j12, j21, j22 : float
        Jacobian [m/rad].
    m11, m12, m22 : float
        M(θ) [kg*m^2].
    h : float
        b sin θ2 [kg*m^2], the factor of C θ' and ∂K/∂θ.
    g1, g2 : float
        G(θ) [N*m].
    """
    s12 = s1 * c2 + c1 * s2
    c12 = c1 * c2 - s1 * s2
    x, y = forward_kinematics_sc(s1, c1, s12, c12, C)
    j11, j12, j21, j22 = jacobian_sc(s1, c1, s12, c12, C)
    m11, m12, m22 = mass_matrix_sc(c2, C)
    g1, g2 = gravity_torque_sc(c1, c12, C)
    return x, y, j11, j12, j21, j22, m11, m12, m22, C[3] * s2, g1, g2


@njit(cache=True, inline="always")
def jacobian_apply(j11, j12, j21, j22, w1, w2):
    """x' = J θ' [m/s] for J [m/rad] and θ' [rad/s]."""
    return j11 * w1 + j12 * w2, j21 * w1 + j22 * w2


@njit(cache=True, inline="always")
def jacobian_transpose_apply(j11, j12, j21, j22, fx, fy):
    """Jᵀ f for J [m/rad]: the joint torque [N*m] of a force f [N] (or the joint momentum
    [N*m*s] of a momentum f [N*s])."""
    return j11 * fx + j21 * fy, j12 * fx + j22 * fy


@njit(cache=True, inline="always")
def joint_acceleration_pose(n11, n12, n22, j11, j12, j21, j22, h, g1, g2, w1, w2,
                            tau1, tau2, fx, fy):
    """θ'' = M⁻¹ (τ + Jᵀ F_ext − C θ' − G) [rad/s^2] from the pose quantities of
    :func:`pose_sc` (with M⁻¹ = (n11, n12, n22) [1/(kg*m^2)]), θ' [rad/s], τ [N*m], F_ext [N]."""
    cq1, cq2 = coriolis_torque_sc(h, w1, w2)
    e1, e2 = jacobian_transpose_apply(j11, j12, j21, j22, fx, fy)
    r1 = tau1 + e1 - cq1 - g1
    r2 = tau2 + e2 - cq2 - g2
    return n11 * r1 + n12 * r2, n12 * r1 + n22 * r2


@njit(cache=True, inline="always")
def joint_acceleration_sc(s1, c1, s2, c2, w1, w2, tau1, tau2, fx, fy, C):
    """θ'' [rad/s^2] (see :func:`joint_acceleration`) from sin/cos of θ1, θ2 and the
    constants ``C`` of :func:`arm_constants`."""
    _, _, j11, j12, j21, j22, m11, m12, m22, h, g1, g2 = pose_sc(s1, c1, s2, c2, C)
    n11, n12, n22 = inverse_sym2(m11, m12, m22)
    return joint_acceleration_pose(n11, n12, n22, j11, j12, j21, j22, h, g1, g2, w1, w2,
                                   tau1, tau2, fx, fy)


@njit(cache=True, inline="always")
def heun_step_sc(th1, th2, w1, w2, a1, a2, ps1, pc1, ps2, pc2, tau1, tau2, fx, fy, dt, C):
    """One step of Heun's method (explicit trapezoid, 2nd order) with τ, F_ext held.

    Parameters
    ----------
    th1, th2, w1, w2 : float
        State at the start of the step [rad, rad/s].
    a1, a2 : float
        θ'' at the start of the step [rad/s^2] (the caller has the start-of-step dynamics).
    ps1, pc1, ps2, pc2 : float
        sin/cos of the predictor angles θ + dt θ' [-] (they depend on the start state only,
        so the caller may evaluate them early).
    tau1, tau2 : float
        Joint torque [N*m].
    fx, fy : float
        External force on the end effector [N].
    dt : float
        Step [s].
    C : tuple
        :func:`arm_constants`.

    Returns
    -------
    th1, th2, w1, w2 : float
        State at the end of the step [rad, rad/s].
    """
    q1 = w1 + dt * a1
    q2 = w2 + dt * a2
    b1, b2 = joint_acceleration_sc(ps1, pc1, ps2, pc2, q1, q2, tau1, tau2, fx, fy, C)
    h = 0.5 * dt
    return th1 + h * (w1 + q1), th2 + h * (w2 + q2), w1 + h * (a1 + b1), w2 + h * (a2 + b2)


@njit(cache=True, inline="always")
def regularise(a11, a12, a22, alpha):
    """Eq. 27: if det(A) < α add α − det(A) to A's (2,2) entry (A = J M⁻¹ Jᵀ [1/kg])."""
    det = a11 * a22 - a12 * a12
    if det < alpha:
        a22 = a22 + (alpha - det)
    return a11, a12, a22


@njit(cache=True, inline="always")
def inverse_sym2(m11, m12, m22):
    """Entries (n11, n12, n22) of the inverse of a symmetric 2x2 matrix."""
    idet = 1.0 / (m11 * m22 - m12 * m12)
    return m22 * idet, -m12 * idet, m11 * idet


@njit(cache=True, inline="always")
def project_inverse_inertia(n11, n12, n22, j11, j12, j21, j22):
    """A = J M⁻¹ Jᵀ entries (a11, a12, a22) [1/kg] from M⁻¹ [1/(kg*m^2)] and J [m]."""
    b11 = j11 * n11 + j12 * n12
    b12 = j11 * n12 + j12 * n22
    b21 = j21 * n11 + j22 * n12
    b22 = j21 * n12 + j22 * n22
    return b11 * j11 + b12 * j12, b11 * j21 + b12 * j22, b21 * j21 + b22 * j22


@njit(cache=True)
def mass_matrix(th2, P):
    """Joint inertia M(θ) (depends on θ2 only) [kg*m^2].

    Parameters
    ----------
    th2 : float
        Elbow angle θ2 [rad].
    P : numpy.ndarray
        Arm parameters in :data:`ARM_FIELDS` order [m, kg, kg*m^2, m/s^2].

    Returns
    -------
    m11, m12, m22 : float
        Entries of the symmetric 2x2 matrix [kg*m^2].
    """
    return mass_matrix_sc(math.cos(th2), arm_constants(P))


@njit(cache=True)
def coriolis_torque(th2, w1, w2, P):
    """Coriolis and centrifugal torque C(θ, θ') θ' [N*m] for θ2 [rad], θ' [rad/s]."""
    return coriolis_torque_sc(arm_constants(P)[3] * math.sin(th2), w1, w2)


@njit(cache=True)
def gravity_torque(th1, th2, P):
    """Gravity torque G(θ) = ∂V/∂θ [N*m] for θ [rad]; gravity acts along −y."""
    return gravity_torque_sc(math.cos(th1), math.cos(th1 + th2), arm_constants(P))


@njit(cache=True)
def dkinetic_dtheta(th2, w1, w2, P):
    """∂K/∂θ with K = ½ θ'ᵀ M(θ) θ' [N*m] (the term removed by C_ff, eq. 10)."""
    return dkinetic_dtheta_sc(arm_constants(P)[3] * math.sin(th2), w1, w2)


@njit(cache=True)
def forward_kinematics(th1, th2, P):
    """End-effector position (x, y) [m] for joint angles θ [rad]."""
    return forward_kinematics_sc(math.sin(th1), math.cos(th1), math.sin(th1 + th2),
                                 math.cos(th1 + th2), arm_constants(P))


@njit(cache=True)
def jacobian(th1, th2, P):
    """Translational Jacobian entries (j11, j12, j21, j22) [m/rad], x' = J θ'."""
    return jacobian_sc(math.sin(th1), math.cos(th1), math.sin(th1 + th2),
                       math.cos(th1 + th2), arm_constants(P))


@njit(cache=True)
def inverse_operational_inertia(th1, th2, P, alpha):
    """Regularised M̄⁻¹ = J M⁻¹ Jᵀ (+ eq. 27) entries (a11, a12, a22) [1/kg]."""
    m11, m12, m22 = mass_matrix(th2, P)
    n11, n12, n22 = inverse_sym2(m11, m12, m22)
    j11, j12, j21, j22 = jacobian(th1, th2, P)
    a11, a12, a22 = project_inverse_inertia(n11, n12, n22, j11, j12, j21, j22)
    return regularise(a11, a12, a22, alpha)


@njit(cache=True)
def total_energy(th1, th2, w1, w2, P):
    """Kinetic plus potential energy [J] (V = 0 at y = 0 for each centre of mass)."""
    m11, m12, m22 = mass_matrix(th2, P)
    kin = 0.5 * (m11 * w1 * w1 + 2.0 * m12 * w1 * w2 + m22 * w2 * w2)
    l1, m1, m2, r1, r2, g = P[_L1], P[_M1], P[_M2], P[_R1], P[_R2], P[_G]
    pot = g * (m1 * r1 * math.sin(th1) + m2 * (l1 * math.sin(th1) + r2 * math.sin(th1 + th2)))
    return kin + pot


@njit(cache=True)
def joint_acceleration(th1, th2, w1, w2, tau1, tau2, fx, fy, P):
    """θ'' = M⁻¹ (τ + Jᵀ F_ext − C θ' − G) [rad/s^2] for θ [rad], θ' [rad/s], τ [N*m] and
    F_ext [N]; ``P`` in :data:`ARM_FIELDS` order."""
    return joint_acceleration_sc(math.sin(th1), math.cos(th1), math.sin(th2), math.cos(th2),
                                 w1, w2, tau1, tau2, fx, fy, arm_constants(P))


@njit(cache=True)
def heun_step(th1, th2, w1, w2, a1, a2, tau1, tau2, fx, fy, dt, P):
    """One step of Heun's method with τ, F_ext held (:func:`heun_step_sc` from θ [rad]).

    ``a1, a2`` are the accelerations at the start of the step [rad/s^2] (already computed by
    the caller, so the start-of-step dynamics are evaluated once per step).
    """
    p1 = th1 + dt * w1
    p2 = th2 + dt * w2
    return heun_step_sc(th1, th2, w1, w2, a1, a2, math.sin(p1), math.cos(p1), math.sin(p2),
                        math.cos(p2), tau1, tau2, fx, fy, dt, arm_constants(P))


@njit(cache=True)
def free_energy_history(th1, th2, w1, w2, dt, n, P):
    """Integrate the unforced arm (τ = 0, F_ext = 0) for n Heun steps; energy at each step [J]."""
    out = np.empty(n + 1)
    out[0] = total_energy(th1, th2, w1, w2, P)
    for k in range(n):
        a1, a2 = joint_acceleration(th1, th2, w1, w2, 0.0, 0.0, 0.0, 0.0, P)
        th1, th2, w1, w2 = heun_step(th1, th2, w1, w2, a1, a2, 0.0, 0.0, 0.0, 0.0, dt, P)
        out[k + 1] = total_energy(th1, th2, w1, w2, P)
    return out
