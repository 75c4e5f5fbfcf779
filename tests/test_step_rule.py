"""The step rule (docs/model.md §5.2) and step halving's convergence flag (§6)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from momsafe_cli.errors import ParameterError
from momsafe_cli.sim import case_config, get_scenario, simulate
from momsafe_cli.sim.closed_loop import STEP_HALVING_TOLERANCE, flagged, relative_change
from momsafe_cli.sim.config import (
    CONTACT_STEPS_PER_PERIOD,
    DEFAULT_DT,
    SimConfig,
    contact_step,
    contact_step_bound,
    tissue_tangent_stiffness,
)
from momsafe_cli.tissue.model import DEFAULT_EXPONENTS, TABLE_I

STIFFNESS = st.floats(1.0, 1e9)       # [N/m]: soft tissue to beyond the rigid penalty
MASS = st.floats(0.05, 50.0)          # [kg]


@settings(max_examples=200, deadline=None)
@given(STIFFNESS, STIFFNESS, MASS)
def test_the_step_falls_with_stiffness(k1, k2, m):
    lo, hi = sorted((k1, k2))
    assert contact_step(hi, m) <= contact_step(lo, m)


@settings(max_examples=200, deadline=None)
@given(STIFFNESS, MASS, MASS)
def test_the_step_grows_with_mass(k, m1, m2):
    lo, hi = sorted((m1, m2))
    assert contact_step(k, lo) <= contact_step(k, hi)


@settings(max_examples=300, deadline=None)
@given(STIFFNESS, MASS)
def test_the_step_is_the_largest_halving_that_resolves_the_period(k, m):
    dt = contact_step(k, m)
    period = 2.0 * math.pi / math.sqrt(k / m)
    halvings = math.log2(DEFAULT_DT / dt)
    assert halvings == round(halvings) >= 0          # the paper's 0.1 ms halved j times
    assert dt <= period / CONTACT_STEPS_PER_PERIOD * (1 + 1e-9)
    assert dt == DEFAULT_DT or 2.0 * dt > contact_step_bound(k, m)


def test_the_rule_needs_a_stiffness_and_a_mass():
    assert contact_step(0.0) == DEFAULT_DT
    for bad in ((-1.0, 1.5), (float("inf"), 1.5), (1e6, 0.0)):
        with pytest.raises(ParameterError):
            contact_step(*bad)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 60.0), st.floats(0.0, 60.0), st.floats(0.1, 20.0))
def test_the_tissue_stiffens_with_compression_and_scale(d1, d2, scale):
    lo, hi = sorted((d1, d2))
    k = tissue_tangent_stiffness(TABLE_I, DEFAULT_EXPONENTS, hi, scale)
    assert tissue_tangent_stiffness(TABLE_I, DEFAULT_EXPONENTS, lo, scale) <= k
    assert k == pytest.approx(scale * tissue_tangent_stiffness(TABLE_I, DEFAULT_EXPONENTS, hi))


@pytest.mark.parametrize("scale", [0.5, 1.0, 3.0, 10.0])
@pytest.mark.parametrize("name", ["paper-clamp", "oblique-clamp", "link-clamp", "free-bump"])
def test_tissue_runs_keep_the_papers_step(name, scale):
    assert SimConfig(scenario=get_scenario(name), tissue_scale=scale).dt == DEFAULT_DT


@pytest.mark.parametrize("name,scale,dt", [("rigid-clamp", 1.0, DEFAULT_DT / 8),
                                           ("rigid-clamp", 0.5, DEFAULT_DT / 8),
                                           ("rigid-clamp", 4.0, DEFAULT_DT / 16),
                                           ("iso-clamp", 1.0, DEFAULT_DT / 2)])
def test_stiff_contacts_get_a_step_that_resolves_them(name, scale, dt):
    cfg = SimConfig(scenario=get_scenario(name), tissue_scale=scale)
    assert cfg.dt == dt and cfg.step_warning is None
    rule = cfg.to_dict()["step_rule"]
    assert rule["auto_step"] and rule["resolves_contact"] and cfg.to_dict()["dt_s"] == dt
    # a stored run reads back at the same step
    assert SimConfig.from_dict(cfg.to_dict()).dt == dt


def test_a_given_step_is_kept_with_a_warning():
    cfg = SimConfig(scenario=get_scenario("rigid-clamp"), dt=DEFAULT_DT, auto_step=False)
    assert cfg.dt == DEFAULT_DT
    assert "cannot resolve the rigid contact" in cfg.step_warning
    assert not cfg.to_dict()["step_rule"]["resolves_contact"]
    assert SimConfig(dt=DEFAULT_DT, auto_step=False).step_warning is None


@pytest.mark.parametrize("case", ["safe-stop", "no-compensator", "bounded"])
def test_rigid_clamp_converges_at_the_default_step(case):
    """Every figure moves < 2 % when the rule's step is halved (at the paper's 0.1 ms,
    safe-stop's peak momentum moved 22.5 %)."""
    res = simulate(case_config(case, SimConfig(scenario=get_scenario("rigid-clamp"))),
                   check_step=True)
    sh = res.diagnostics["step_halving"]
    assert sh["converged"], sh["figures"]
    assert all(f["relative_change"] < STEP_HALVING_TOLERANCE for f in sh["figures"].values())
    assert res.summary["dt_s"] == sh["dt_s"] == DEFAULT_DT / 8


def test_a_coarse_step_is_flagged_unconverged():
    cfg = case_config("safe-stop", SimConfig(scenario=get_scenario("rigid-clamp"),
                                             dt=DEFAULT_DT, auto_step=False))
    sh = simulate(cfg, check_step=True).diagnostics["step_halving"]
    peak = sh["figures"]["peak_contact_momentum_Ns"]
    assert not sh["converged"] and not peak["converged"]
    assert peak["relative_change"] > 0.1
    text = flagged("142.7", sh, "peak_contact_momentum_Ns")
    assert text.startswith("142.7 (unconverged: ") and text.endswith(" % at dt/2)")


def test_relative_change_floors_small_forces():
    assert relative_change(0.0, 0.0) == 0.0
    assert relative_change(0.0, 1e-3, 0.5) == pytest.approx(2e-3)
    assert relative_change(0.0, 1e-3) is None
    assert relative_change(None, 1.0) is None
    assert relative_change(10.0, 10.1) == pytest.approx(0.01)
