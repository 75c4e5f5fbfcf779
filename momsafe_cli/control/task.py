"""Operational-space quantities of an n-joint arm with an m-axis task (docs/model.md §11.1–11.3).

The task is the tool point's position: m = 3 for a spatial arm, m = 2 for the planar 2R (the
first two rows of its 3 × n Jacobian).  With M = L Lᵀ the joint inertia's Cholesky factor
(:func:`momsafe_cli.robot.chain.cholesky`) and J the task Jacobian (m, n)::

    A   = J M⁻¹ Jᵀ = Yᵀ Y,   Y = L⁻¹ Jᵀ               (the inverse operational inertia)
    A_r = regularise_task(A)                           (eq. 27, or its eigenvalue floor)
    M̄   = A_r⁻¹                                        (operational-space inertia)
    N τ0 = τ0 − Jᵀ A⁺ J M⁻¹ τ0                          (dynamically consistent null space)

Every function is ``@njit(cache=True, nogil=True)`` and writes into caller-owned buffers: a
workspace from :func:`make_task_workspace`, allocated once, holds the scratch, so nothing is
allocated per step.  The kernel of :mod:`momsafe_cli.sim.kernel` runs the closed-form 2R;
these are the blocks of the n-joint loop.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from momsafe_cli.errors import ParameterError
from momsafe_cli.robot.chain import cholesky, cholesky_solve

#: :func:`regularise_task` modes: the paper's eq. 27 (lift the last diagonal entry by α − det
#: when det(A) < α) and the eigenvalue floor (every eigenvalue of A raised to at least μ).
REG_EQ27 = 0
REG_FLOOR = 1
REG_MODES = {"eq27": REG_EQ27, "floor": REG_FLOOR}



def default_regularisation(m: int) -> int:
    """The regularisation a task of m axes uses by default (docs/model.md §11.1): the paper's
    eq. 27 for the planar 2-axis task (its results are the paper's), the eigenvalue floor for
    any other size (eq. 27 is not invariant under rotations of the task frame)."""
    return REG_EQ27 if m == 2 else REG_FLOOR


#: Default eigenvalue floor μ of A = J M⁻¹ Jᵀ [1/kg]: M̄ never exceeds 1/μ = 50 kg along any
#: direction (docs/model.md §11.1).
TASK_FLOOR = 0.02

#: Relative size below which an eigenvalue of A counts as zero in the pseudo-inverse A⁺ of
#: the null-space projector [-] (rounding of A's entries is ~1e-16 of its largest eigenvalue).
PINV_RTOL = 1e-12

#: Conditioning test of :func:`sym_inverse`: det(A) must exceed this times (Σ A_ii²)^(m/2)
#: (for m = 2 the 2R loop's det > 1e-12 (a11² + a22²)) [-].
SINGULAR_RTOL = 1e-12


def make_task_workspace(n: int, m: int) -> tuple:
    """Scratch buffers of the task-space blocks for n joints and m task axes (allocated once).

    Returns
    -------
    tw : tuple of numpy.ndarray
        ``(Y, X, A, B, V, w, Lm, um, vm, un, vn, G)``: Y = L⁻¹Jᵀ (n, m) [kg^-½];
        X = M⁻¹Jᵀ (n, m) [rad/(kg*m)]; A = J M⁻¹ Jᵀ (m, m) [1/kg]; B, V (m, m) and w (m,)
        the eigen solver's scratch, eigenvectors and eigenvalues; Lm (m, m) a Cholesky
        factor; um, vm (m,) and un, vn (n,) vectors; G = J Jᵀ (m, m) [m^2] of the
        end-effector maps.  Y, X and A hold the pose's values from
        :func:`operational_inertia` until the next call of it (the end-effector maps and
        :func:`null_space_torque` leave them alone); the rest is scratch of each call.
    """
    return (np.zeros((n, m)), np.zeros((n, m)), np.zeros((m, m)), np.zeros((m, m)),
            np.zeros((m, m)), np.zeros(m), np.zeros((m, m)), np.zeros(m), np.zeros(m),
            np.zeros(n), np.zeros(n), np.zeros((m, m)))


# Small dense algebra ------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def jacobian_apply(J, qd, out):
    """ẋ = J q̇ [m/s] for J (m, n) [m/rad] and q̇ (n,) [rad/s] into ``out`` (m,)."""
    for r in range(J.shape[0]):
        s = 0.0
        for c in range(J.shape[1]):
            s += J[r, c] * qd[c]
        out[r] = s


@njit(cache=True, nogil=True)
def jacobian_transpose_apply(J, f, out):
    """Jᵀ f into ``out`` (n,): the joint torque [N*m] of a task force f (m,) [N] (or the joint
    momentum [N*m*s] of a task momentum [N*s]) for J (m, n) [m/rad]."""
    for c in range(J.shape[1]):
        s = 0.0
        for r in range(J.shape[0]):
            s += J[r, c] * f[r]
        out[c] = s


@njit(cache=True, nogil=True)
def sym_apply(A, v, out):
    """out = A v for a square A (k, k) and v (k,) (``out`` must not be ``v``)."""
    k = A.shape[0]
    for r in range(k):
        s = 0.0
        for c in range(k):
            s += A[r, c] * v[c]
        out[r] = s


@njit(cache=True, nogil=True)
def sym_eigen(A, w, V, B):
    """Eigenvalues w (k,) and orthonormal eigenvectors V (columns, (k, k)) of a symmetric A
    (k, k) by cyclic Jacobi rotations; B (k, k) is scratch.  For the task's k ≤ 3 a few
    sweeps reach rounding (the off-diagonal mass below 1e-32 of the diagonal's).

    Returns
    -------
    sweeps : int
        Sweeps used (at most 60).
    """
    k = A.shape[0]
    for r in range(k):
        for c in range(k):
            B[r, c] = 0.5 * (A[r, c] + A[c, r])
            V[r, c] = 1.0 if r == c else 0.0
    sweeps = 0
    while sweeps < 60:
        off = 0.0
        diag = 0.0
        for r in range(k):
            diag += B[r, r] * B[r, r]
            for c in range(r + 1, k):
                off += B[r, c] * B[r, c]
        if off <= 1e-32 * diag or off == 0.0:
            break
        sweeps += 1
        for p in range(k - 1):
            for q in range(p + 1, k):
                apq = B[p, q]
                if apq == 0.0:
                    continue
                theta = (B[q, q] - B[p, p]) / (2.0 * apq)
                if abs(theta) > 1e150:
                    t = 0.5 / theta
                else:
                    t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                    if theta < 0.0:
                        t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for r in range(k):                    # B ← B P
                    brp = B[r, p]
                    brq = B[r, q]
                    B[r, p] = c * brp - s * brq
                    B[r, q] = s * brp + c * brq
                for r in range(k):                    # B ← Pᵀ B
                    bpr = B[p, r]
                    bqr = B[q, r]
                    B[p, r] = c * bpr - s * bqr
                    B[q, r] = s * bpr + c * bqr
                B[p, q] = 0.0
                B[q, p] = 0.0
                for r in range(k):                    # V ← V P
                    vrp = V[r, p]
                    vrq = V[r, q]
                    V[r, p] = c * vrp - s * vrq
                    V[r, q] = s * vrp + c * vrq
    for r in range(k):
        w[r] = B[r, r]
    return sweeps


@njit(cache=True, nogil=True)
def sym_inverse(A, out, L):
    """out = A⁻¹ of a symmetric positive definite A (k, k) by its Cholesky factor (L (k, k)
    scratch).

    Returns
    -------
    ok : bool
        False if A is not positive definite or det(A) ≤ :data:`SINGULAR_RTOL` (Σ A_ii²)^(k/2)
        (numerically singular: for k = 2 the 2R loop's test det > 1e-12 (a11² + a22²));
        ``out`` is then undefined.
    """
    k = A.shape[0]
    if not cholesky(A, L):
        return False
    det = 1.0
    d2 = 0.0
    for i in range(k):
        det *= L[i, i] * L[i, i]
        d2 += A[i, i] * A[i, i]
    if not det > SINGULAR_RTOL * d2 ** (0.5 * k):
        return False
    for c in range(k):                                # column c of A⁻¹: solve L Lᵀ x = e_c
        for r in range(k):
            s = 1.0 if r == c else 0.0
            for j in range(r):
                s -= L[r, j] * out[j, c]
            out[r, c] = s / L[r, r]
        for r in range(k - 1, -1, -1):
            s = out[r, c]
            for j in range(r + 1, k):
                s -= L[j, r] * out[j, c]
            out[r, c] = s / L[r, r]
    return True


# Operational-space inertia (docs/model.md §11.1) ------------------------------------------


@njit(cache=True, nogil=True)
def inverse_task_inertia(L, J, Y, X, A):
    """A = J M⁻¹ Jᵀ [1/kg] (and the factors the other blocks reuse) from M's Cholesky factor.

    Parameters
    ----------
    L : numpy.ndarray
        Lower Cholesky factor of M(q) (n, n) [kg^½*m/rad]
        (:func:`~momsafe_cli.robot.chain.cholesky`).
    J : numpy.ndarray
        Task Jacobian (m, n) [m/rad].
    Y : numpy.ndarray
        Output L⁻¹ Jᵀ (n, m) [kg^-½].
    X : numpy.ndarray
        Output M⁻¹ Jᵀ (n, m) [rad/(kg*m)] (Xᵀ = J M⁻¹: the joint acceleration's task map).
    A : numpy.ndarray
        Output Yᵀ Y = J M⁻¹ Jᵀ (m, m) [1/kg], symmetric positive semi-definite by construction.
    """
    n = L.shape[0]
    m = J.shape[0]
    for c in range(m):
        for i in range(n):                            # forward: L y = J[c]ᵀ
            s = J[c, i]
            for k in range(i):
                s -= L[i, k] * Y[k, c]
            Y[i, c] = s / L[i, i]
        for i in range(n - 1, -1, -1):                # back: Lᵀ x = y
            s = Y[i, c]
            for k in range(i + 1, n):
                s -= L[k, i] * X[k, c]
            X[i, c] = s / L[i, i]
    for r in range(m):
        for c in range(r, m):
            s = 0.0
            for i in range(n):
                s += Y[i, r] * Y[i, c]
            A[r, c] = s
            A[c, r] = s


@njit(cache=True, nogil=True)
def regularise_task(A, mode, alpha, floor, Ar, tw):
    """Singularity-robust A_r of A = J M⁻¹ Jᵀ: eq. 27 or its eigenvalue floor (§11.1).

    Parameters
    ----------
    A : numpy.ndarray
        J M⁻¹ Jᵀ (m, m) [1/kg].
    mode : int
        :data:`REG_EQ27`: if det(A) < α add α − det(A) to the last diagonal entry (for m = 2
        the paper's eq. 27 letter for letter, the (2, 2) entry); :data:`REG_FLOOR`: every
        eigenvalue λ of A raised to max(λ, μ), A_r = A + Σ max(0, μ − λ_i) u_i u_iᵀ.
    alpha : float
        α of eq. 27 [1/kg^m] (the paper's 0.0645 1/kg² for m = 2); used by REG_EQ27.
    floor : float
        μ [1/kg] (M̄ ≤ 1/μ along every direction); used by REG_FLOOR.
    Ar : numpy.ndarray
        Output (m, m) [1/kg] (may be ``A``).
    tw : tuple
        :func:`make_task_workspace` buffers (B, V, w, Lm).

    Returns
    -------
    lifted : bool
        Whether the regularisation changed A.
    """
    m = A.shape[0]
    B, V, w, Lm = tw[3], tw[4], tw[5], tw[6]
    if mode == REG_EQ27:
        for r in range(m):
            for c in range(m):
                Ar[r, c] = A[r, c]
        if m == 1:
            det = A[0, 0]
        elif m == 2:
            det = A[0, 0] * A[1, 1] - A[0, 1] * A[0, 1]
        else:
            det = _det_sym(A, Lm)
        if det < alpha:
            Ar[m - 1, m - 1] = A[m - 1, m - 1] + (alpha - det)
            return True
        return False
    for r in range(m):                                # λ_min(A) > μ iff A − μ I has a
        for c in range(m):                            # Cholesky factor: then A_r = A and
            B[r, c] = A[r, c] - (floor if r == c else 0.0)    # no eigen-decomposition
    if cholesky(B, Lm):
        for r in range(m):
            for c in range(m):
                Ar[r, c] = A[r, c]
        return False
    sym_eigen(A, w, V, B)
    lifted = False
    for i in range(m):
        if w[i] < floor:
            lifted = True
    if not lifted:
        for r in range(m):
            for c in range(m):
                Ar[r, c] = A[r, c]
        return False
    for r in range(m):
        for c in range(r, m):
            s = A[r, c]
            for i in range(m):
                if w[i] < floor:
                    s += (floor - w[i]) * V[r, i] * V[c, i]
            Ar[r, c] = s
            Ar[c, r] = s
    return True


@njit(cache=True, nogil=True)
def _det_sym(A, T):
    """det of a symmetric (k, k) A by Gaussian elimination without pivoting in T (for the
    positive semi-definite A of eq. 27 with k ≥ 3; a zero pivot gives 0)."""
    k = A.shape[0]
    for r in range(k):
        for c in range(k):
            T[r, c] = A[r, c]
    det = 1.0
    for j in range(k):
        piv = T[j, j]
        if piv == 0.0:
            return 0.0
        det *= piv
        for i in range(j + 1, k):
            f = T[i, j] / piv
            for c in range(j, k):
                T[i, c] -= f * T[j, c]
    return det


@njit(cache=True, nogil=True)
def operational_inertia(L, J, mode, alpha, floor, Ar, Mbar, tw):
    """M̄ = A_r⁻¹ [kg], A_r the regularised J M⁻¹ Jᵀ (:func:`regularise_task`).

    Parameters
    ----------
    L : numpy.ndarray
        Cholesky factor of M(q) (n, n) [kg^½*m/rad].
    J : numpy.ndarray
        Task Jacobian (m, n) [m/rad].
    mode, alpha, floor
        As :func:`regularise_task` (-, [1/kg^m], [1/kg]).
    Ar : numpy.ndarray
        Output A_r (m, m) [1/kg]: the M̄⁻¹ the observer's input and eq. 18 use (§4).
    Mbar : numpy.ndarray
        Output M̄ (m, m) [kg].
    tw : tuple
        :func:`make_task_workspace` buffers; leaves Y, X, A (unregularised) there for
        :func:`null_space_torque`.

    Returns
    -------
    ok : bool
        False where A_r is numerically singular (:func:`sym_inverse`): the loop stops there.
    lifted : bool
        Whether the regularisation changed A (if not, M̄ is the exact (J M⁻¹ Jᵀ)⁻¹).
    """
    Y, X, A, Lm = tw[0], tw[1], tw[2], tw[6]
    inverse_task_inertia(L, J, Y, X, A)
    lifted = regularise_task(A, mode, alpha, floor, Ar, tw)
    return sym_inverse(Ar, Mbar, Lm), lifted


# Null-space posture (docs/model.md §11.2) --------------------------------------------------


@njit(cache=True, nogil=True)
def posture_torque(q, qd, q0, kq, dq, out):
    """Joint-space PD towards the rest posture: τ0 = K_q (q0 − q) − D_q q̇ [N*m].

    Parameters
    ----------
    q, qd : numpy.ndarray
        Joint positions [rad] and velocities [rad/s], shape (n,).
    q0 : numpy.ndarray
        Rest posture [rad], shape (n,).
    kq : numpy.ndarray
        Diagonal stiffness K_q [N*m/rad], shape (n,) (:func:`posture_gains`).
    dq : numpy.ndarray
        Diagonal damping D_q [N*m*s/rad], shape (n,).
    out : numpy.ndarray
        Output τ0 (n,) [N*m].
    """
    for i in range(q.shape[0]):
        out[i] = kq[i] * (q0[i] - q[i]) - dq[i] * qd[i]


@njit(cache=True, nogil=True)
def null_space_torque(J, Mbar, lifted, tau0, out, tw):
    """N τ0 = (I − Jᵀ J̄ᵀ) τ0, J̄ = M⁻¹ Jᵀ M̄: the part of τ0 that accelerates no task axis.

    J̄ᵀ τ0 = M̄ J M⁻¹ τ0 with the *exact* M̄ = (J M⁻¹ Jᵀ)⁻¹: the ``Mbar`` of
    :func:`operational_inertia` where it did not regularise (``lifted`` False), else A⁺, the
    pseudo-inverse of the unregularised A (eigenvalues below :data:`PINV_RTOL` of the largest
    count as zero).  So J M⁻¹ N τ0 = 0 to rounding at every pose; the regularised M̄ would
    leak (I − A M̄_r) J M⁻¹ τ0 into the task near a singularity.  Jᵀ A⁺ J M⁻¹ = M^½ P M^-½
    with P an orthogonal projection, so the projected torque stays bounded by
    (1 + √cond(M)) |τ0| at singular poses too (§11.2).

    Parameters
    ----------
    J : numpy.ndarray
        Task Jacobian (m, n) [m/rad].
    Mbar : numpy.ndarray
        M̄ (m, m) [kg] from :func:`operational_inertia` at this pose.
    lifted : bool
        Its second return value.
    tau0 : numpy.ndarray
        Joint torque to project (n,) [N*m] (:func:`posture_torque`).
    out : numpy.ndarray
        Output N τ0 (n,) [N*m] (may not be ``tau0``).
    tw : tuple
        Workspace after :func:`operational_inertia` at this pose (X = M⁻¹ Jᵀ and A).
    """
    X, A, B, V, w, um, vm = tw[1], tw[2], tw[3], tw[4], tw[5], tw[7], tw[8]
    n = J.shape[1]
    m = J.shape[0]
    for r in range(m):                                # um = J M⁻¹ τ0 = Xᵀ τ0
        s = 0.0
        for i in range(n):
            s += X[i, r] * tau0[i]
        um[r] = s
    if not lifted:
        sym_apply(Mbar, um, vm)
    else:
        sym_eigen(A, w, V, B)
        top = 0.0
        for i in range(m):
            top = max(top, w[i])
        for r in range(m):
            vm[r] = 0.0
        for i in range(m):                            # vm = A⁺ um
            if w[i] > PINV_RTOL * top:
                s = 0.0
                for r in range(m):
                    s += V[r, i] * um[r]
                s /= w[i]
                for r in range(m):
                    vm[r] += s * V[r, i]
    for c in range(n):
        s = tau0[c]
        for r in range(m):
            s -= J[r, c] * vm[r]
        out[c] = s


def posture_gains(M0, omega: float = 10.0, zeta: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal posture gains from the joint inertia at the rest posture (§11.2).

    K_q,i = ω² M_ii(q0), D_q,i = 2 ζ ω M_ii(q0): each joint alone a mass-spring-damper of
    natural frequency ω and damping ratio ζ, whatever the robot's size.

    Parameters
    ----------
    M0 : array_like
        M(q0) (n, n) [kg*m^2].
    omega : float
        Natural frequency ω [rad/s], > 0.
    zeta : float
        Damping ratio ζ [-], >= 0.

    Returns
    -------
    kq, dq : numpy.ndarray
        K_q [N*m/rad] and D_q [N*m*s/rad], shape (n,).
    """
    if not (math.isfinite(omega) and omega > 0):
        raise ParameterError(f"posture frequency omega must be finite and > 0 [rad/s], "
                             f"got {omega!r}")
    if not (math.isfinite(zeta) and zeta >= 0):
        raise ParameterError(f"posture damping ratio zeta must be finite and >= 0 [-], "
                             f"got {zeta!r}")
    d = np.diag(np.asarray(M0, dtype=float)).copy()
    return omega * omega * d, 2.0 * zeta * omega * d


# End-effector equivalents of joint vectors (docs/model.md §9.1, §11.4) ---------------------


@njit(cache=True, nogil=True)
def floored_transpose_solve(J, lam, v, out, tw):
    """f = (J Jᵀ)_λ⁻¹ J v [N or N*s]: the task equivalent of a joint vector v, with the
    singular values of J floored at λ (the n-joint form of
    :func:`momsafe_cli.control.residual.floored_transpose_solve`).

    (J Jᵀ)_λ is J Jᵀ with every eigenvalue σ² raised to at least λ².  Where σ_min(J) ≥ λ, f is
    the least-squares solution of Jᵀ f = v (J⁻ᵀ v for a square J).

    Parameters
    ----------
    J : numpy.ndarray
        Task Jacobian (m, n) [m/rad].
    lam : float
        Floor λ [m], > 0.
    v : numpy.ndarray
        Joint vector (n,): a torque [N*m] or an impulse [N*m*s].
    out : numpy.ndarray
        Output f (m,).
    tw : tuple
        :func:`make_task_workspace` buffers (its scratch G, B, V, w, um).
    """
    A, B, V, w, um = tw[11], tw[3], tw[4], tw[5], tw[7]
    m = J.shape[0]
    n = J.shape[1]
    for r in range(m):
        s = 0.0
        for i in range(n):
            s += J[r, i] * v[i]
        um[r] = s
        for c in range(r, m):
            t = 0.0
            for i in range(n):
                t += J[r, i] * J[c, i]
            A[r, c] = t
            A[c, r] = t
    sym_eigen(A, w, V, B)
    fl = lam * lam
    for r in range(m):
        out[r] = 0.0
    for i in range(m):
        s = 0.0
        for r in range(m):
            s += V[r, i] * um[r]
        s /= max(w[i], fl)
        for r in range(m):
            out[r] += s * V[r, i]


@njit(cache=True, nogil=True)
def inverse_transpose_bound(J, lam, tw):
    """1 / max(σ_min(J), λ) [1/m]: the largest task force (momentum) a unit joint torque
    (impulse) can stand for in any direction (the n-joint form of
    :func:`momsafe_cli.control.residual.inverse_transpose_bound`); σ_min(J)² is the smallest
    eigenvalue of J Jᵀ, floored at λ [m]."""
    A, B, V, w = tw[11], tw[3], tw[4], tw[5]
    m = J.shape[0]
    n = J.shape[1]
    for r in range(m):
        for c in range(r, m):
            t = 0.0
            for i in range(n):
                t += J[r, i] * J[c, i]
            A[r, c] = t
            A[c, r] = t
    sym_eigen(A, w, V, B)
    low = w[0]
    for i in range(1, m):
        low = min(low, w[i])
    return 1.0 / max(math.sqrt(max(low, 0.0)), lam)


# Reflected mass at a contact (docs/model.md §11.5) -----------------------------------------


@njit(cache=True, nogil=True)
def effective_mass(L, Jc, nrm, un, vn):
    """m_R = 1 / (nᵀ J_c M⁻¹ J_cᵀ n) [kg]: the robot's reflected mass along the unit normal n
    at a contact point (ISO/TS 15066 transient contact; the 1-axis operational inertia).

    Parameters
    ----------
    L : numpy.ndarray
        Cholesky factor of M(q) (n, n) [kg^½*m/rad].
    Jc : numpy.ndarray
        Translational Jacobian of the contact point (3, n) [m/rad]
        (:func:`momsafe_cli.robot.chain.point_jacobian`).
    nrm : numpy.ndarray
        Unit contact normal (3,) [-].
    un, vn : numpy.ndarray
        Scratch (n,).

    Returns
    -------
    m_R : float
        [kg]; inf where J_cᵀ n = 0 (the normal is not reachable by the joints: the contact
        feels the robot as rigidly fixed).
    """
    jacobian_transpose_apply(Jc, nrm, un)
    cholesky_solve(L, un, vn)
    s = 0.0
    for i in range(un.shape[0]):
        s += un[i] * vn[i]
    if s <= 0.0:
        return math.inf
    return 1.0 / s
