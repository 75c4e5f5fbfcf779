"""The closed loop over a URDF chain (sim/chain_kernel.py, docs/model.md §12) against the
closed-form 2R kernel: the paper's 2R read from its URDF runs the same ``paper-clamp`` as the
fast path, for every strategy (the two differ by rounding only)."""

import json
import math

import numpy as np
import pytest

from momsafe_cli.errors import InputError, ParameterError
from momsafe_cli.sim.closed_loop import case_config, simulate
from momsafe_cli.sim.config import CASES, NonIdeal, SimConfig

#: Summaries agree to this relative tolerance; a figure that is zero to rounding on one path
#: (a final speed of 1e-13 m/s) to this absolute one in its own unit.
REL, ABS = 1e-6, 1e-9


def _close(key, a, b):
    if isinstance(a, (list, tuple)):
        assert len(a) == len(b), key
        for x, y in zip(a, b):
            _close(key, x, y)
    elif isinstance(a, float) and math.isfinite(a):
        assert isinstance(b, float) and abs(a - b) <= REL * abs(a) + ABS, (key, a, b)
    else:
        assert a == b, (key, a, b)


@pytest.fixture(scope="module")
def runs():
    out = {}
    for case in CASES:
        fast = simulate(case_config(case))
        chain = simulate(case_config(case, robot="paper-2r"))
        out[case] = (fast, chain)
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_paper_2r_urdf_reproduces_the_closed_form_kernel(runs, case):
    fast, chain = runs[case]
    assert fast.success and chain.success
    assert set(chain.summary) - set(fast.summary) == {"robot", "effective_mass_kg"}
    assert fast.summary["peak_force_N"] > 1.0                # the run reaches the contact
    for key, a in fast.summary.items():
        _close(key, a, chain.summary[key])
    for name, sig in fast.signals.items():
        other = chain.signals[name]
        assert sig.shape == other.shape, name
        peak = np.nanmax(np.abs(sig)) if np.isfinite(sig).any() else 0.0
        both = np.isfinite(sig)
        assert (both == np.isfinite(other)).all(), name
        assert np.abs(sig[both] - other[both]).max(initial=0.0) <= 1e-6 * peak + 1e-12, name


def test_unsupported_on_the_chain_is_one_clear_error():
    with pytest.raises(ParameterError, match="does not model non-idealities"):
        SimConfig(robot="paper-2r", nonideal=NonIdeal(delay=2))
    with pytest.raises(InputError, match="unknown robot"):
        SimConfig(robot="no-such-arm")


def test_robot_round_trips_through_the_stored_config():
    c = SimConfig(robot="paper-2r")
    assert SimConfig.from_dict(c.to_dict()).robot == "paper-2r"
    assert "robot" not in SimConfig().to_dict()          # the 2R's stored runs unchanged


def _cli(*args):
    from click.testing import CliRunner

    from momsafe_cli.cli import cli

    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def test_cli_robot_path_json_and_run_file(tmp_path):
    """``--robot paper-2r`` runs the chain's loop: the same summary as the fast path, a run
    file that stores the robot."""
    import h5py

    out = tmp_path / "run.h5"
    res = _cli("simulate", "--robot", "paper-2r", "--duration", "11", "--json", "-o", str(out))
    assert res.exit_code == 0, res.output
    fast = _cli("simulate", "--duration", "11", "--json")
    a, b = json.loads(fast.output), json.loads(res.output)
    assert b["peak_force_N"] > 1.0
    _close("peak_force_N", a["peak_force_N"], b["peak_force_N"])
    _close("final_position_mm", a["final_position_mm"], b["final_position_mm"])
    with h5py.File(out) as f:
        assert f["signals/theta"].shape[1] == 2
        assert json.loads(f.attrs["config"])["robot"] == "paper-2r"


@pytest.mark.parametrize("args,needle", [
    (("--robot", "panda"), "panda has 7 joints"),
    (("--robot", "no-such.urdf"), "no-such.urdf"),
    (("--robot", "paper-2r", "--delay", "1"), "does not model non-idealities"),
])
def test_cli_robot_refusals_are_one_line(args, needle, tmp_path):
    res = _cli("simulate", *args, "-o", str(tmp_path / "x.h5"))
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.strip().splitlines() if ln]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in res.output
    assert not (tmp_path / "x.h5").exists()
