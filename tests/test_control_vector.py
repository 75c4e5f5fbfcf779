"""The vector blocks (control/vector.py; docs/model.md §11.4) against the 2R's scalar blocks,
called as the oracle, on random inputs (n = m = 2), and their n-joint forms against NumPy."""

import numpy as np
import pytest

from momsafe_cli.control import adjustment, bounded, controller, observer, residual, vector

TOL = 1e-12
TRIALS = 300


def _close(got, ref):
    got = np.atleast_1d(np.asarray(got, dtype=float))
    ref = np.atleast_1d(np.asarray(ref, dtype=float))
    assert np.abs(got - ref).max() <= TOL * max(1.0, np.abs(ref).max()), (got, ref)


def _sym(rng, k, scale=1.0):
    G = rng.normal(size=(k, k)) * scale
    return G @ G.T + 0.1 * scale * scale * np.eye(k)


@pytest.fixture
def rng(request):
    return np.random.default_rng(abs(hash(request.node.name)) % 2**32)


def _vec(rng, scale=1.0, k=2):
    return rng.normal(size=k) * scale * 10.0 ** rng.uniform(-2, 2)


def test_controller_blocks(rng):
    e, v, p, t, tau = (np.empty(2) for _ in range(5))
    for _ in range(TRIALS):
        xd, xa, x = _vec(rng), _vec(rng), _vec(rng)
        vector.tracking_error(xd, xa, x, e)
        _close(e, controller.tracking_error(xd[0], xd[1], xa[0], xa[1], x[0], x[1]))
        vd, va, ie = _vec(rng), _vec(rng), _vec(rng)
        kd, kp = rng.uniform(1, 100, 2), rng.uniform(1, 2000, 2)
        vector.reference_velocity(vd, va, e, ie, kd, kp, v)
        _close(v, controller.reference_velocity(vd[0], vd[1], va[0], va[1], e[0], e[1], ie[0],
                                                ie[1], kd[0], kd[1], kp[0], kp[1]))
        Mb = _sym(rng, 2, 3.0)
        lh = _vec(rng)
        for comp in (True, False):
            vector.momentum_reference(Mb, v, lh, comp, p)
            _close(p, controller.momentum_reference(Mb[0, 0], Mb[0, 1], Mb[1, 1], v[0], v[1],
                                                    lh[0], lh[1], comp))
        u, z = _vec(rng), _vec(rng)
        gc = rng.uniform(10, 1000)
        vector.pseudo_derivative(u, z, gc, t)
        _close(t, controller.pseudo_derivative(u[0], u[1], z[0], z[1], gc))
        dk, g = _vec(rng), _vec(rng)
        vector.compensator_torque(t, dk, g, tau)
        _close(tau, controller.compensator_torque(t[0], t[1], dk[0], dk[1], g[0], g[1]))


def test_observer_blocks(rng):
    lh, fh, dxh, dix = (np.empty(2) for _ in range(4))
    for _ in range(TRIALS):
        Mb = _sym(rng, 2, 3.0)
        Ar = np.linalg.inv(Mb)
        x, xh, ix, p = _vec(rng), _vec(rng), _vec(rng), _vec(rng)
        k1, k2 = rng.uniform(1, 1000, 2), rng.uniform(1, 100, 2)
        vector.observer_outputs(Mb, x, xh, ix, k1, lh, fh)
        _close(np.r_[lh, fh], observer.observer_outputs(Mb[0, 0], Mb[0, 1], Mb[1, 1], x[0],
                                                         x[1], xh[0], xh[1], ix[0], ix[1],
                                                         k1[0], k1[1]))
        vector.observer_rates(Ar, p, x, xh, ix, k1, k2, dxh, dix)
        _close(np.r_[dxh, dix], observer.observer_rates(Ar[0, 0], Ar[0, 1], Ar[1, 1], p[0],
                                                         p[1], x[0], x[1], xh[0], xh[1],
                                                         ix[0], ix[1], k1[0], k1[1], k2[0],
                                                         k2[1]))


def test_adjustment_block(rng):
    rate = np.empty(2)
    engaged_seen = {True: 0, False: 0}
    for _ in range(TRIALS):
        Ar = _sym(rng, 2, 0.5)
        lh = _vec(rng, 5.0)
        li = rng.uniform(0.5, 20, 2)
        eng = vector.adjustment_rate(Ar, lh, li, rate)
        rx, ry, eref = adjustment.adjustment_rate(Ar[0, 0], Ar[0, 1], Ar[1, 1], lh[0], lh[1],
                                                  li[0], li[1])
        _close(rate, (rx, ry))
        assert eng == eref
        engaged_seen[eng] += 1
    assert min(engaged_seen.values()) > 10


def test_residual_blocks(rng):
    p, r, out, h = (np.empty(2) for _ in range(4))
    seen = set()
    for _ in range(TRIALS):
        M = _sym(rng, 2)
        qd = _vec(rng)
        vector.generalized_momentum(M, qd, p)
        _close(p, residual.generalized_momentum(M[0, 0], M[0, 1], M[1, 1], qd[0], qd[1]))
        p0, i, ko = _vec(rng), _vec(rng), rng.uniform(10, 500, 2)
        vector.residual_output(p, p0, i, ko, r)
        _close(r, residual.residual_output(p[0], p[1], p0[0], p0[1], i[0], i[1], ko[0], ko[1]))
        tau, dk, g = _vec(rng), _vec(rng), _vec(rng)
        vector.residual_rate(tau, dk, g, r, out)
        _close(out, residual.residual_rate(tau[0], tau[1], dk[0], dk[1], g[0], g[1], r[0],
                                           r[1]))
        tf = _vec(rng)
        vector.torque_filter_rate(tf, tau, ko, out)
        _close(out, residual.torque_filter_rate(tf[0], tf[1], tau[0], tau[1], ko[0], ko[1]))
        on = rng.uniform(0.2, 1.0)
        off = on * rng.uniform(0.1, 0.9)
        rs = _vec(rng, 0.3)
        _close(vector.fit_weight(rs, on, off), residual.fit_weight(rs[0], rs[1], on, off))
        s1, s2, win = rng.normal(), rng.uniform(0, 3), rng.uniform(0.5, 5)
        _close(vector.model_scale_rates(s1, s2, r, tf, win),
               residual.model_scale_rates(s1, s2, r[0], r[1], tf[0], tf[1], win))
        eps = rng.uniform(-0.2, 0.2)
        vector.compensated_residual(r, eps, tf, out)
        _close(out, r - eps * tf)
        for det in (True, False):
            got = vector.contact_monitor(det, rs, on, off)
            assert got == residual.contact_monitor(det, rs[0], rs[1], on, off)
            seen.add((det, got))
            hh = _vec(rng)
            vector.lag_free_impulse(hh, rs, ko, det, h)
            _close(h, residual.lag_free_impulse(hh[0], hh[1], rs[0], rs[1], ko[0], ko[1], det))
    assert len(seen) == 4                 # every branch of the hysteresis exercised


def test_bounded_blocks(rng):
    out, w = np.empty(2), np.empty(2)
    for _ in range(TRIALS):
        h, r = _vec(rng), _vec(rng)
        gain, depth = rng.uniform(1, 60), rng.uniform(0, 0.05)
        reac, speed = rng.uniform(0.001, 0.05), rng.uniform(0.05, 0.5)
        _close(vector.momentum_bound(gain, h, r, depth, reac, speed),
               bounded.momentum_bound(gain, h[0], h[1], r[0], r[1], depth, reac, speed))
        ie, e = _vec(rng), _vec(rng)
        kd, kp = rng.uniform(1, 100, 2), rng.uniform(1, 2000, 2)
        vector.integral_handover(ie, e, kd, kp, out)
        _close(out, bounded.integral_handover(ie[0], ie[1], e[0], e[1], kd[0], kd[1], kp[0],
                                              kp[1]))
        v = _vec(rng, 0.01)
        f = _vec(rng) if rng.random() < 0.9 else np.zeros(2)
        vector.retreat_direction(v, f, w)
        _close(w, bounded.retreat_direction(v[0], v[1], f[0], f[1]))
        x, xq = _vec(rng, 0.1), _vec(rng, 0.1)
        cl, cap = rng.uniform(0, 0.05), rng.uniform(0.01, 0.3)
        _close(vector.retreat_length(x, xq, w, cl, cap),
               bounded.retreat_length(x[0], x[1], xq[0], xq[1], w[0], w[1], cl, cap))


def test_n_joint_forms_against_numpy(rng):
    """n = 7 joints, m = 3 axes: the same blocks against their NumPy formulas."""
    n, m = 7, 3
    for _ in range(50):
        Mb, M = _sym(rng, m, 2.0), _sym(rng, n)
        Ar = np.linalg.inv(Mb)
        v, lh, x, xh, ix = (_vec(rng, k=m) for _ in range(5))
        k1, k2 = rng.uniform(1, 1000, m), rng.uniform(1, 100, m)
        p = np.empty(m)
        vector.momentum_reference(Mb, v, lh, True, p)
        assert np.allclose(p, Mb @ v - lh, rtol=TOL, atol=TOL)
        a, b = np.empty(m), np.empty(m)
        vector.observer_outputs(Mb, x, xh, ix, k1, a, b)
        assert np.allclose(a, Mb @ (k1 * ix), rtol=TOL, atol=TOL)
        assert np.allclose(b, Mb @ (k1 * (x - xh)), rtol=TOL, atol=TOL)
        vector.observer_rates(Ar, p, x, xh, ix, k1, k2, a, b)
        assert np.allclose(a, Ar @ p + k2 * (x - xh) + k1 * ix, rtol=1e-10, atol=1e-10)
        li = rng.uniform(0.1, 10, m)
        eng = vector.adjustment_rate(Ar, lh, li, a)
        ref = np.where(np.abs(lh) > li, Ar @ (-lh), 0.0)
        assert np.allclose(a, ref, rtol=1e-10, atol=1e-12) and eng == bool(np.any(np.abs(lh) > li))
        qd = _vec(rng, k=n)
        pj = np.empty(n)
        vector.generalized_momentum(M, qd, pj)
        assert np.allclose(pj, M @ qd, rtol=TOL, atol=TOL)
        r = _vec(rng, k=n)
        assert vector.contact_monitor(False, r, 0.3, 0.15) == (np.linalg.norm(r) > 0.3)
        bnd, hor = vector.momentum_bound(2.0, pj, r, 0.01, 0.01, 0.25)
        assert np.isclose(bnd, 2.0 * (np.linalg.norm(pj) + hor * np.linalg.norm(r)), rtol=TOL)


def test_2r_control_step_through_the_chain_is_the_scalar_step():
    """One whole control step of the paper's 2R (M̄ by eq. 27, the observer, e, v_ref, p_ref
    with the compensator, τ_ref, C_ff, the observer's rates, eq. 18, the residual), once with
    the closed-form arm and the scalar blocks, once through the 2R's URDF, the chain and the
    vector blocks (m = 2): the same numbers to 1e-12 over random states (measured 3.6e-13)."""
    from momsafe_cli.control import task
    from momsafe_cli.robot import arm
    from momsafe_cli.robot.arm import TABLE_II
    from momsafe_cli.robot.chain import (
        cholesky,
        coriolis_transpose,
        gravity_torque,
        mass_matrix,
        point_jacobian,
        point_position,
        update_pose,
    )
    from momsafe_cli.robot.registry import load_robot

    chain = load_robot("paper-2r")
    P = TABLE_II.as_array()
    rng = np.random.default_rng(21)
    model, ws, tw = chain.arrays, chain.workspace(), task.make_task_workspace(2, 2)
    M, L, J3, J = np.empty((2, 2)), np.empty((2, 2)), np.empty((3, 2)), np.empty((2, 2))
    Ar, Mb = np.empty((2, 2)), np.empty((2, 2))
    p3 = np.empty(3)
    dk, g, u, tr, tau, pg, r, ri = (np.empty(2) for _ in range(8))
    e, v, p, lh, fh, dxh, dix, rate = (np.empty(2) for _ in range(8))
    kp, kd, k1, k2 = np.full(2, 1600.0), np.full(2, 80.0), np.full(2, 400.0), np.full(2, 40.0)
    ko, li, gc = np.full(2, 100.0), np.full(2, 10.0), 100.0
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 2)
        if rng.random() < 0.2:
            q[1] = rng.choice([0.0, 1e-6])            # at or near the stretched arm
        qd = rng.uniform(-3, 3, 2)
        xd, vd, xa, va = (_vec(rng, 0.1) for _ in range(4))
        ie, xh, ix, z, oi = _vec(rng, 1e-3), _vec(rng, 0.1), _vec(rng, 1e-2), _vec(rng), _vec(rng)
        comp = bool(rng.random() < 0.5)
        # the closed-form arm and the scalar blocks
        a11, a12, a22 = arm.inverse_operational_inertia(q[0], q[1], P, 0.0645)
        det = a11 * a22 - a12 * a12
        if not det > 1e-12 * (a11 * a11 + a22 * a22):
            continue
        l11, l12, l22 = arm.inverse_sym2(a11, a12, a22)
        x, y = arm.forward_kinematics(q[0], q[1], P)
        j11, j12, j21, j22 = arm.jacobian(q[0], q[1], P)
        slh = observer.observer_outputs(l11, l12, l22, x, y, xh[0], xh[1], ix[0], ix[1], 400.0,
                                        400.0)
        se = controller.tracking_error(xd[0], xd[1], xa[0], xa[1], x, y)
        sv = controller.reference_velocity(vd[0], vd[1], va[0], va[1], *se, ie[0], ie[1], 80.0,
                                           80.0, 1600.0, 1600.0)
        sp = controller.momentum_reference(l11, l12, l22, *sv, slh[0], slh[1], comp)
        su = arm.jacobian_transpose_apply(j11, j12, j21, j22, *sp)
        st = controller.pseudo_derivative(*su, z[0], z[1], gc)
        sdk = arm.dkinetic_dtheta(q[1], qd[0], qd[1], P)
        sg = arm.gravity_torque(q[0], q[1], P)
        stau = controller.compensator_torque(*st, *sdk, *sg)
        srates = observer.observer_rates(a11, a12, a22, *sp, x, y, xh[0], xh[1], ix[0], ix[1],
                                         400.0, 400.0, 40.0, 40.0)
        sadj = adjustment.adjustment_rate(a11, a12, a22, slh[0], slh[1], 10.0, 10.0)
        m11, m12, m22 = arm.mass_matrix(q[1], P)
        spg = residual.generalized_momentum(m11, m12, m22, qd[0], qd[1])
        sr = residual.residual_output(*spg, 0.0, 0.0, oi[0], oi[1], 100.0, 100.0)
        sri = residual.residual_rate(*stau, *sdk, *sg, *sr)
        # the chain and the vector blocks
        update_pose(model, q, ws)
        mass_matrix(model, ws, M)
        coriolis_transpose(model, ws, qd, dk)
        gravity_torque(model, ws, g)
        point_position(ws, chain.tool_body, chain.tool_point, p3)
        point_jacobian(model, ws, chain.tool_body, p3, J3)
        J[:] = J3[:2]
        assert cholesky(M, L)
        ok, _ = task.operational_inertia(L, J, task.default_regularisation(2), 0.0645, 0.0, Ar,
                                         Mb, tw)
        assert ok
        vector.observer_outputs(Mb, p3[:2], xh, ix, k1, lh, fh)
        vector.tracking_error(xd, xa, p3[:2], e)
        vector.reference_velocity(vd, va, e, ie, kd, kp, v)
        vector.momentum_reference(Mb, v, lh, comp, p)
        task.jacobian_transpose_apply(J, p, u)
        vector.pseudo_derivative(u, z, gc, tr)
        vector.compensator_torque(tr, dk, g, tau)
        vector.observer_rates(Ar, p, p3[:2], xh, ix, k1, k2, dxh, dix)
        eng = vector.adjustment_rate(Ar, lh, li, rate)
        vector.generalized_momentum(M, qd, pg)
        vector.residual_output(pg, np.zeros(2), oi, ko, r)
        vector.residual_rate(tau, dk, g, r, ri)
        for got, ref in ((np.r_[lh, fh], slh), (e, se), (v, sv), (p, sp), (tr, st), (tau, stau),
                         (np.r_[dxh, dix], srates), (rate, sadj[:2]), (r, sr), (ri, sri)):
            ref = np.asarray(ref, dtype=float)
            assert np.abs(got - ref).max() <= TOL * max(1.0, np.abs(ref).max()), (
                q, got, ref)
        assert eng == sadj[2]
