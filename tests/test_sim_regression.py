"""The 2R closed loop gives what it gave before its layouts were declared and its physics moved
into block functions: summaries within 1e-12 relative and signals within 1e-12 of their peak
of the values recorded with the earlier kernel (tests/data_sim_regression.json), over the
strategies, the scenarios and the non-idealities."""

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from momsafe_cli.sim import SimConfig, get_scenario
from momsafe_cli.sim.closed_loop import _run_arrays, case_config
from momsafe_cli.sim.config import NonIdeal

REFERENCE = json.loads((Path(__file__).with_name("data_sim_regression.json")).read_text())
#: The non-ideality settings of the recorded runs.
SETTINGS = {
    "ideal": {},
    "delay": dict(nonideal=NonIdeal(delay=3)),
    "friction": dict(nonideal=NonIdeal(friction=(0.05, 0.01))),
    "encoder": dict(nonideal=NonIdeal(encoder_resolution=1e-4)),
    "model_error": dict(nonideal=NonIdeal(model_error=0.1)),
    "noisy": dict(nonideal=NonIdeal(encoder_noise=1e-5, torque_noise=0.01, seed=3)),
    "residual": dict(observer="residual"),
    "all": dict(nonideal=NonIdeal(encoder_resolution=1e-5, encoder_noise=1e-5,
                                  torque_noise=0.01, friction=(0.05, 0.01), model_error=0.1,
                                  delay=2, seed=4)),
}


def _nan(values):
    return np.array([np.nan if v is None else v for v in values], dtype=float)


@pytest.mark.parametrize("key", REFERENCE["runs"])
def test_the_2r_runs_as_before(key):
    scenario, case, setting = key.split("|")
    ref = REFERENCE["runs"][key]
    # at the step the values were recorded at (0.1 ms): the step rule for stiff contacts
    # (docs/model.md §5.2) would choose a finer one for the rigid and ISO scenarios
    cfg = case_config(case, SimConfig(scenario=get_scenario(scenario), auto_step=False,
                                      record_dt=REFERENCE["record_dt_s"]), **SETTINGS[setting])
    status, step, rec, summ, _wall = _run_arrays(cfg, cfg.stride)
    assert [status, step] == ref["status"]
    want = _nan(ref["summary"])
    assert np.array_equal(np.isnan(summ), np.isnan(want))
    np.testing.assert_allclose(summ, want, rtol=1e-12, atol=0.0, equal_nan=True)
    n = cfg.n_steps // cfg.stride + 1
    # a diverged run's record ends at its last sample; the recorded values had the unwritten
    # samples after it as zeros
    rec = np.pad(rec, ((0, 0), (0, n - rec.shape[1])))
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # an all-NaN row's peak is NaN
        peaks = np.nanmax(np.abs(rec), axis=1)
    got = np.column_stack([peaks, rec[:, n // 3], rec[:, 2 * n // 3], rec[:, -1]])
    sig = np.array([_nan(r) for r in ref["signals"]])
    assert got.shape == sig.shape
    peak = np.where(np.isnan(sig[:, :1]), 1.0, np.maximum(sig[:, :1], 1e-300))
    assert np.array_equal(np.isnan(got), np.isnan(sig))
    assert np.nanmax(np.abs(got - sig) / peak) <= 1e-12
