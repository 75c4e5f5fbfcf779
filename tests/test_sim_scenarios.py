"""Beyond the nominal clamp: environments, contact on a link, a free limb, non-idealities and
divergence as an outcome (docs/model.md §5.2–5.5)."""

import math

import numpy as np
import pytest

from momsafe_cli.errors import ParameterError
from momsafe_cli.report.analysis import eq16_prediction
from momsafe_cli.robot.arm import TABLE_II, arm_constants, point_jacobian_sc
from momsafe_cli.sim import SimConfig, case_config, get_scenario, simulate
from momsafe_cli.sim.closed_loop import OUTCOMES, outcome
from momsafe_cli.sim.config import NonIdeal
from momsafe_cli.sim.contact import segment_circle
from momsafe_cli.sim.kernel import OK
from momsafe_cli.sim.scenario import SCENARIOS, scenario_descriptions

SCENARIO_NAMES = tuple(SCENARIOS)


def _run(name, case="none", **kw):
    return simulate(case_config(case, SimConfig(scenario=get_scenario(name), **kw)))


@pytest.fixture(scope="module")
def link_run():
    return _run("link-clamp", "none")


def test_every_scenario_is_listed_with_a_description():
    assert set(SCENARIO_NAMES) == {"paper-clamp", "rigid-clamp", "iso-clamp", "oblique-clamp",
                                   "link-clamp", "free-bump"}
    assert all(len(d) > 20 for d in scenario_descriptions().values())


@pytest.mark.parametrize("name", SCENARIO_NAMES)
@pytest.mark.parametrize("case", ["adjust", "none", "no-compensator", "safe-stop"])
def test_every_scenario_runs_with_every_strategy(name, case):
    """No traceback: every combination ends with one of the outcomes, with signals up to its
    end and the contact reached."""
    res = _run(name, case)
    s = res.summary
    assert s["outcome"] in OUTCOMES
    assert s["first_contact_s"] is not None
    assert res.t[-1] == pytest.approx(s["end_s"], abs=0.002)
    assert (s["outcome"] == "diverged") == (not res.success)
    assert (s["outcome_reason"] != "") == (s["outcome"] in ("diverged", "pinned"))


def test_paper_clamp_unchanged():
    """The paper's scenario gives the figures of docs/model.md §6 (and outcome escaped)."""
    s = simulate().summary
    assert s["peak_contact_momentum_Ns"] == pytest.approx(11.1446, abs=1e-4)
    assert s["peak_estimated_momentum_Ns"] == pytest.approx(10.0056, abs=1e-4)
    assert s["adjust_engaged_s"] == pytest.approx(11.4624, abs=1e-9)
    assert s["outcome"] == "escaped" and not s["criterion_met"] and s["force_criterion_met"]
    assert s["engaged_s"] == s["adjust_engaged_s"]
    assert s["first_contact_s"] == pytest.approx(10.4001)


def test_tissue_scale_3_makes_the_papers_law_diverge():
    s = simulate(SimConfig(tissue_scale=3.0)).summary
    assert s["outcome"] == "diverged" and s["outcome_reason"]
    s2 = simulate(SimConfig(tissue_scale=2.0)).summary
    assert s2["outcome"] == "escaped"
    assert s2["peak_contact_momentum_Ns"] / 10.0 == pytest.approx(1.21, abs=0.01)


def test_tissue_scale_multiplies_stiffness_not_damping():
    cfg = SimConfig(tissue_scale=2.5)
    p = dict(zip(__import__("momsafe_cli.sim.kernel", fromlist=["P_NAMES"]).P_NAMES,
                 cfg.packed()))
    t = cfg.tissue
    assert p["tissue_gamma1"] == pytest.approx(2.5 * t.gamma1)
    assert p["tissue_gamma3"] == pytest.approx(2.5 * t.gamma3)
    assert p["tissue_c2"] == t.c2 and p["tissue_c3"] == t.c3


def test_spring_and_rigid_stiffness():
    iso = SimConfig(scenario=get_scenario("iso-clamp"))
    k, c = iso.linear_law()
    assert k == pytest.approx(30e3)                       # upper arm: 30 N/mm
    assert c == pytest.approx(2 * 0.1 * math.sqrt(30e3 * 1.5))
    rigid = SimConfig(scenario=get_scenario("rigid-clamp"))
    assert rigid.linear_law()[0] >= 1e6
    assert SimConfig(scenario=get_scenario("iso-clamp"), body_region="hand_finger",
                     tissue_scale=2.0).linear_law()[0] == pytest.approx(150e3)


def test_rigid_contact_refuses_a_given_step_that_cannot_resolve_it():
    with pytest.raises(ParameterError, match=r"needs dt <= .* s"):
        SimConfig(scenario=get_scenario("rigid-clamp"), tissue_scale=10.0, auto_step=False)
    # the default step is refined until it does (docs/model.md §5.2)
    assert SimConfig(scenario=get_scenario("rigid-clamp"), tissue_scale=10.0).dt == 1e-4 / 32


@pytest.mark.parametrize("name", ["rigid-clamp", "iso-clamp"])
def test_stiff_environments_converge_in_the_step(name):
    """A stable case (`none` without the compensator): halving the step changes the peak
    delivered momentum by at most 1 %."""
    cfg = case_config("no-compensator", SimConfig(scenario=get_scenario(name)))
    res = simulate(cfg, check_step=True)
    assert res.summary["outcome"] == "clamped"
    assert res.diagnostics["step_halving"]["relative_change"] <= 0.01


def test_link_clamp_touches_link_2_not_the_end_effector(link_run):
    sig = link_run.signals
    touching = np.linalg.norm(sig["F_contact"], axis=1) > 0
    assert touching.any()
    # the contact point is on link 2, away from the end effector, and stays off it
    gap = np.linalg.norm(sig["contact_point"][touching] - sig["x"][touching], axis=1)
    assert gap.min() > 0.05
    centre, radius = get_scenario("link-clamp").limb_center, get_scenario("link-clamp").limb_radius
    assert np.all(np.linalg.norm(sig["x"] - np.array(centre), axis=1) > radius)
    # no contact before the approach
    assert link_run.summary["first_contact_s"] > 10.0


def test_link_clamp_tau_ext_is_the_contact_jacobian_transpose(link_run):
    """τ_ext = J_cᵀ F at the recorded contact point, with J_c from Pinocchio's frame Jacobian
    at a frame placed at that point of link 2."""
    pin = pytest.importorskip("pinocchio")
    arm = TABLE_II
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "joint1")
    j2 = model.addJoint(j1, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([arm.l1, 0, 0])),
                        "joint2")
    sig = link_run.signals
    idx = np.flatnonzero(np.linalg.norm(sig["F_contact"], axis=1) > 1.0)[::200]
    assert idx.size >= 5
    for i in idx:
        q = sig["theta"][i]
        point = sig["contact_point"][i]
        elbow = arm.l1 * np.array([math.cos(q[0]), math.sin(q[0])])
        s = float(np.linalg.norm(point - elbow))           # distance along link 2
        fid = model.addFrame(pin.Frame(f"c{i}", j2, 0, pin.SE3(np.eye(3), np.array([s, 0, 0])),
                                       pin.FrameType.OP_FRAME))
        data = model.createData()
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        assert data.oMf[fid].translation[:2] == pytest.approx(point, abs=1e-12)
        J = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:2]
        np.testing.assert_allclose(sig["tau_ext"][i], J.T @ sig["F_contact"][i], atol=1e-9)


def test_point_jacobian_of_link_2_at_its_end_is_the_arm_jacobian():
    C = arm_constants(TABLE_II.as_array())
    th = (0.3, 1.1)
    s1, c1 = math.sin(th[0]), math.cos(th[0])
    s12, c12 = math.sin(sum(th)), math.cos(sum(th))
    assert np.allclose(point_jacobian_sc(2, TABLE_II.l2, s1, c1, s12, c12, C),
                       TABLE_II.jacobian(th).ravel())


def test_link_clamp_observer_follows_eq16_of_the_end_effector_equivalent(link_run):
    """During contact L̂ follows eq. 16 applied to ∫J⁻ᵀτ_ext dt (the end-effector-equivalent
    momentum), not the momentum delivered at the link."""
    sig = link_run.signals
    g = link_run.config["gains"]
    pred = eq16_prediction(link_run.t, sig["L_ext"], g["k1"], g["k2"])
    contact = link_run.t >= link_run.summary["first_contact_s"]
    err = np.linalg.norm(sig["L_hat"][contact] - pred[contact], axis=1)
    scale = np.linalg.norm(pred[contact], axis=1).max()
    assert np.sqrt(np.mean(err ** 2)) < 0.05 * scale
    # ... and the delivered momentum is a different number (the point of the scenario)
    assert link_run.summary["peak_contact_momentum_Ns"] > 1.5 * link_run.diagnostics[
        "peak_external_momentum_Ns"]


def test_free_bump_momentum_balance():
    """The limb's momentum gain m_H Δv equals the impulse ∫F dt delivered to it (1 %)."""
    res = _run("free-bump", "none")
    m_h = 3.0                                             # upper arm (ISO/TS 15066)
    gain = m_h * res.diagnostics["human_final_velocity_m_s"]
    impulse = float(np.linalg.norm(res.signals["L_contact"][-1]))
    assert impulse > 0.3
    assert gain == pytest.approx(impulse, rel=0.01)
    assert res.summary["outcome"] == "escaped"
    assert res.summary["force_limit_N"] == 300.0          # transient: 2 F_max
    assert res.signals["human_shift"][-1] > 0.05          # the limb was pushed away


def test_oblique_clamp_approaches_at_45_degrees():
    sc = get_scenario("oblique-clamp")
    seg = sc.segments[-1]
    d = np.subtract(seg.end, seg.start)
    assert d[0] == pytest.approx(d[1]) and sc.normal == pytest.approx((0.5 ** 0.5, 0.5 ** 0.5))
    res = _run("oblique-clamp", "none")
    F = res.signals["F_contact"][np.linalg.norm(res.signals["F_contact"], axis=1) > 1]
    assert np.allclose(F[:, 0], F[:, 1])                  # the force along the diagonal


def test_segment_circle_geometry():
    pen, frac, qx, qy, nx, ny = segment_circle(0.0, 0.0, 1.0, 0.0, 0.5, 0.3, 0.4)
    assert (pen, frac, qx, qy, nx, ny) == pytest.approx((0.1, 0.5, 0.5, 0.0, 0.0, 1.0))
    pen, frac, *_ = segment_circle(0.0, 0.0, 1.0, 0.0, 2.0, 0.0, 0.5)
    assert frac == 1.0 and pen == pytest.approx(-0.5)


@pytest.mark.parametrize("kw", [
    {"encoder_resolution": 1e-4}, {"encoder_noise": 1e-4}, {"torque_noise": 0.05},
    {"friction": (0.05, 0.01)}, {"model_error": 0.1}, {"delay": 3}])
def test_each_non_ideality_acts_and_is_recorded(kw):
    ideal = simulate().summary
    cfg = SimConfig(nonideal=NonIdeal(seed=4, **kw))
    res = simulate(cfg)
    assert res.summary["free_motion_rms_error_mm"] != ideal["free_motion_rms_error_mm"]
    assert res.summary["outcome"] in OUTCOMES
    rec = res.config["nonideal"]
    assert rec["seed"] == 4
    assert SimConfig.from_dict(res.config).nonideal == cfg.nonideal


def test_noise_is_seeded():
    def run(seed):
        return simulate(SimConfig(nonideal=NonIdeal(encoder_noise=1e-4, torque_noise=0.05,
                                                    seed=seed))).summary
    a, b, c = run(1), run(1), run(2)
    assert a == b
    assert a != c


@pytest.mark.parametrize("kw,match", [
    ({"encoder_noise": -1.0}, "encoder_noise"), ({"delay": 1.5}, "delay"),
    ({"model_error": -1.0}, "model_error"), ({"friction": (0.1,)}, "friction"),
    ({"seed": -3}, "seed")])
def test_bad_non_idealities(kw, match):
    with pytest.raises(ParameterError, match=match):
        NonIdeal(**kw)


def test_outcome_rules():
    assert outcome(1, 0.0, 0.0, 0.0) == "diverged"
    assert outcome(OK, 0.6, 0.0, 0.0) == "clamped"
    assert outcome(OK, 0.0, 0.001, 0.01) == "escaped"
    assert outcome(OK, 0.4, 0.001, 0.01) == "pinned"   # force left, depth unknown: in contact
    assert outcome(OK, 0.0, 0.1, 0.01) == "moving"


def test_unknown_body_region_lists_the_valid_ones():
    with pytest.raises(ParameterError, match="upper_arm_elbow"):
        SimConfig(body_region="banana")
