"""The ranges a run's options must lie in: beyond them a run answers no question of this model
and only costs time and memory (``--velocity 1e9``, ``--tissue-scale 1e300``, ``--delay``
of a billion steps: 16 GB).

One table, :data:`RANGES`, checked by :func:`check_range` where a run is configured
(:class:`~momsafe_cli.sim.config.SimConfig`, :class:`~momsafe_cli.sim.config.NonIdeal`, the
scenario's approach speed), and by the same function where a pipeline file or a map axis
gives the value, so that a bad value is refused before anything runs, naming where it came
from.  The bounds that depend on the run itself (a torque delay within its number of steps,
a record spacing within its duration) are checked by the run's configuration.  Listed in
docs/cli.md ("Ranges").
"""

from __future__ import annotations

import math
import numbers

from momsafe_cli.errors import ParameterError, quote

#: name -> (lowest, highest, unit, what it is).  A lowest bound of 0 is allowed (0 included);
#: any other bound is included too.
RANGES = {
    # a cobot near people moves at a few tenths of a m/s; 5 m/s is beyond any arm's approach
    "velocity": (1e-3, 5.0, "m/s", "the contact velocity v_c, the approach speed"),
    # x 1/1000 to x 1000 the stiffness: from a pillow to steel against the Table I tissue
    "tissue_scale": (1e-3, 1e3, "-", "the environment's stiffness scale"),
    # ISO/TS 15066's regions give 1-60 N*s at their speeds
    "l_index": (1e-3, 1e3, "N*s", "the momentum limit L_index"),
    # 0 is an exact encoder; an encoder step beyond 0.1 rad (6 degrees) reads no motion
    "encoder_resolution": (0.0, 0.1, "rad", "the encoder's step; 0: exact"),
    "encoder_noise": (0.0, 0.1, "rad", "the encoder noise's standard deviation"),
    "torque_noise": (0.0, 1e3, "N*m", "the torque noise's standard deviation"),
    "model_error": (-0.9, 10.0, "-", "the controller's mass model error"),
}

#: The smallest encoder step other than 0 (an exact encoder) [rad]: a step of 1e-300 rad turns
#: every angle into infinity.
MIN_ENCODER_STEP = 1e-9


def range_text(name: str) -> str:
    """``0.001 to 5 m/s`` for ``velocity``."""
    low, high, unit, _ = RANGES[name]
    units = "" if unit == "-" else f" {unit}"
    if name == "encoder_resolution":
        return f"0 or {MIN_ENCODER_STEP:g} to {high:g}{units}"
    return f"{low:g} to {high:g}{units}"


def check_range(name: str, value, where: str | None = None) -> float:
    """``float(value)`` if it lies in the range of option ``name`` (:data:`RANGES`), else a
    :class:`~momsafe_cli.errors.ParameterError` naming ``where`` (default: the name), the
    range and the value."""
    low, high, _unit, what = RANGES[name]
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and \
        math.isfinite(value) and low <= float(value) <= high
    if ok and name == "encoder_resolution" and 0 < value < MIN_ENCODER_STEP:
        ok = False
    if not ok:
        raise ParameterError(f"{where or name} must be {range_text(name)} ({what}), "
                             f"got {quote(value)}")
    return float(value)
