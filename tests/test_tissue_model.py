"""Tissue model against docs/model.md §1's check values and the analytic constant-k solution."""

import numpy as np
import pytest

from momsafe_cli.errors import ParameterError
from momsafe_cli.tissue import (
    TABLE_I,
    TissueParams,
    closed_form_force,
    ramp_hold_compression,
    rate_form_force,
)


def _ramp_hold(fs=1000.0, t_end=5.128):
    t = np.arange(0.0, t_end + 0.5 / fs, 1.0 / fs)
    return t, ramp_hold_compression(t, 250.0, 32.0)


def test_check_values_model_md():
    t, d = _ramp_hold()
    force = rate_form_force(t, d, TABLE_I)
    i = int(np.argmax(force))
    assert force[i] == pytest.approx(14.281, abs=1e-3)
    assert t[i] == pytest.approx(0.128, abs=1e-9)
    f1, f5 = np.interp([1.128, 5.128], t, force)
    assert f1 == pytest.approx(10.841, abs=1e-3)
    assert f5 == pytest.approx(10.410, abs=1e-3)
    # Spring alone at 32 mm.
    assert TABLE_I.gamma1 * 32.0 ** 3 == pytest.approx(10.191, abs=1e-3)


def test_second_order_convergence():
    """Halving the sample interval cuts the peak-force error by about 4 (mid-point k)."""
    ref = 14.281216626754  # high-precision ODE solution (rtol 1e-12)
    errs = []
    for fs in (250.0, 500.0, 1000.0):
        t, d = _ramp_hold(fs, 0.2)
        errs.append(abs(rate_form_force(t, d, TABLE_I).max() - ref))
    assert 3.0 < errs[0] / errs[1] < 5.0
    assert 3.0 < errs[1] / errs[2] < 5.0


def test_forms_agree_for_constant_k():
    """With exponents 0 the stiffnesses are constant and eq. 22 is exact."""
    t, d = _ramp_hold(2000.0, 3.0)
    p = TissueParams(0.3, 0.1, 0.5, 0.4, 0.04)  # k1 [N/mm], k2, k3 [N/mm] for n = 0
    exps = (0.0, 0.0, 0.0)
    ode = rate_form_force(t, d, p, exps)
    closed = closed_form_force(t, p, 250.0, 32.0, exps)
    assert np.max(np.abs(ode - closed)) < 1e-9


def test_branch_reset_and_unilateral():
    t = np.linspace(0, 1, 1001)
    d = np.where(t < 0.5, 250 * t, 250 * (1 - t) - 200.0)  # ramp in, then pull out
    force = rate_form_force(t, d, TABLE_I)
    assert np.all(force >= 0)
    assert np.all(force[t > 0.5] == 0)


def test_bad_parameters():
    with pytest.raises(ParameterError):
        TissueParams(-1.0, 1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError):  # ParameterError is a ValueError too
        TissueParams(1.0, float("nan"), 1.0, 1.0, 1.0)
