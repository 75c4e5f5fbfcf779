"""Tissue fit: synthetic round trip, CIs, bootstrap, warnings, failures, fit.json loading."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from tissue_helpers import make_tree

from momsafe_cli.errors import ConfigError, FitError, InputError
from momsafe_cli.rawdata import load_subjects
from momsafe_cli.tissue.fit import (
    _ci_from_log,
    _identification_problem,
    _warnings,
    fit_subject,
    load_fit_json,
    residual_autocorrelation,
    validate_fit_dict,
)
from momsafe_cli.tissue.model import PARAM_NAMES, PARAM_UNITS, TABLE_I, TissueParams


@pytest.fixture(scope="module")
def subject(tmp_path_factory):
    tree = make_tree(tmp_path_factory.mktemp("fit") / "raw", n_subjects=1, seed=3)
    return load_subjects(tree)[0]


@pytest.fixture(scope="module")
def result(subject):
    return fit_subject(subject)


def test_round_trip_ten_seeds(tmp_path):
    """synth -> fit recovers γ1, γ3, c3 within 3 %; γ2, c2 inside their CI for >= 9 of 10 seeds."""
    inside = {"gamma2": 0, "gamma3": 0, "c2": 0}
    worst = {n: 0.0 for n in PARAM_NAMES}
    for seed in range(10):
        (s,) = load_subjects(make_tree(tmp_path / f"s{seed}", n_subjects=1, seed=seed))
        doc = fit_subject(s, per_trial=False).to_dict()
        for n in PARAM_NAMES:
            p = doc["params"][n]
            worst[n] = max(worst[n], abs(p["value"] / s.truth[n] - 1.0))
            if n in inside:
                inside[n] += p["ci95"][0] <= s.truth[n] <= p["ci95"][1]
        assert doc["truth"] == pytest.approx(s.truth)
    for n in ("gamma1", "gamma3", "c3"):
        assert worst[n] < 0.03, (n, worst)
    assert inside["gamma2"] >= 9 and inside["c2"] >= 9, inside


def test_schema(result, subject):
    doc = result.to_dict()
    assert list(doc)[:8] == ["subject", "model", "params", "rmse_N", "r2", "n_trials",
                             "warnings", "truth"]
    assert doc["subject"] == "S01" and doc["model"] == "ode" and doc["n_trials"] == 3
    for n in PARAM_NAMES:
        p = doc["params"][n]
        assert p["unit"] == PARAM_UNITS[n]
        assert p["ci95"][0] < p["value"] < p["ci95"][1]
    assert 0.95 < doc["r2"] <= 1.0
    assert doc["rmse_N"] == pytest.approx(np.mean([t.noise_N for t in subject.trials]), rel=0.25)
    assert len(doc["per_trial"]) == 3 and all(r["converged"] for r in doc["per_trial"])
    assert set(doc["trial_spread_cv"]) == set(PARAM_NAMES)
    assert "optimistic" in doc["ci_note"] and doc["ci_method"] == "jacobian-ess"
    assert doc["residual_autocorr_lag1"] > 0.2  # the synthetic noise is AR(1)
    json.dumps(doc, allow_nan=False)


def test_ess_ci_wider_than_iid(result):
    doc = result.to_dict()
    for n in PARAM_NAMES:
        lo, hi = doc["params"][n]["ci95"]
        ilo, ihi = doc["ci95_jacobian_iid"][n]
        assert hi - lo > 1.2 * (ihi - ilo)


def test_autocorrelation_of_ar1():
    rng = np.random.default_rng(0)
    phi = 0.5
    e = np.zeros(200_000)
    w = rng.normal(size=e.size)
    for i in range(1, e.size):
        e[i] = phi * e[i - 1] + w[i]
    rho1, tau = residual_autocorrelation([e])
    assert rho1 == pytest.approx(phi, abs=0.01)
    assert tau == pytest.approx((1 + phi) / (1 - phi), rel=0.05)
    _, tau_white = residual_autocorrelation([w])
    assert tau_white == pytest.approx(1.0, abs=0.05)


def test_bootstrap_blocks_and_trials(subject):
    for method in ("blocks", "trials"):
        doc = fit_subject(subject, n_bootstrap=6, bootstrap_method=method, seed=1,
                          per_trial=False).to_dict()
        assert doc["ci_method"] == "bootstrap"
        assert doc["bootstrap"]["n"] == 6
        assert "ci95_jacobian" in doc
        for n in PARAM_NAMES:
            lo, hi = doc["params"][n]["ci95"]
            assert 0 < lo <= hi


def test_closed_form_model(subject):
    doc = fit_subject(subject, model="closed-form", per_trial=False).to_dict()
    assert doc["model"] == "closed-form"
    assert doc["r2"] > 0.9
    assert all(doc["params"][n]["value"] > 0 for n in PARAM_NAMES)


def test_not_converged_raises(subject):
    with pytest.raises(FitError, match="did not converge"):
        fit_subject(subject, max_nfev=1)


def _cut(subject, n):
    """``subject`` with every fit window cut to ``n`` samples (a hold of n/1000 − 0.13 s)."""
    return dataclasses.replace(subject, trials=[
        dataclasses.replace(t, fit_stop=t.fit_start + n) for t in subject.trials])


def test_short_hold_warns(subject):
    doc = fit_subject(_cut(subject, 2000), per_trial=False).to_dict()
    text = " ".join(doc["warnings"])
    assert "short for the slow branch" in text
    assert "wider than ±50 %" in text


def test_too_short_a_hold_is_a_fit_error(subject):
    """0.4 s of hold cannot determine c2 (tau2 ~ 3.7 s): no estimate rather than a wild one."""
    with pytest.raises(FitError, match="CI of c2 is wider than the whole search range"):
        fit_subject(_cut(subject, 500), per_trial=False)


def test_wide_ci_warning_and_no_bound_warning():
    x = np.log(TABLE_I.as_array())
    p = TissueParams.from_array(np.exp(x))
    ci = {n: (getattr(p, n) * 0.99, getattr(p, n) * 1.01) for n in PARAM_NAMES}
    ci["c3"] = (p.c3 * 0.4, p.c3 * 1.7)
    w = _warnings(p, ci, 6.0)
    assert len(w) == 1 and w[0].startswith("c3: 95 % CI") and "poorly identified" in w[0]


def _bad_forces(subject, how):
    return dataclasses.replace(subject, trials=[
        dataclasses.replace(t, force=how(t.force)) for t in subject.trials])


@pytest.mark.parametrize("how, needle", [
    (lambda f: -f, "worse than a constant force"),         # negated force: was OverflowError
    (lambda f: 0.0 * f, "does not vary over the fit windows"),  # all-zero: was every param at
                                                            # its bound, R^2 NaN (TypeError)
    (lambda f: 1e-3 * f, "at the search bound"),            # force in kN read as N
])
def test_unidentifiable_fit_is_a_fit_error(subject, how, needle):
    with pytest.raises(FitError, match=needle) as info:
        fit_subject(_bad_forces(subject, how), per_trial=False)
    assert info.value.exit_code == 3 and "subject S01" in str(info.value)


def test_bound_is_an_identification_problem():
    x = np.log(TABLE_I.as_array())
    x[0] = np.log(TABLE_I.gamma1 / 1e3)
    jac = np.eye(5)
    problem = _identification_problem(x, np.full(5, 0.01), jac, 0.99)
    assert problem.startswith("gamma1 at the search bound")
    x = np.log(TABLE_I.as_array())
    assert _identification_problem(x, np.full(5, 0.01), jac, 0.99) is None
    assert "rank-deficient" in _identification_problem(x, np.full(5, 0.01),
                                                      np.diag([1, 1, 1, 1, 0.0]), 0.99)
    assert "wider than the whole search range" in _identification_problem(
        x, np.array([0.01, 0.01, 0.01, np.inf, 0.01]), jac, 0.99)


@pytest.mark.parametrize("decimate", [100_000, 1000])
def test_decimation_leaving_too_few_samples_is_refused(subject, decimate):
    """--decimate 100000 gave R^2 = -2.28 and zero-width CIs."""
    with pytest.raises(InputError, match=r"residual samples to fit 5 parameters \(need 50\)"):
        fit_subject(subject, per_trial=False, decimate=decimate)


def test_ci_never_overflows():
    ci = _ci_from_log(np.zeros(5), np.array([1e6, 1.0, 1.0, 1.0, 1.0]))
    assert ci["gamma1"] == (0.0, math.inf)


def test_trial_protocol_overrides_subject_velocity(subject):
    """The closed form uses each trial's own velocity ([trials.<name>] in subject.toml)."""
    base = fit_subject(subject, model="closed-form", per_trial=False).to_dict()
    wrong = dataclasses.replace(subject, protocol={**subject.protocol, "velocity_mm_s": 25.0})
    fixed = dataclasses.replace(wrong, trials=[
        dataclasses.replace(t, protocol=dict(subject.protocol)) for t in subject.trials])
    doc = fit_subject(fixed, model="closed-form", per_trial=False).to_dict()
    for n in PARAM_NAMES:
        assert doc["params"][n]["value"] == pytest.approx(base["params"][n]["value"], rel=1e-9)
    assert doc["sources"][0]["protocol"]["velocity_mm_s"] == 250.0
    assert "protocol" not in base["sources"][0]


# ------------------------------------------------------------------ fit.json loading

def test_load_fit_json_round_trip(result, tmp_path):
    p = tmp_path / "fit.json"
    p.write_text(result.to_json())
    params, doc = load_fit_json(p)
    assert isinstance(params, TissueParams)
    assert params == result.params
    assert doc["subject"] == "S01"
    load_fit_json(p, require_model="ode")
    with pytest.raises(ConfigError, match="expected 'closed-form'"):
        load_fit_json(p, require_model="closed-form")


@pytest.mark.parametrize("mutate, needle", [
    (lambda d: d.update(model="prony"), "unknown tissue model"),
    (lambda d: d.update(format="something-else"), "not a tissue fit"),
    (lambda d: d["params"].pop("c2"), "missing parameter 'c2'"),
    (lambda d: d["params"]["gamma1"].update(value=-1.0), "finite positive"),
    (lambda d: d["params"]["gamma1"].update(value="x"), "finite positive"),
    (lambda d: d["params"]["c3"].update(unit="N*s/m"), "unit"),
    (lambda d: d.pop("params"), "missing 'params'"),
])
def test_load_fit_json_rejects(result, tmp_path, mutate, needle):
    doc = json.loads(result.to_json())
    mutate(doc)
    p = tmp_path / "fit.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=needle):
        load_fit_json(p)


def test_load_fit_json_malformed(tmp_path):
    p = tmp_path / "fit.json"
    p.write_text('{\n  "model": "ode",\n  oops\n}')
    with pytest.raises(ConfigError) as info:
        load_fit_json(p)
    assert info.value.line == 3 and "malformed JSON" in str(info.value)
    with pytest.raises(ConfigError, match="no such fit file"):
        load_fit_json(tmp_path / "missing.json")
    with pytest.raises(ConfigError, match="JSON object"):
        validate_fit_dict([1, 2])
