"""The yardstick of ``bench_simulate.py``: the closed loop as one lean compiled function.

Same equations and the same discrete scheme as the simulation core
(:func:`momsafe_cli.sim.kernel.run_closed_loop`: digital controller at dt with zero-order
hold, Heun's method for the arm with τ and F_ext held, the tissue's exact exponential update,
forward Euler for the controller and observer states), but written as a single function with
the arm, controller, observer, path and tissue inlined by hand, nothing recorded and only the
figures the benchmark compares kept: the peak true contact momentum |L_ext| and the final
state.  No divergence or singularity checks either (the benchmark's scenario needs none), so
it is the least work the closed loop can be done in: ``simulate()`` is measured against it.

It reads the same packed parameter vector and segment table as the core (named indices of
:mod:`momsafe_cli.sim.kernel`), so both run exactly the same configuration.
"""

from __future__ import annotations

import math

from numba import njit

from momsafe_cli.robot.arm import ARM_FIELDS
from momsafe_cli.sim import kernel as K

# Positions of the arm's parameters in the packed vector (the kernel reads them as a slice).
_L1, _L2, _M1, _M2, _R1, _R2, _I1, _I2, _G = (K.P_INDEX[n] for n in ARM_FIELDS)
_ADJUST = K.STRATEGY_CODES["adjust"]
_SAFE_STOP = K.STRATEGY_CODES["safe-stop"]


@njit(cache=True, nogil=True)
def lean_closed_loop(P, seg, n, dt):
    """Run n steps of dt [s] of the closed loop packed in ``P`` along the path ``seg``.

    Returns
    -------
    peak_L, x, y, th1, th2, w1, w2 : float
        Peak |L_ext| [N*s]; the final end-effector position [m], joint angles [rad] and
        velocities [rad/s].
    """
    l1, l2, m1, m2 = P[_L1], P[_L2], P[_M1], P[_M2]
    r1, r2, i1, i2, grav = P[_R1], P[_R2], P[_I1], P[_I2], P[_G]
    kpx, kpy, kdx, kdy = P[K.P_KP_X], P[K.P_KP_Y], P[K.P_KD_X], P[K.P_KD_Y]
    k1x, k1y, k2x, k2y = P[K.P_K1_X], P[K.P_K1_Y], P[K.P_K2_X], P[K.P_K2_Y]
    gc, alpha, lix, liy = P[K.P_GC], P[K.P_ALPHA], P[K.P_L_INDEX_X], P[K.P_L_INDEX_Y]
    ga1, ga2, ga3 = P[K.P_TISSUE_GAMMA1], P[K.P_TISSUE_GAMMA2], P[K.P_TISSUE_GAMMA3]
    cd2, cd3 = P[K.P_TISSUE_C2], P[K.P_TISSUE_C3]
    n1, n2, n3 = P[K.P_N1], P[K.P_N2], P[K.P_N3]
    xs = P[K.P_SURFACE_X]
    strategy = int(P[K.P_STRATEGY])
    compensate = P[K.P_COMPENSATOR] != 0.0
    stop_f2 = P[K.P_SAFE_STOP_FORCE] * P[K.P_SAFE_STOP_FORCE]
    stop_from = P[K.P_SAFE_STOP_ARMED_FROM]
    th1, th2 = P[K.P_THETA1_0], P[K.P_THETA2_0]
    w1 = w2 = 0.0
    ia = m1 * r1 * r1 + i1 + m2 * (l1 * l1 + r2 * r2) + i2
    ib = m2 * l1 * r2
    idd = m2 * r2 * r2 + i2
    gk1 = (m1 * r1 + m2 * l1) * grav
    gk2 = m2 * r2 * grav
    nseg = seg.shape[0]
    iseg = 0
    s1, c1, s2, c2 = math.sin(th1), math.cos(th1), math.sin(th2), math.cos(th2)
    x = l1 * c1 + l2 * (c1 * c2 - s1 * s2)
    y = l1 * s1 + l2 * (s1 * c2 + c1 * s2)
    xh, yh = x, y
    ix = iy = iex = iey = xadj = yadj = z1 = z2 = f2 = f3 = lx = ly = 0.0
    dmm = max(0.0, x - xs) * 1000.0
    force = ga1 * dmm ** (n1 + 1.0) if dmm > 0.0 else 0.0
    peak_l = 0.0
    frozen = False
    fzx = fzy = 0.0
    for k in range(n + 1):
        t = k * dt
        s12 = s1 * c2 + c1 * s2
        c12 = c1 * c2 - s1 * s2
        x = l1 * c1 + l2 * c12
        y = l1 * s1 + l2 * s12
        if k > 0:
            d1 = x - xs
            d1 = d1 * 1000.0 if d1 > 0.0 else 0.0
            if d1 > 0.0:
                d0 = max(dmm, 0.0)
                dm = 0.5 * (d0 + d1)
                rate = (d1 - d0) / dt
                f2 = f2 - (cd2 * rate - f2) * math.expm1(-(ga2 * dm ** n2) / cd2 * dt)
                f3 = f3 - (cd3 * rate - f3) * math.expm1(-(ga3 * dm ** n3) / cd3 * dt)
                force = max(ga1 * d1 ** (n1 + 1.0) + f2 + f3, 0.0)
            else:
                force = f2 = f3 = 0.0
            dmm = d1
        j11 = -l1 * s1 - l2 * s12
        j12 = -l2 * s12
        j21 = l1 * c1 + l2 * c12
        j22 = l2 * c12
        # M⁻¹, A = J M⁻¹ Jᵀ, eq. 27, M̄ = A⁻¹
        m11 = ia + 2.0 * ib * c2
        m12 = idd + ib * c2
        idet = 1.0 / (m11 * idd - m12 * m12)
        n11, n12, n22 = idd * idet, -m12 * idet, m11 * idet
        b11 = j11 * n11 + j12 * n12
        b12 = j11 * n12 + j12 * n22
        b21 = j21 * n11 + j22 * n12
        b22 = j21 * n12 + j22 * n22
        a11, a12, a22 = b11 * j11 + b12 * j12, b11 * j21 + b12 * j22, b21 * j21 + b22 * j22
        deta = a11 * a22 - a12 * a12
        if deta < alpha:
            a22 = a22 + (alpha - deta)
        ideta = 1.0 / (a11 * a22 - a12 * a12)
        l11, l12, l22 = a22 * ideta, -a12 * ideta, a11 * ideta
        # observer outputs (eq. 15), adjustment (eq. 18)
        ax, ay = k1x * ix, k1y * iy
        bx, by = k1x * (x - xh), k1y * (y - yh)
        lhx, lhy = l11 * ax + l12 * ay, l12 * ax + l22 * ay
        rax = ray = 0.0
        if strategy == _ADJUST:
            if abs(lhx) > lix:
                rax = -(a11 * lhx + a12 * lhy)
            if abs(lhy) > liy:
                ray = -(a12 * lhx + a22 * lhy)
        # desired path (t only grows: the current segment only moves forward)
        while iseg < nseg and t > seg[iseg, 1]:
            iseg += 1
        vxd = vyd = 0.0
        if frozen:
            xd, yd = fzx, fzy
        elif iseg == nseg:
            xd, yd = seg[nseg - 1, 4], seg[nseg - 1, 5]
        elif t < seg[iseg, 0]:
            if iseg == 0:
                xd, yd = seg[0, 2], seg[0, 3]
            else:
                xd, yd = seg[iseg - 1, 4], seg[iseg - 1, 5]
        else:
            tt = seg[iseg, 1] - seg[iseg, 0]
            tau = (t - seg[iseg, 0]) / tt
            if seg[iseg, 6] == 0.0:
                sv = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
                ds = 30.0 * tau * tau * (1.0 - 2.0 * tau + tau * tau) / tt
            else:
                sv = tau
                ds = 1.0 / tt
            dx = seg[iseg, 4] - seg[iseg, 2]
            dy = seg[iseg, 5] - seg[iseg, 3]
            xd, yd, vxd, vyd = seg[iseg, 2] + sv * dx, seg[iseg, 3] + sv * dy, ds * dx, ds * dy
        # momentum controller, pseudo-derivative, C_ff (eqs. 2-10, 19, 20, 26)
        ex = xd - xadj - x
        ey = yd - yadj - y
        vrx = vxd - rax + kdx * ex + kpx * iex
        vry = vyd - ray + kdy * ey + kpy * iey
        px = l11 * vrx + l12 * vry
        py = l12 * vrx + l22 * vry
        if compensate:
            px -= lhx
            py -= lhy
        u1 = j11 * px + j21 * py
        u2 = j12 * px + j22 * py
        if k == 0:
            z1, z2 = u1, u2
        tr1 = gc * (u1 - z1)
        tr2 = gc * (u2 - z2)
        h = ib * s2
        gr2 = gk2 * c12
        gr1 = gk1 * c1 + gr2
        tau1 = tr1 + gr1
        tau2 = tr2 + h * w1 * (w1 + w2) + gr2
        fx = -force
        ll = lx * lx + ly * ly
        peak_l = max(peak_l, ll)
        if k == n:
            break
        if strategy == _SAFE_STOP and not frozen and t >= stop_from:
            fhx, fhy = l11 * bx + l12 * by, l12 * bx + l22 * by
            if fhx * fhx + fhy * fhy > stop_f2:
                frozen = True
                fzx, fzy = x, y
        # Heun's method, τ and F_ext held over the step
        rr1 = tau1 + j11 * fx + h * w2 * (2.0 * w1 + w2) - gr1
        rr2 = tau2 + j12 * fx - h * w1 * w1 - gr2
        acc1 = n11 * rr1 + n12 * rr2
        acc2 = n12 * rr1 + n22 * rr2
        q1 = w1 + dt * acc1
        q2 = w2 + dt * acc2
        pt1 = th1 + dt * w1
        pt2 = th2 + dt * w2
        ps1, pc1, ps2, pc2 = math.sin(pt1), math.cos(pt1), math.sin(pt2), math.cos(pt2)
        ps12 = ps1 * pc2 + pc1 * ps2
        pc12 = pc1 * pc2 - ps1 * ps2
        pm11 = ia + 2.0 * ib * pc2
        pm12 = idd + ib * pc2
        ph = ib * ps2
        pg2 = gk2 * pc12
        pg1 = gk1 * pc1 + pg2
        pr1 = tau1 + (-l1 * ps1 - l2 * ps12) * fx + ph * q2 * (2.0 * q1 + q2) - pg1
        pr2 = tau2 + (-l2 * ps12) * fx - ph * q1 * q1 - pg2
        pidet = 1.0 / (pm11 * idd - pm12 * pm12)
        pb1 = (idd * pr1 - pm12 * pr2) * pidet
        pb2 = (pm11 * pr2 - pm12 * pr1) * pidet
        th1 = th1 + 0.5 * dt * (w1 + q1)
        th2 = th2 + 0.5 * dt * (w2 + q2)
        w1 = w1 + 0.5 * dt * (acc1 + pb1)
        w2 = w2 + 0.5 * dt * (acc2 + pb2)
        # observer (eqs. 13, 14) and the controller's states, forward Euler
        vcx = a11 * px + a12 * py
        vcy = a12 * px + a22 * py
        xtx, xty = x - xh, y - yh
        xh += dt * (vcx + k2x * xtx + k1x * ix)
        yh += dt * (vcy + k2y * xty + k1y * iy)
        ix += dt * xtx
        iy += dt * xty
        z1 += dt * tr1
        z2 += dt * tr2
        iex += dt * ex
        iey += dt * ey
        xadj += dt * rax
        yadj += dt * ray
        lx += dt * fx
        s1, c1, s2, c2 = math.sin(th1), math.cos(th1), math.sin(th2), math.cos(th2)
    return math.sqrt(peak_l), x, y, th1, th2, w1, w2


# The packed layout's positions are compiled in as constants: recompile when it changes.
K._stamp_with_dependencies(lean_closed_loop, (K, *K._dependencies()))


def run_lean(config):
    """:func:`lean_closed_loop` of a :class:`~momsafe_cli.sim.SimConfig` (same inputs as the
    core)."""
    return lean_closed_loop(config.packed(), config.scenario.segment_array(), config.n_steps,
                            config.dt)


__all__ = ["lean_closed_loop", "run_lean"]
