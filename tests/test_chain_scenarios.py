"""The spatial scenarios on the shipped arms (``panda-clamp``, ``ur5-clamp``; docs/model.md
§12): every strategy runs, the Panda's delivered momentum is converged in the step, the free
chain conserves energy in the loop's integrator, the residual follows τ_ext through its
first-order lag, and the effective mass at the first contact is 1/(nᵀ J M⁻¹ Jᵀ n)."""

import numpy as np
import pytest

from momsafe_cli.robot.chain import total_energy
from momsafe_cli.sim import slots
from momsafe_cli.sim.chain_kernel import run_packed
from momsafe_cli.sim.chain_run import dims_of, packed, robot_chain
from momsafe_cli.sim.closed_loop import OUTCOMES, case_config, simulate
from momsafe_cli.sim.config import CASES, SimConfig
from momsafe_cli.sim.scenario import get_scenario


def _config(name, case="adjust", duration=4.0, **kw):
    return case_config(case, SimConfig(scenario=get_scenario(name, duration=duration), **kw))


@pytest.mark.parametrize("name,joints", [("panda-clamp", 7), ("ur5-clamp", 6)])
@pytest.mark.parametrize("case", list(CASES))
def test_every_strategy_runs_on_each_arm(name, joints, case):
    res = simulate(_config(name, case))
    s = res.summary
    assert s["outcome"] in OUTCOMES and s["robot"] == name.split("-")[0]
    assert s["first_contact_s"] == pytest.approx(1.2, abs=2e-3)   # 50 mm at 0.25 m/s
    assert 1.0 < s["effective_mass_kg"] < 50.0
    assert len(s["final_position_mm"]) == 3
    assert len(s["peak_contact_momentum_per_axis_Ns"]) == 3
    assert res.signals["theta"].shape[1] == joints and res.signals["tau"].shape[1] == joints
    assert res.signals["contact_point"].shape[1] == 3
    assert res.signals["F_contact"].shape[1] == 3
    assert s["peak_force_N"] > 5.0                        # Table I tissue, 32 mm commanded


@pytest.mark.parametrize("case", ["adjust", "bounded"])
def test_panda_clamp_converged_in_the_step(case):
    """Halving the step changes the delivered momentum by less than 1 %."""
    full = simulate(_config("panda-clamp", case, duration=5.0))
    half = simulate(_config("panda-clamp", case, duration=5.0, dt=full.config["dt_s"] / 2,
                            auto_step=False))
    a = full.summary["peak_contact_momentum_Ns"]
    b = half.summary["peak_contact_momentum_Ns"]
    assert full.summary["outcome"] == "escaped" and a > 1.0
    assert abs(a - b) < 0.01 * a, (a, b)


@pytest.mark.parametrize("robot", ["panda", "ur5"])
def test_free_chain_conserves_energy_in_the_loop(robot):
    """The loop with τ = 0 (``control`` off), no contact, no friction: from rest at the
    natural pose the chain falls and swings under gravity, and its energy K + V drifts by
    less than 1e-6 of the energy exchanged (the range of K, 80–90 J) over 2 s: the UR5 at
    the default 0.1 ms, the Panda at 0.05 ms (at 0.1 ms it drifts 1.9e-6); the drift falls
    with the order under step halving (Heun: second order, 3–4x)."""
    chain = robot_chain(robot)
    drifts = []
    for dt in (1e-4, 5e-5):
        cfg = _config(f"{robot}-clamp", "none", duration=2.0, dt=dt, auto_step=False,
                      record_dt=dt)
        dims = dims_of(chain, cfg)
        P = packed(cfg, chain, dims)
        names = slots.names(slots.CHAIN_PARAM_SLOTS, dims)
        P[names.index("control")] = 0.0
        P[names.index("max_joint_speed")] = 1e6           # a bound of the controlled runs
        for end in "ab":                                  # the limb out of reach
            for ax in "xyz":
                P[names.index(f"limb_{end}{ax}")] = 100.0
        status, _k, rec, _s, _w = run_packed(cfg, chain, dims, P, 1)
        assert status == 0
        cols = slots.columns(slots.SIGNAL_SLOTS, dims)
        (c, n), (cd, _) = cols["theta"], cols["dtheta"]
        ws = chain.workspace()
        e = np.array([total_energy(chain.arrays, ws, rec[c:c + n, k].copy(),
                                   rec[cd:cd + n, k].copy()) for k in range(rec.shape[1])])
        q = rec[c:c + n]
        assert np.abs(q - q[:, :1]).max() > 0.3                # it really moved
        kin = e - np.array([total_energy(chain.arrays, ws, rec[c:c + n, k].copy(),
                                         np.zeros(n)) for k in range(rec.shape[1])])
        drifts.append(np.abs(e - e[0]).max() / np.ptp(kin))
    # measured: the Panda 1.9e-6 at 0.1 ms (its collapse from "ready" reaches 11 rad/s),
    # 6.4e-7 at 0.05 ms; the UR5 5.6e-7 and 1.4e-7
    assert drifts[1 if robot == "panda" else 0] < 1e-6, drifts
    assert drifts[1] < drifts[0] / 2.8, drifts                # second order: ~4x


def test_residual_follows_the_contact_torque_as_a_first_order_lag():
    """In the Panda's contact (``bounded``: the residual observer), the recorded estimate τ̂
    is the true τ_ext = J_cᵀ F through K_O/(s + K_O): the recorded τ_ext filtered by that lag
    at the step matches τ̂ to 0.5 % of τ_ext's peak (RMS over the contact)."""
    cfg = _config("panda-clamp", "bounded", duration=2.0, record_dt=1e-4, dt=1e-4,
                  auto_step=False)
    res = simulate(cfg)
    te, th = res.signals["tau_ext"], res.signals["tau_hat"]
    ko = cfg.residual.gain[0]
    dt = cfg.dt
    lag = np.zeros_like(te)
    for k in range(1, len(te)):
        lag[k] = lag[k - 1] + dt * ko * (te[k - 1] - lag[k - 1])
    peak = np.abs(te).max()
    assert peak > 1.0
    on = res.t >= 1.15
    rms = np.sqrt(((th[on] - lag[on]) ** 2).sum(axis=1).mean())
    assert rms <= 5e-3 * peak, (rms, peak)


def test_effective_mass_at_the_first_contact():
    """effective_mass_kg is 1/(nᵀ J M⁻¹ Jᵀ n) at the first contact's pose and normal (from
    the tool point to the limb's axis), from the chain's own M and J (NumPy)."""
    cfg = _config("panda-clamp", "none", duration=1.4, record_dt=1e-4, dt=1e-4,
                  auto_step=False)
    res = simulate(cfg)
    s = res.summary
    k = int(np.argmax(res.signals["delta"] > 0.0))
    q = res.signals["theta"][k]
    chain = robot_chain("panda")
    J, M = chain.tool_jacobian(q), chain.mass_matrix(q)
    p = res.signals["contact_point"][k]                   # the tool point
    a, b = (np.array(e) for e in cfg.scenario.limb_axis)
    nrm = a + (p - a) @ (b - a) / ((b - a) @ (b - a)) * (b - a) - p   # towards the axis
    nrm /= np.linalg.norm(nrm)
    assert nrm[2] < -0.999                                # straight down onto the limb
    m_r = 1.0 / (nrm @ J @ np.linalg.solve(M, J.T) @ nrm)
    assert s["effective_mass_kg"] == pytest.approx(m_r, rel=1e-9)
