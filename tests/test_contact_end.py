"""How a contact ends (docs/model.md §5.6): the classifier on synthetic force traces of known
frequency and duty, and on runs across scenarios and strategies."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from momsafe_cli.sim import case_config, get_scenario, simulate
from momsafe_cli.sim.config import NonIdeal, SimConfig
from momsafe_cli.sim.contact_end import (
    SETTLED_BAND_FRACTION,
    contact_end,
    oscillation_frequency,
)

RECORD_DT = 1e-3   # the default recording spacing [s]
T = np.arange(0.0, 3.0 + RECORD_DT / 2, RECORD_DT)


def chatter(freq, duty, peak, phase):
    """A contact in for ``duty`` of each period at ``freq``: a half-sine force pulse, 0 out."""
    cycle = (T * freq + phase) % 1.0
    return np.where(cycle < duty, peak * np.sin(np.pi * cycle / duty), 0.0)


@settings(max_examples=150, deadline=None)
@given(st.floats(5.0, 100.0), st.floats(0.2, 0.8), st.floats(2.0, 500.0), st.floats(0.0, 1.0))
def test_chattering_comes_out_with_its_frequency_and_share(freq, duty, peak, phase):
    e = contact_end(T, chatter(freq, duty, peak, phase))
    assert e["contact_end"] == "chattering"
    assert e["chatter_frequency_Hz"] == pytest.approx(freq, rel=0.05)
    # a 1 s window holds a part-period (≤ 1/freq of it off the duty) and samples 1 ms apart
    # put each contact interval off by under two samples
    assert abs(e["contact_share"] - duty) <= 1.0 / freq + 2 * RECORD_DT * freq + 0.01
    assert e["oscillation_frequency_Hz"] == pytest.approx(freq, rel=0.05)
    assert e["final_force_range_N"][0] == 0.0 and e["final_force_range_N"][1] <= peak


@settings(max_examples=100, deadline=None)
@given(st.floats(1.0, 500.0), st.floats(0.0, 0.99), st.integers(0, 2**32 - 1))
def test_a_steady_force_is_settled_at_its_mean(level, ripple, seed):
    band = max(SETTLED_BAND_FRACTION * level, 0.5)
    noise = np.random.default_rng(seed).uniform(-0.5, 0.5, T.size) * ripple * band
    e = contact_end(T, level + noise)
    assert e["contact_end"] == "settled" and e["contact_share"] == 1.0
    assert e["final_force_N"] == pytest.approx(level, abs=band / 2)
    lo, hi = e["final_force_range_N"]
    assert lo - 1e-9 <= e["final_force_N"] <= hi + 1e-9 and e["chatter_frequency_Hz"] is None


@settings(max_examples=100, deadline=None)
@given(st.floats(20.0, 300.0), st.floats(5.0, 80.0), st.floats(0.1, 0.9))
def test_an_oscillation_in_contact_is_unsettled_with_its_frequency(level, freq, depth):
    e = contact_end(T, level * (1.0 + depth * np.sin(2 * np.pi * freq * T)))
    assert e["contact_end"] == "unsettled" and e["contact_share"] == 1.0
    assert e["oscillation_frequency_Hz"] == pytest.approx(freq, rel=0.05)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.0, 2.99), st.floats(0.5, 300.0), st.booleans())
def test_a_contact_that_ends_is_released(t_end, level, one_bounce):
    f = np.where(T < t_end, level, 0.0)
    if one_bounce:   # one re-contact in the last second, then off: still released
        f[(T > 2.2) & (T < 2.25)] = level
    e = contact_end(T, f)
    assert e["contact_end"] == "released"
    assert e["final_force_range_N"][0] == 0.0


@pytest.mark.parametrize("phase", [0.0, 0.3, 0.6])
def test_a_flicker_below_the_escape_force_is_no_chatter(phase):
    e = contact_end(T, chatter(40.0, 0.5, 0.05, phase))
    assert e["contact_end"] in ("settled", "released")


def test_a_sparse_record_is_unresolved():
    t = np.arange(0.0, 3.0, 5e-3)
    assert contact_end(t, np.ones_like(t))["contact_end"] == "unresolved"
    assert contact_end(np.array([]), np.array([]))["contact_end"] == "none"


def test_a_drift_has_no_oscillation_frequency():
    assert oscillation_frequency(T, 10.0 + T) is None


def _summary(name, case, **kw):
    return simulate(case_config(case, SimConfig(scenario=get_scenario(name, **kw)))).summary


@pytest.mark.parametrize("name,case", [("rigid-clamp", "safe-stop"),
                                       ("rigid-clamp", "no-compensator"),
                                       ("paper-clamp", "no-compensator"),
                                       ("oblique-clamp", "none"), ("link-clamp", "none")])
def test_clamps_that_hold_are_settled(name, case):
    s = _summary(name, case)
    assert s["outcome"] == "clamped" and s["contact_end"] == "settled"
    lo, hi = s["final_force_range_N"]
    assert 0.5 < lo <= s["final_force_N"] <= hi < 1.05 * lo + 0.5


@pytest.mark.parametrize("name,case", [("paper-clamp", "adjust"), ("paper-clamp", "bounded"),
                                       ("rigid-clamp", "bounded"), ("iso-clamp", "bounded"),
                                       ("free-bump", "none"), ("link-clamp", "bounded")])
def test_contacts_that_end_are_released(name, case):
    s = _summary(name, case)
    assert s["outcome"] == "escaped" and s["contact_end"] == "released"
    assert s["final_force_N"] == 0.0 and s["contact_share"] == 0.0


@pytest.mark.parametrize("duration", [15.5, 16.0, 17.0])
def test_the_iso_spring_without_compensator_chatters_at_the_papers_step(duration):
    """`iso-clamp --strategy no-compensator --dt 1e-4`: from 14 s the contact breaks and
    re-makes at 41–54 Hz (in contact 64 % of 15–16 s); read over its last second, a run that
    ends then is chattering, not a clamp at a force."""
    cfg = case_config("no-compensator", SimConfig(scenario=get_scenario("iso-clamp",
                                                                        duration=duration),
                                                  dt=1e-4, auto_step=False))
    s = simulate(cfg).summary
    assert s["outcome"] == "chattering" and s["contact_end"] == "chattering"
    assert 40.0 < s["chatter_frequency_Hz"] < 56.0
    assert 0.55 < s["contact_share"] < 0.85
    assert s["final_force_range_N"][0] == 0.0 and s["final_force_range_N"][1] > 100.0


def test_the_iso_spring_run_ends_unsettled_not_held():
    """The same run to 20 s: the contact holds again in its last second, but the force still
    swings at ~57 Hz: unsettled (the docs' "holds at 72 N" was one sample)."""
    cfg = case_config("no-compensator", SimConfig(scenario=get_scenario("iso-clamp"),
                                                  dt=1e-4, auto_step=False))
    s = simulate(cfg).summary
    assert s["contact_end"] == "unsettled" and s["outcome"] == "clamped"
    assert 50.0 < s["oscillation_frequency_Hz"] < 65.0
    lo, hi = s["final_force_range_N"]
    assert hi - lo > 50.0


def test_the_fine_record_behind_a_coarse_one_classifies_the_same():
    """A run recorded every 10 ms is classified from its own 1 ms record (not returned)."""
    base = case_config("no-compensator", SimConfig(scenario=get_scenario("iso-clamp",
                                                                         duration=16.0),
                                                   dt=1e-4, auto_step=False))
    coarse = simulate(base.replace(record_dt=1e-2))
    fine = simulate(base)
    assert coarse.t[1] - coarse.t[0] == pytest.approx(1e-2)
    for k in ("contact_end", "contact_share", "chatter_frequency_Hz", "final_force_N"):
        assert coarse.summary[k] == fine.summary[k]


@pytest.mark.parametrize("seed", [0, 3])
def test_a_safe_stop_against_the_iso_spring_with_imperfections_chatters(seed):
    """`iso-clamp --strategy safe-stop` with the comparison's non-idealities, at the rule's
    step: the contact breaks and re-makes at ~41 Hz to the end (in contact ~63 % of the last
    second): outcome chattering, not clamped."""
    ni = NonIdeal(encoder_resolution=1e-5, torque_noise=0.05, model_error=0.1, delay=1,
                  seed=seed)
    s = simulate(case_config("safe-stop", SimConfig(scenario=get_scenario("iso-clamp"),
                                                    nonideal=ni))).summary
    assert s["outcome"] == "chattering" and s["contact_end"] == "chattering"
    assert 35.0 < s["chatter_frequency_Hz"] < 47.0 and 0.5 < s["contact_share"] < 0.75
