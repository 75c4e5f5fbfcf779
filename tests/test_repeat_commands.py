"""The commands the report prints to repeat or repair a run carry every option the run used:
followed, they reproduce its configuration (the criterion, the environment, the scenario, the
step and the non-idealities), not just its strategy."""

from __future__ import annotations

import json
import shlex

import h5py
import pytest
from click.testing import CliRunner

from momsafe_cli.cli import cli
from momsafe_cli.criteria import criterion_inputs, criterion_record
from momsafe_cli.report.collect import criteria_command, simulate_flags
from momsafe_cli.sim import SimConfig
from momsafe_cli.sim.config import NonIdeal
from momsafe_cli.sim.scenario import get_scenario


def _record(**kw) -> dict:
    """A criteria.json record, as the pipeline writes it (with its inputs)."""
    inputs = criterion_inputs(**kw)
    return dict(criterion_record(inputs), inputs=inputs)


UPPER_ARM = _record(body_region="upper_arm_elbow", contact="transient", velocity=0.25)
ENERGY = _record(energy=1.25, velocity=0.2)
DIRECT = _record(l_index=(9.0, 11.0))


def _li(crit):
    li = crit["L_index_Ns"]
    return tuple(li) if isinstance(li, list) else (li, li)


CONFIGS = {
    "the paper's clamp, upper-arm criterion": (
        SimConfig(scenario=get_scenario("paper-clamp"), l_index=_li(UPPER_ARM)), UPPER_ARM),
    "another scenario, speed, step, observer and every non-ideality": (
        SimConfig(scenario=get_scenario("rigid-clamp", approach_speed=0.3, duration=14.0),
                  l_index=_li(UPPER_ARM), strategy="none", compensator=False, dt=5e-5,
                  record_dt=2e-3, tissue_scale=3.0, observer="residual", body_region="hand_finger",
                  nonideal=NonIdeal(encoder_resolution=1e-4, encoder_noise=1e-5,
                                    torque_noise=0.01, friction=(0.1, 0.02), model_error=0.05,
                                    delay=1, seed=7)), UPPER_ARM),
    "an energy criterion, another environment": (
        SimConfig(scenario=get_scenario("paper-clamp", approach_speed=0.2),
                  l_index=_li(ENERGY), body_region="hand_finger", strategy="bounded"), ENERGY),
    "L_index given directly": (
        SimConfig(scenario=get_scenario("iso-clamp"), l_index=_li(DIRECT)), DIRECT),
}

#: What a command line cannot set and need not: the tissue comes from --tissue, the criterion
#: record is criteria.json's.
NOT_FLAGS = ("tissue", "tissue_source", "criteria")


@pytest.mark.parametrize("name", list(CONFIGS))
def test_simulate_flags_followed_reproduce_the_configuration(name, tmp_path):
    config, crit = CONFIGS[name]
    want = config.to_dict()
    flags = simulate_flags(want, crit)
    strategy = ["--strategy", config.strategy] + ([] if config.compensator
                                                  else ["--no-compensator"])
    out = tmp_path / "run.h5"
    res = CliRunner().invoke(cli, ["simulate", *strategy, *shlex.split(flags), "-o", str(out)])
    assert res.exit_code == 0, (flags, res.output)
    with h5py.File(out, "r") as f:
        got = json.loads(f.attrs["config"])
    for key in NOT_FLAGS:
        got.pop(key), want.pop(key)
    assert got == want, flags


def test_the_criteria_command_is_the_one_that_wrote_the_record(tmp_path):
    for crit in (UPPER_ARM, ENERGY, DIRECT):  # criteria takes --l-index too
        cmd = criteria_command(crit, str(tmp_path / "c.json"))
        res = CliRunner().invoke(cli, shlex.split(cmd)[1:])
        assert res.exit_code == 0, (cmd, res.output)
        written = json.loads((tmp_path / "c.json").read_text())
        for key in ("E_index_J", "v_c_m_s", "L_index_Ns", "source"):
            assert written[key] == pytest.approx(crit[key]) if isinstance(crit[key], float) \
                else written[key] == crit[key], (cmd, key)
