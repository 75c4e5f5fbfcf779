"""The declared slot tables (momsafe_cli/sim/slots.py): the kernel's index constants are the
tables', the mirrors of the arm's and the tissue's parameter names agree with their homes, and
the widths follow the declared dimensions."""

import inspect
import subprocess
import sys
from pathlib import Path

import pytest

from momsafe_cli.robot.arm import ARM_FIELDS, ARM_UNITS
from momsafe_cli.sim import kernel as K
from momsafe_cli.sim import slots
from momsafe_cli.tissue.model import PARAM_NAMES, PARAM_UNITS


def test_the_kernels_constants_are_the_generated_block():
    """The block in the kernel's source is what the tables generate now (a table edited without
    ``--write`` fails here and at the kernel's import), and the module holds its values."""
    source = inspect.getsource(K)
    assert slots.generated_block(source) == slots.constants_source()
    for name, value in slots.constants().items():
        assert getattr(K, name) == value, name


def test_a_stale_block_is_refused():
    namespace = dict(slots.constants())
    slots.check_constants(namespace)
    namespace["P_KP_Y"] += 1
    with pytest.raises(RuntimeError, match="stale.*P_KP_Y.*--write"):
        slots.check_constants(namespace)


def test_the_parameter_blocks_mirror_their_homes():
    assert tuple(n for n, _u in slots.ARM_PARTS) == ARM_FIELDS
    assert dict(slots.ARM_PARTS) == ARM_UNITS
    assert tuple(n for n, _u in slots.TISSUE_PARTS) == PARAM_NAMES
    assert dict(slots.TISSUE_PARTS) == PARAM_UNITS


def test_every_slot_has_a_unit_and_a_description():
    tables = (slots.PARAM_SLOTS, slots.SIGNAL_SLOTS, slots.SUMMARY_SLOTS,
              slots.STATE_HEADER_SLOTS, slots.STATE_FLOAT_SLOTS, slots.STATE_INT_SLOTS,
              slots.STATE_BOOL_SLOTS)
    for table in tables:
        for s in table:
            assert s.unit and s.description, s.name
    for table in (slots.P_NAMES, slots.S_NAMES, slots.STATE_NAMES):
        assert len(set(table)) == len(table)


@pytest.mark.parametrize("dims", [slots.Dims(7, 3), slots.Dims(6, 3), slots.Dims(1, 1)])
def test_widths_follow_the_dimensions(dims):
    """Joint signals take one row per joint, task signals one per task coordinate; vector
    parameters one component per label."""
    cols = slots.columns(slots.SIGNAL_SLOTS, dims)
    for name in ("theta", "dtheta", "tau", "tau_ext", "tau_hat"):
        assert cols[name][1] == dims.n_joints
    for name in ("x", "x_d", "F_ext", "L_ext", "L_hat", "F_hat", "dx", "contact_point",
                 "F_contact", "L_contact"):
        assert cols[name][1] == dims.task_dim
    for name in ("t", "delta", "human_shift", "L_bound"):
        assert cols[name][1] == 1
    p = slots.names(slots.PARAM_SLOTS, dims)
    assert [n for n in p if n.startswith("kp_")] == [f"kp_{a}" for a in "xyz"[:dims.task_dim]]
    assert [n for n in p if n.startswith("theta")] == [
        f"theta{i}_0" for i in range(1, dims.n_joints + 1)]
    c = slots.constants(dims)
    assert c["N_SIG"] == 4 + 5 * dims.n_joints + 11 * dims.task_dim
    assert c["N_P"] == len(p) and c["R_X"] == 1 + 2 * dims.n_joints
    rows = sorted(v for k, v in c.items() if k.startswith("R_"))
    assert rows == sorted(first for first, _w in cols.values())


def test_the_2r_layouts_are_the_kernels():
    assert slots.P_NAMES == K.P_NAMES and K.N_P == len(K.P_NAMES)
    assert K.SIGNALS == tuple((s.name, s.size(slots.PLANAR_2R), s.unit, s.description)
                              for s in slots.SIGNAL_SLOTS)
    assert K.N_STATE == len(K.STATE_NAMES) == 1 + K.N_X_FLOAT + K.N_X_INT + K.N_X_BOOL


def test_describing_a_run_does_not_import_the_compiled_loop():
    """sim/config.py reads the slot tables, not the kernel: building, packing and describing a
    configuration imports neither the kernel nor the module that runs it."""
    code = ("import sys\n"
            "from momsafe_cli.sim import SimConfig, get_scenario\n"
            "from momsafe_cli.sim import slots\n"
            "cfg = SimConfig(scenario=get_scenario('link-clamp'), strategy='bounded')\n"
            "assert cfg.packed().shape == (len(slots.P_NAMES),) and cfg.to_dict()\n"
            "print(sorted(m for m in ('momsafe_cli.sim.kernel', 'momsafe_cli.sim.closed_loop')\n"
            "             if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=Path(__file__).parents[1])
    assert out.stdout.strip() == "[]"
