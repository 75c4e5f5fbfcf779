"""The compiled core's layouts: named indices agree with the name tuples, the parameter vector
is packed by name, the record and summaries are read by name."""

import numpy as np

from momsafe_cli.control.bounded import BoundedParams
from momsafe_cli.control.controller import Gains
from momsafe_cli.control.residual import ResidualParams
from momsafe_cli.robot.arm import ARM_FIELDS, N_ARM, ArmParams
from momsafe_cli.sim import SimConfig, simulate
from momsafe_cli.sim import kernel as K
from momsafe_cli.sim.config import CASES, STRATEGIES
from momsafe_cli.sim.scenario import paper_clamp
from momsafe_cli.tissue.model import TissueParams


def _constants(prefix):
    return {n: v for n, v in vars(K).items() if n.startswith(prefix) and isinstance(v, int)}


def _const_name(prefix, name):
    return prefix + name.upper()


def test_parameter_constants_name_their_slot():
    consts = _constants("P_")
    assert K.P_NAMES[K.P_ARM:K.P_ARM + N_ARM] == ARM_FIELDS
    assert len(set(K.P_NAMES)) == K.N_P
    assert K.P_NAMES[K.P_CTRL:K.P_CTRL + N_ARM] == tuple(f"ctrl_{n}" for n in ARM_FIELDS)
    named = {n for i, n in enumerate(K.P_NAMES) if not K.P_ARM <= i < K.P_ARM + N_ARM
             and not K.P_CTRL <= i < K.P_CTRL + N_ARM}
    for name in named:
        assert consts[_const_name("P_", name)] == K.P_INDEX[name], name
    # nothing else: every P_ constant is one of these (or the arm slice's start)
    assert set(consts) == {_const_name("P_", n) for n in named} | {"P_ARM", "P_CTRL"}


def test_record_and_summary_constants_name_their_slot():
    rows = _constants("R_")
    assert set(rows) == {_const_name("R_", n) for n, *_ in K.SIGNALS}
    for name, width, _unit, _desc in K.SIGNALS:
        assert (rows[_const_name("R_", name)], width) == K.SIGNAL_COLS[name]
    assert K.N_SIG == sum(w for _n, w, *_ in K.SIGNALS)
    slots = _constants("S_")
    assert set(slots) == {_const_name("S_", n) for n in K.S_NAMES}
    for name in K.S_NAMES:
        assert slots[_const_name("S_", name)] == K.S_INDEX[name]


def test_packed_is_built_by_name():
    arm = ArmParams(l1=0.3, l2=0.25, m1=2.1, m2=1.3, r1=0.14, r2=0.11, I1=0.02, I2=0.011, g=9.81)
    gains = Gains(kp=(1500.0, 1400.0), kd=(70.0, 60.0), k1=(300.0, 350.0), k2=(30.0, 35.0),
                  gc=90.0, alpha=0.05, safe_stop_force=7.0)
    tissue = TissueParams(gamma1=1e-4, gamma2=2e-6, gamma3=3e-5, c2=0.5, c3=0.06)
    sc = paper_clamp(surface_x=0.26, duration=21.0)
    residual = ResidualParams(gain=(90.0, 110.0), contact_on=0.4, contact_off=0.2,
                              model_uncertainty=0.12, fit_window=1.5, singular_floor=0.03)
    bounded = BoundedParams(reaction_time=0.04, retreat_speed=0.2, clearance=0.025,
                            brake_time=0.06, max_retreat=0.15)
    cfg = SimConfig(scenario=sc, arm=arm, gains=gains, tissue=tissue, exponents=(2.0, 3.5, 2.5),
                    strategy="safe-stop", compensator=False, l_index=(8.0, 9.0),
                    observer="residual", residual=residual, bounded=bounded)
    got = dict(zip(K.P_NAMES, cfg.packed()))
    expected = dict(zip(ARM_FIELDS, arm.as_array()))
    expected.update(kp_x=1500.0, kp_y=1400.0, kd_x=70.0, kd_y=60.0, k1_x=300.0, k1_y=350.0,
                    k2_x=30.0, k2_y=35.0, gc=90.0, alpha=0.05, L_index_x=8.0, L_index_y=9.0,
                    tissue_gamma1=1e-4, tissue_gamma2=2e-6, tissue_gamma3=3e-5, tissue_c2=0.5,
                    tissue_c3=0.06, n1=2.0, n2=3.5, n3=2.5, surface_x=0.26,
                    strategy=K.STRATEGY_CODES["safe-stop"], compensator=0.0,
                    safe_stop_force=7.0, safe_stop_armed_from=sc.safe_stop_armed_from,
                    free_motion_end=sc.free_motion_end, theta1_0=sc.theta0[0],
                    theta2_0=sc.theta0[1])
    expected.update({f"ctrl_{n}": v for n, v in zip(ARM_FIELDS, arm.as_array())})
    expected.update(ctrl_exact=1.0, geometry=0.0, surface_y=0.0, normal_x=1.0, normal_y=0.0,
                    limb_cx=0.0, limb_cy=0.0, limb_r=0.0, environment=0.0, env_k=0.0,
                    env_c=0.0, human_free=0.0, human_mass=3.0, encoder_resolution=0.0,
                    friction_coulomb=0.0, friction_viscous=0.0, delay=0.0,
                    max_joint_speed=50.0, reach=0.55)
    expected.update(observer=K.OBSERVER_CODES["residual"], ko_1=90.0, ko_2=110.0,
                    contact_on=0.4, contact_off=0.2, model_uncertainty=0.12, fit_window=1.5,
                    singular_floor=0.03, reaction_time=0.04, retreat_speed=0.2,
                    retreat_clearance=0.025, retreat_brake_time=0.06, max_retreat=0.15)
    assert got == expected
    assert cfg.packed().shape == (K.N_P,)


def test_every_strategy_has_a_code_and_every_case_a_strategy():
    assert set(K.STRATEGY_CODES) == set(STRATEGIES)
    assert len(set(K.STRATEGY_CODES.values())) == len(STRATEGIES)
    assert {s for s, _comp in CASES.values()} <= set(STRATEGIES)


def test_signals_are_the_record_rows():
    """simulate() hands out the kernel's record rows by name: x is (x, y), theta (θ1, θ2)."""
    res = simulate(SimConfig(scenario=paper_clamp(duration=11.0), record_dt=1e-2))
    assert set(res.signals) == {n for n, *_ in K.SIGNALS}
    for name, width, unit, _d in K.SIGNALS:
        assert res.signals[name].shape == ((res.t.size,) if width == 1 else (res.t.size, 2))
        assert res.units[name] == unit
    np.testing.assert_allclose(res.t, np.arange(res.t.size) * 1e-2, rtol=0, atol=1e-12)
    arm = ArmParams()
    for i in (0, res.t.size // 2, -1):
        np.testing.assert_allclose(res.signals["x"][i],
                                   arm.forward_kinematics(res.signals["theta"][i]), atol=1e-12)
        np.testing.assert_allclose(res.signals["dx"][i],
                                   arm.jacobian(res.signals["theta"][i])
                                   @ res.signals["dtheta"][i], atol=1e-12)
    delta = np.maximum(0.0, res.signals["x"][:, 0] - 0.25) * 1000.0
    np.testing.assert_array_equal(res.signals["delta"], delta)
    assert res.summary["final_position_mm"] == list(res.signals["x"][-1] * 1000.0)
