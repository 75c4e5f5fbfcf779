"""The axes a robustness map can vary, and how one value of each enters a run.

An axis is given as ``NAME=START:STOP:NUM[:log]`` (NUM values from START to STOP, evenly or
logarithmically spaced), ``NAME=V1,V2,...`` (listed values) or, for ``body_region``,
``body_region=all`` or a list of region names.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from momsafe_cli.criteria import ISO_TS_15066_BODY_MODEL
from momsafe_cli.errors import ConfigError, ParameterError, quote
from momsafe_cli.ranges import RANGES, check_range
from momsafe_cli.units import unit

#: Axis name -> (unit, description, integer?).  ``body_region`` is categorical.
AXES = {
    "tissue_scale": ("-", "environment stiffness scale (tissue γ1..γ3, spring or rigid k)", False),
    "velocity": ("m/s", "approach (contact) velocity v_c", False),
    "l_index": ("N*s", "momentum limit L_index (both axes)", False),
    "body_region": ("", "ISO/TS 15066 body region (spring k, F_max, m_H, L_index)", False),
    "k1": ("1/s^2", "observer gain K1 (both axes)", False),
    "k2": ("1/s", "observer gain K2 (both axes)", False),
    "encoder_noise": ("rad", "encoder noise σ", False),
    "model_error": ("-", "controller mass model error (1 + F) x", False),
    "delay": ("steps", "torque delay", True),
}
MAX_AXES = 3

#: Memory a map needs per cell and strategy where its chunks are joined [bytes]: its row
#: (1.3 kB measured, 25 fields), its record in the chunk file read back and its line in the
#: tables map.csv and map.h5 are written from.
CELL_BYTES = 4096
#: Where the machine's memory cannot be read [bytes].
_ASSUMED_MEMORY = 8 << 30


def max_cells() -> int:
    """Most cells x strategies a map may have on this machine: a quarter of its memory at
    :data:`CELL_BYTES` each (about a million on 16 GB), at least 10,000."""
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        memory = _ASSUMED_MEMORY
    return max(10_000, memory // 4 // CELL_BYTES)


def too_many_cells(n: int, what: str) -> str:
    """The refusal of a map of ``n`` cells x strategies (``what`` says what asked for them)."""
    return (f"{what}: {n:,} cells x strategies is more than a map holds on this machine "
            f"({max_cells():,}: a quarter of its memory at {CELL_BYTES // 1024} kB a cell); "
            "split it into several maps (ranges of an axis) and run them as chunks on a Dask "
            "cluster (--executor dask --scheduler ADDR)")


@dataclass(frozen=True)
class Axis:
    """One axis of a map: its name, its values (numbers, or region names), its spacing."""

    name: str
    values: tuple
    log: bool = False

    @property
    def unit(self) -> str:
        return AXES[self.name][0]

    @property
    def categorical(self) -> bool:
        return self.name == "body_region"

    @property
    def label(self) -> str:
        """Axis label with its unit as a reader sees it, e.g. ``l_index [N·s]``."""
        return f"{self.name} [{unit(self.unit)}]" if self.unit else self.name

    def to_dict(self) -> dict:
        return {"name": self.name, "values": list(self.values), "log": self.log,
                "unit": self.unit}


def _number(text: str, where: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ConfigError(f"{where}: {quote(text)} is not a number") from None
    if not math.isfinite(v):
        raise ConfigError(f"{where}: {quote(text)} is not a finite number")
    return v


def parse_axis(text: str) -> Axis:
    """An axis from ``NAME=START:STOP:NUM[:log]``, ``NAME=V1,V2,...`` or
    ``body_region=all|NAME,NAME``."""
    name, sep, spec = text.partition("=")
    name = name.strip()
    where = f"--vary {text}"
    if not sep or not spec.strip():
        raise ConfigError(f"{where}: expected NAME=START:STOP:NUM[:log] or NAME=V1,V2,...")
    if name not in AXES:
        raise ConfigError(f"{where}: unknown axis {quote(name)}; valid: {', '.join(AXES)}")
    spec = spec.strip()
    if name == "body_region":
        regions = (tuple(ISO_TS_15066_BODY_MODEL) if spec == "all"
                   else tuple(s.strip() for s in spec.split(",")))
        bad = [r for r in regions if r not in ISO_TS_15066_BODY_MODEL]
        if bad:
            raise ConfigError(f"{where}: unknown body region {quote(bad[0])}; valid: "
                              f"{', '.join(ISO_TS_15066_BODY_MODEL)}")
        return Axis(name, regions)
    if ":" in spec:
        parts = spec.split(":")
        log = len(parts) == 4 and parts[3].strip().lower() == "log"
        if len(parts) not in (3, 4) or (len(parts) == 4 and not log):
            raise ConfigError(f"{where}: a range is START:STOP:NUM or START:STOP:NUM:log")
        start, stop = _number(parts[0], where), _number(parts[1], where)
        num = _number(parts[2], where)
        if num != int(num) or num < 2:
            raise ConfigError(f"{where}: NUM must be a whole number >= 2, got {quote(parts[2])}")
        if num > max_cells():  # before the grid is built: 1e8 values would take minutes and 4 GB
            raise ConfigError(too_many_cells(int(num), where))
        if log and (start <= 0 or stop <= 0):
            raise ConfigError(f"{where}: a log range needs START and STOP > 0")
        values = (np.geomspace(start, stop, int(num)) if log
                  else np.linspace(start, stop, int(num)))
        axis = Axis(name, tuple(float(v) for v in values), log)
    else:
        axis = Axis(name, tuple(_number(v, where) for v in spec.split(",")))
    _check_values(axis, where)
    return axis


def _check_values(axis: Axis, where: str) -> None:
    if len(set(axis.values)) != len(axis.values):
        raise ConfigError(f"{where}: repeated values")
    if AXES[axis.name][2] and any(v != int(v) or v < 0 for v in axis.values):
        raise ConfigError(f"{where}: {axis.name} takes whole numbers >= 0")
    if axis.name in ("k1", "k2") and any(v <= 0 for v in axis.values):
        raise ConfigError(f"{where}: {axis.name} must be > 0")
    if axis.name in RANGES:  # the range a run takes (momsafe_cli/ranges.py), refused now
        for v in axis.values:
            try:
                check_range(axis.name, v)
            except ParameterError as exc:
                raise ConfigError(f"{where}: {exc}") from None


def axis_from_values(name: str, values, log: bool = False, where: str = "[map]") -> Axis:
    """An axis from a name and a list of values (pipeline files)."""
    if name not in AXES:
        raise ConfigError(f"{where}: unknown axis {quote(name)}; valid: {', '.join(AXES)}")
    if name == "body_region":
        return parse_axis(f"body_region={','.join(values)}")
    axis = Axis(name, tuple(float(v) for v in values), log)
    _check_values(axis, where)
    return axis
