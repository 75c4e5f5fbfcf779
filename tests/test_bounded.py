"""The ``bounded`` strategy (docs/model.md §9, docs/strategies.md): every row of the target
table, as hypothesis property tests over stiffness scales and approach speeds; the trigger,
the latched retreat, the compensator, the observer choice, step halving, the configuration
and the CLI."""

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from momsafe_cli.cli import cli
from momsafe_cli.control.bounded import (
    BOUNDED_DEFAULTS,
    BoundedParams,
    integral_handover,
    momentum_bound,
    retreat_direction,
    retreat_goal,
    retreat_length,
    retreat_rate,
)
from momsafe_cli.errors import ParameterError
from momsafe_cli.sim import SimConfig, case_config, get_scenario, simulate
from momsafe_cli.sim.config import CASES, NonIdeal

L_INDEX = 10.0
#: The brief's non-idealities (docs/strategies.md).
NON_IDEAL = {"encoder_resolution": 1e-5, "torque_noise": 0.05, "model_error": 0.1, "delay": 1}
PROPERTY = settings(max_examples=8, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])
SCALE = st.floats(0.5, 10.0)
#: The rigid obstacle's penalty stiffness × S must be resolved by dt = 0.1 ms: S ≤ 1.44
#: (docs/model.md §5.2).
RIGID_SCALE = st.floats(0.5, 1.4)
SPEED = st.floats(0.1, 0.4)


def _run(name, scale=1.0, speed=0.25, nonideal=None, case="bounded", **kw):
    cfg = SimConfig(scenario=get_scenario(name, approach_speed=speed), tissue_scale=scale,
                    nonideal=nonideal or NonIdeal(), **kw)
    return simulate(case_config(case, cfg))


def _meets(res, limit):
    """The targets: delivered momentum ≤ limit × L_index, escaped (or never clamped), final
    force < 0.5 N, retreat ≤ 50 mm behind the first contact, no action before it."""
    s, d = res.summary, res.diagnostics
    assert s["outcome"] == "escaped", (s["outcome"], s["outcome_reason"])
    assert s["peak_contact_momentum_Ns"] <= limit * L_INDEX, s["peak_contact_momentum_Ns"]
    assert s["final_force_N"] < 0.5
    assert s["max_retreat_mm"] <= 50.0
    assert s["engaged_s"] is None or s["engaged_s"] >= s["first_contact_s"]
    # (a gentle bump may stay below the detection threshold: never detected, never clamped)
    assert d["contact_detected_s"] is None or d["contact_detected_s"] >= s["first_contact_s"]


def test_a_clamp_below_the_detection_threshold_is_not_seen():
    """The limit of docs/model.md §9.5: Table I × 0.1 holds 1.1 N, below `contact_on` (about
    2.5 N at the end effector): never detected, the momentum grows past L_index."""
    res = _run("paper-clamp", 0.1)
    assert res.diagnostics["contact_detected_s"] is None
    assert res.summary["outcome"] == "clamped"
    assert res.summary["peak_contact_momentum_Ns"] > L_INDEX


# --------------------------------------------------------------------- the target table

@pytest.mark.parametrize("scale", [0.5, 1.0, 2.0, 3.0, 10.0])
def test_tissue_scales(scale):
    res = _run("paper-clamp", scale)
    _meets(res, 1.05)
    assert res.summary["engaged_s"] is not None      # a clamp: the retreat acted


@pytest.mark.parametrize("name,limit", [("iso-clamp", 1.10), ("rigid-clamp", 1.10),
                                        ("link-clamp", 1.05), ("oblique-clamp", 1.05),
                                        ("free-bump", 1.05)])
def test_other_environments(name, limit):
    _meets(_run(name), limit)


@PROPERTY
@given(scale=SCALE, speed=SPEED)
def test_property_tissue(scale, speed):
    _meets(_run("paper-clamp", scale, speed), 1.05)


@PROPERTY
@given(scale=SCALE, speed=SPEED)
def test_property_iso_spring(scale, speed):
    _meets(_run("iso-clamp", scale, speed), 1.10)


@PROPERTY
@given(scale=RIGID_SCALE, speed=SPEED)
def test_property_rigid(scale, speed):
    _meets(_run("rigid-clamp", scale, speed), 1.10)


@PROPERTY
@given(name=st.sampled_from(["link-clamp", "oblique-clamp", "free-bump"]), scale=SCALE,
       speed=SPEED)
def test_property_link_oblique_free(name, scale, speed):
    _meets(_run(name, scale, speed), 1.05)


@PROPERTY
@given(name=st.sampled_from(["paper-clamp", "rigid-clamp", "iso-clamp", "oblique-clamp",
                             "link-clamp", "free-bump"]),
       speed=SPEED, seed=st.integers(0, 10_000))
def test_property_non_ideal(name, speed, seed):
    res = _run(name, speed=speed, nonideal=NonIdeal(seed=seed, **NON_IDEAL))
    s = res.summary
    assert s["outcome"] == "escaped", (s["outcome"], s["outcome_reason"])
    assert s["peak_contact_momentum_Ns"] <= 1.15 * L_INDEX
    assert s["engaged_s"] is None or s["engaged_s"] >= s["first_contact_s"]


def test_papers_adjust_misses_what_bounded_meets():
    """The comparison the strategy exists for (docs/strategies.md): on the paper's own clamp
    adjust delivers 11.14 N·s, and it runs away on stiffer contact."""
    assert _run("paper-clamp", case="adjust").summary["peak_contact_momentum_Ns"] > 11.0
    assert _run("paper-clamp", 3.0, case="adjust").summary["outcome"] == "diverged"
    assert _run("paper-clamp", 3.0).summary["peak_contact_momentum_Ns"] < L_INDEX


# ---------------------------------------------------------------- the trigger and retreat

@pytest.fixture(scope="module")
def clamp():
    return _run("paper-clamp")


def test_engaged_is_the_trigger(clamp):
    s, d = clamp.summary, clamp.diagnostics
    assert s["engaged_s"] == d["bounded_triggered_s"]
    assert s["first_contact_s"] <= d["contact_detected_s"] < s["engaged_s"]
    assert s["adjust_engaged_s"] is None
    assert d["observer"] == "residual"
    # the bound reached L_index at the trigger, and never before
    t, bound = clamp.t, clamp.signals["L_bound"]
    before = t < s["engaged_s"] - 1e-3
    assert np.nanmax(bound[before]) < L_INDEX <= d["peak_momentum_bound_Ns"]
    # ... while the delivered momentum was still below it (the lag and unloading reserved)
    i = np.searchsorted(t, s["engaged_s"])
    assert np.linalg.norm(clamp.signals["L_contact"][i]) < 0.9 * L_INDEX


def test_the_retreat_is_latched_straight_and_slow(clamp):
    """After the trigger the setpoint only backs away, along one line, at ≤ v_r, and comes to
    rest; the arm follows without being flung (the integral takes over K_d e)."""
    t, sig = clamp.t, clamp.signals
    i = np.searchsorted(t, clamp.summary["engaged_s"])
    d = sig["x_d"][i:] - sig["x_d"][i]
    dist = np.linalg.norm(d, axis=1)
    assert np.all(np.diff(dist) >= -1e-12)                         # never comes back
    w = d[-1] / dist[-1]
    assert np.abs(d[:, 0] * w[1] - d[:, 1] * w[0]).max() < 1e-9      # one straight line
    assert w[0] < -0.99                                             # back along the approach
    step = np.linalg.norm(np.diff(sig["x_d"][i:], axis=0), axis=1) / np.diff(t[i:])
    assert step.max() <= BOUNDED_DEFAULTS.retreat_speed * (1 + 1e-9)
    assert np.linalg.norm(sig["dx"][i:], axis=1).max() < 2 * BOUNDED_DEFAULTS.retreat_speed
    assert np.linalg.norm(sig["dx"][-1]) < 1e-6


@pytest.mark.parametrize("name", ["rigid-clamp", "iso-clamp", "link-clamp"])
def test_no_fling_against_stiff_or_link_contact(name):
    """The paper's eq. 18 commands M̄⁻¹L̂, metres per second; bounded's retreat stays near v_r."""
    res = _run(name)
    i = np.searchsorted(res.t, res.summary["engaged_s"])
    assert np.linalg.norm(res.signals["dx"][i:], axis=1).max() < 2 * BOUNDED_DEFAULTS.retreat_speed


def test_link_contact_is_released_by_retracing_the_path():
    """On a link the end effector never touches: the retreat goes back along the approach
    until the link has left the limb, then the clearance."""
    res = _run("link-clamp")
    sig, t = res.signals, res.t
    i = np.searchsorted(t, res.summary["engaged_s"])
    assert np.linalg.norm(sig["x"][-1] - sig["x"][i]) > 0.05      # longer than the clearance
    assert np.linalg.norm(sig["F_contact"][-1]) == 0.0
    assert res.summary["peak_contact_momentum_Ns"] <= 1.05 * L_INDEX


def test_compensator_flag_changes_nothing_with_the_residual_observer():
    """The residual estimate is 0 until a contact is detected and the compensator is off from
    then on: `bounded` with and without it is the same run, stable where `none` with the
    compensator diverges."""
    for name in ("rigid-clamp", "iso-clamp"):
        on = _run(name)
        off = _run(name, compensator=False)
        assert CASES["bounded"] == ("bounded", True)
        for key in on.signals:
            np.testing.assert_array_equal(on.signals[key], off.signals[key], err_msg=key)
        assert on.summary["outcome"] == "escaped"
        assert _run(name, case="none").summary["outcome"] == "diverged"


def test_with_the_papers_observer_it_trips_on_the_phantom():
    """Why the residual observer is bounded's default: the paper's observer sees a phantom of
    5.8 N·s leaving the singular start, and bounded on it retreats in free motion."""
    res = _run("paper-clamp", observer="paper")
    assert res.summary["engaged_s"] is not None and res.summary["engaged_s"] < 1.0
    assert res.summary["first_contact_s"] is None or res.summary["engaged_s"] < res.summary[
        "first_contact_s"]


@pytest.mark.parametrize("name,scale", [("paper-clamp", 1.0), ("paper-clamp", 10.0),
                                        ("rigid-clamp", 1.0), ("link-clamp", 1.0)])
def test_step_halving(name, scale):
    cfg = case_config("bounded", SimConfig(scenario=get_scenario(name), tissue_scale=scale))
    res = simulate(cfg, check_step=True)
    assert res.diagnostics["step_halving"]["relative_change"] < 0.01


def test_paper_strategies_unchanged_by_the_observer_option():
    """The paper's strategies default to the paper's observer: naming it changes nothing."""
    for case in ("adjust", "safe-stop"):
        a = _run("paper-clamp", case=case)
        b = _run("paper-clamp", case=case, observer="paper")
        for key in a.signals:
            np.testing.assert_array_equal(a.signals[key], b.signals[key], err_msg=key)
        assert a.diagnostics["observer"] == "paper"
        assert np.isnan(a.signals["L_bound"]).all()


def test_paper_strategies_run_with_the_residual_observer():
    for case in ("adjust", "none", "safe-stop"):
        s = _run("rigid-clamp", case=case, observer="residual").summary
        assert s["outcome"] in ("escaped", "clamped", "diverged", "moving")
        assert s["free_motion_peak_estimated_momentum_Ns"] == 0.0


# ---------------------------------------------------------------------- the block functions

def test_momentum_bound_formula():
    bound, horizon = momentum_bound(10.0, 0.3, 0.4, 3.0, 4.0, 0.02, 0.01, 0.25)
    assert horizon == pytest.approx(0.01 + 0.02 / 0.5)
    assert bound == pytest.approx(10.0 * (0.5 + horizon * 5.0))


def test_retreat_direction_back_along_the_approach_or_along_the_force():
    assert retreat_direction(0.25, 0.0, 5.0, 5.0) == pytest.approx((-1.0, 0.0))
    assert retreat_direction(0.0, 0.001, -3.0, 4.0) == pytest.approx((-0.6, 0.8))
    assert retreat_direction(0.0, 0.0, 0.0, 0.0) == (0.0, 0.0)


def test_retreat_length_goal_and_rate():
    # 30 mm into the contact along the approach (sliding across it does not count) + 30 mm
    assert retreat_length(0.28, 0.011, 0.25, 0.0, -1.0, 0.0, 0.03, 0.2) == pytest.approx(0.06)
    assert retreat_length(0.28, 0.0, 0.25, 0.0, -1.0, 0.0, 0.03, 0.05) == 0.05     # capped
    assert retreat_length(0.24, 0.0, 0.25, 0.0, -1.0, 0.0, 0.0, 0.2) == 0.0         # not in
    assert retreat_goal(0.1, 0.06, True, 0.03, 0.2) == pytest.approx(0.13)  # still in contact
    assert retreat_goal(0.19, 0.2, True, 0.03, 0.2) == 0.2
    assert retreat_goal(0.1, 0.06, False, 0.03, 0.2) == 0.06
    v, brake = 0.25, 0.05
    assert retreat_rate(0.0, 0.06, v, brake) == v
    s_switch = 0.06 - v * brake
    assert retreat_rate(s_switch, 0.06, v, brake) == pytest.approx(v)  # continuous at the switch
    assert retreat_rate(0.055, 0.06, v, brake) == pytest.approx(0.1)
    assert retreat_rate(0.07, 0.06, v, brake) == 0.0                 # never comes back


def test_integral_handover_keeps_the_commanded_momentum():
    kd, kp = 80.0, 1600.0
    iex, ex = 0.004, 0.032
    new, _ = integral_handover(iex, 0.0, ex, 0.0, kd, kd, kp, kp)
    assert kp * new == pytest.approx(kd * ex + kp * iex)


# ----------------------------------------------------------------- configuration and CLI

def test_config_round_trip_and_defaults():
    cfg = case_config("bounded", SimConfig(bounded=BoundedParams(clearance=0.025)))
    assert cfg.observer is None and cfg.observer_name == "residual"
    back = SimConfig.from_dict(cfg.to_dict())
    # (to_dict names the default body region: compare the rest)
    assert back.replace(body_region=None) == cfg
    explicit = cfg.replace(observer="paper")
    assert SimConfig.from_dict(explicit.to_dict()).replace(body_region=None) == explicit
    assert cfg.to_dict()["observer"] == "residual"
    assert SimConfig().observer_name == "paper"


@pytest.mark.parametrize("kw,match", [
    ({"reaction_time": 0.0}, "reaction_time"), ({"retreat_speed": -0.1}, "retreat_speed"),
    ({"clearance": math.inf}, "clearance"), ({"brake_time": "1"}, "brake_time"),
    ({"max_retreat": 0.0}, "max_retreat")])
def test_bad_bounded_parameters(kw, match):
    with pytest.raises(ParameterError, match=match):
        BoundedParams(**kw)


def test_unknown_observer():
    with pytest.raises(ParameterError, match="residual"):
        SimConfig(observer="kalman")


def _cli(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def test_cli_bounded_on_a_rigid_clamp():
    res = _cli("simulate", "--scenario", "rigid-clamp", "--strategy", "bounded", "--json",
               "--strict")
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["strategy"] == "bounded" and s["outcome"] == "escaped" and s["criterion_met"]


def test_cli_observer_option():
    res = _cli("simulate", "--observer", "residual", "--strategy", "none", "--duration", "11",
               "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["free_motion_peak_estimated_momentum_Ns"] == 0.0
    bad = _cli("simulate", "--observer", "kalman")
    assert bad.exit_code == 2 and "Traceback" not in bad.output
