"""Outcomes that mean what they say (docs/model.md §5.6): a human is `escaped` only once the
contact has ended or the arm has withdrawn at least half-way out of the clamp's commanded
compression, and an arm at rest deeper inside a tissue that relaxed under it is `pinned`,
whatever its force."""

import pytest

from momsafe_cli.maps.figures import OUTCOME_COLOURS
from momsafe_cli.maps.grid import _row
from momsafe_cli.report.checks import subject_checks
from momsafe_cli.sim import SimConfig, case_config, get_scenario
from momsafe_cli.sim.closed_loop import (
    ESCAPE_DEPTH_FRACTION,
    ESCAPE_FORCE,
    OUTCOMES,
    commanded_depth_mm,
    final_depth_mm,
    outcome,
    summary_of,
)
from momsafe_cli.sim.kernel import OK
from momsafe_cli.sim.scenario import with_approach_speed
from momsafe_cli.tissue.model import TABLE_I, TissueParams

#: Table I with its equilibrium spring γ1 cut 100-fold: the force relaxes under a held
#: compression to a fraction of a newton (as an elastomer's fit does).
RELAXING = TissueParams(gamma1=TABLE_I.gamma1 / 100, gamma2=TABLE_I.gamma2,
                        gamma3=TABLE_I.gamma3, c2=TABLE_I.c2, c3=TABLE_I.c3)


def _summary(case, tissue=TABLE_I, scale=1.0, velocity=0.25, scenario="paper-clamp"):
    sc = with_approach_speed(get_scenario(scenario), velocity)
    return summary_of(case_config(case, SimConfig(scenario=sc, tissue=tissue,
                                                  tissue_scale=scale)))


@pytest.mark.parametrize("force", [1e-6, 0.01, 0.2, 0.49])
@pytest.mark.parametrize("fraction", [0.51, 0.75, 1.0, 1.02, None])
def test_at_rest_with_force_left_and_not_withdrawn_is_pinned(force, fraction):
    assert outcome(OK, force, 0.001, 0.01, fraction) == "pinned"


@pytest.mark.parametrize("fraction", [-0.5, 0.0, 0.03, 0.35, ESCAPE_DEPTH_FRACTION, 1.0, None])
def test_no_force_left_is_escaped_and_so_is_an_arm_withdrawn_half_way(fraction):
    assert outcome(OK, 0.0, 0.001, 0.01, fraction) == "escaped"
    if fraction is not None and fraction <= ESCAPE_DEPTH_FRACTION:
        assert outcome(OK, 0.3, 0.001, 0.01, fraction) == "escaped"


def test_the_other_outcomes_come_first():
    assert outcome(1, 0.0, 0.0, 0.0, 30.0) == "diverged"
    assert outcome(OK, ESCAPE_FORCE, 0.0, 0.0, 30.0) == "clamped"
    assert outcome(OK, 0.2, 0.1, 0.01, 30.0) == "moving"      # not at rest yet
    assert outcome(OK, 0.0, 0.0, 0.5, None) == "moving"
    assert set(OUTCOME_COLOURS) == {*OUTCOMES, "failed"}     # the map draws every one


@pytest.mark.parametrize("case", ["adjust", "none", "safe-stop", "bounded"])
@pytest.mark.parametrize("scale, velocity", [(0.5, 0.1), (1.0, 0.25), (2.0, 0.4), (1.0, 0.4)])
def test_a_relaxing_tissue_leaves_the_human_pinned_not_escaped(case, scale, velocity):
    """The arm ends ~32 mm inside, at rest, with the force relaxed under 0.5 N: every
    strategy, tissue scale and speed (reported `escaped` before: the force alone decided)."""
    s = _summary(case, RELAXING, scale, velocity)
    depth = s["diagnostics"]["final_depth_mm"]
    assert 0.0 < s["final_force_N"] < ESCAPE_FORCE
    assert depth > 30.0 and s["diagnostics"]["commanded_depth_mm"] == pytest.approx(32.4)
    assert s["outcome"] == "pinned", (s["outcome"], s["outcome_reason"])
    assert f"{depth:.3g} mm inside (of 32.4 mm commanded)" in s["outcome_reason"]
    assert not _row(s)["safe"]  # a map counts a pinned human unsafe


@pytest.mark.parametrize("case, scale", [("adjust", 1.0), ("adjust", 2.0), ("bounded", 0.5),
                                         ("bounded", 1.0), ("bounded", 2.0)])
@pytest.mark.parametrize("velocity", [0.1, 0.25, 0.4])
def test_a_contact_that_ended_stays_escaped(case, scale, velocity):
    """Table I tissue: the adjustment or the bounded strategy ends the contact (the force is 0;
    under adjust at × 1 the arm rests 3 mm inside a tissue that has not yet recovered)."""
    s = _summary(case, TABLE_I, scale, velocity)
    assert s["final_force_N"] == 0.0
    assert s["outcome"] == "escaped" and s["outcome_reason"] == ""


@pytest.mark.parametrize("velocity", [0.1, 0.25, 0.4])
def test_an_arm_that_withdrew_half_way_is_escaped_with_force_left(velocity):
    """Table I × 0.5 under adjust: the arm backs off from 32 mm to about 11 mm and rests there
    with a few mN of relaxed tissue force (as the bundled subject S02): released, not held."""
    s = _summary("adjust", TABLE_I, 0.5, velocity)
    depth = s["diagnostics"]["final_depth_mm"]
    assert 0.0 < s["final_force_N"] < 0.05 and 5.0 < depth < ESCAPE_DEPTH_FRACTION * 32.4
    assert s["outcome"] == "escaped"


@pytest.mark.parametrize("case", ["adjust", "none", "bounded"])
def test_a_free_limb_pushed_away_escapes(case):
    s = _summary(case, scenario="free-bump")
    assert s["outcome"] == "escaped" and s["diagnostics"]["final_depth_mm"] is None


def test_final_depth_is_the_penetration_past_the_plane():
    cfg = SimConfig()  # paper-clamp: the plane x = 250 mm, normal (1, 0)
    assert final_depth_mm(cfg, [282.4, 0.0]) == pytest.approx(32.4)
    assert final_depth_mm(cfg, [240.0, 5.0]) == pytest.approx(-10.0)
    assert commanded_depth_mm(cfg) == pytest.approx(32.4)
    oblique = cfg.replace(scenario=get_scenario("oblique-clamp"))
    assert commanded_depth_mm(oblique) == pytest.approx(32.4)
    for name in ("link-clamp", "free-bump"):
        other = cfg.replace(scenario=get_scenario(name))
        assert final_depth_mm(other, [282.4, 0.0]) is None and commanded_depth_mm(other) is None


def test_the_report_fails_the_outcome_check_of_a_pinned_subject():
    s = _summary("adjust", RELAXING)

    class Run:
        summary = s
        diagnostics = s["diagnostics"]
        config: dict = {}
        success = True
        message = "ok"

    fit = {"r2": 0.99, "rmse_N": 0.1,
           "params": {"gamma1": {"value": 1.0, "ci95": [0.9, 1.1]}}}
    checks = {c["id"]: c for c in subject_checks("S01", fit, {"adjust": Run()})}
    assert not checks["outcome"]["passed"] and checks["outcome"]["note"] == "pinned"
