"""A map's specification, its cells, and one cell's run (the same closed loop as
``momsafe simulate``, built by :func:`momsafe_cli.sim.inputs.sim_config`)."""

from __future__ import annotations

import itertools
import logging
import math
from collections import Counter
from dataclasses import dataclass, field

from momsafe_cli.criteria import criterion_inputs, criterion_record
from momsafe_cli.errors import ConfigError, MomsafeError, ParameterError, quote
from momsafe_cli.maps.axes import MAX_AXES, axis_from_values, max_cells, too_many_cells
from momsafe_cli.maps.snapshot import cell_summary
from momsafe_cli.ranges import check_range
from momsafe_cli.sim.config import CASES, DEFAULT_BODY_REGION, NonIdeal
from momsafe_cli.sim.inputs import sim_config
from momsafe_cli.sim.scenario import SCENARIOS

log = logging.getLogger(__name__)

#: Per-cell figures, in CSV column order after the strategy and the axes (docs/maps.md).
FIELDS = ("outcome", "safe", "delivered_over_L_index", "peak_contact_momentum_Ns",
          "peak_contact_momentum_x_Ns", "peak_contact_momentum_y_Ns", "L_index_Ns",
          "peak_estimated_momentum_Ns", "peak_force_N", "force_limit_N", "force_over_limit",
          "final_force_N", "criterion_met", "force_criterion_met", "first_contact_s",
          "engaged_s", "max_retreat_mm", "end_s", "free_motion_peak_estimated_momentum_Ns",
          "observer_rms_error_Ns", "outcome_reason", "error")


@dataclass(frozen=True)
class MapSpec:
    """What a map runs.

    Parameters
    ----------
    axes : tuple of Axis
        1 to 3 axes (:mod:`momsafe_cli.maps.axes`), distinct names.
    strategies : tuple of str
        Comparison cases (``adjust``, ``none``, ``no-compensator``, ``safe-stop``, ...).
    scenario : str
        Scenario name.
    l_index : float, optional
        Momentum limit [N*s] (both axes); None: from the cell's body region (2E/v_c).
    body_region : str
        Region where no ``body_region`` axis sets it.
    contact : str
        Contact type of a region's criterion (``transient`` | ``quasi-static``).
    velocity : float
        Approach velocity [m/s] where no ``velocity`` axis sets it.
    tissue : str, optional
        ``table1`` or a fit.json (the tissue environment).
    tissue_scale : float
        Stiffness scale [-] where no ``tissue_scale`` axis sets it.
    dt : float, optional
        Control step [s] (default the simulation's).
    """

    axes: tuple = ()
    strategies: tuple = ("adjust",)
    scenario: str = "paper-clamp"
    l_index: float | None = None
    body_region: str = DEFAULT_BODY_REGION
    contact: str = "transient"
    velocity: float = 0.25
    tissue: str | None = None
    tissue_scale: float = 1.0
    dt: float | None = None
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        if not 1 <= len(self.axes) <= MAX_AXES:
            raise ConfigError(f"a map has 1 to {MAX_AXES} axes (--vary), got {len(self.axes)}")
        names = [a.name for a in self.axes]
        if len(set(names)) != len(names):
            raise ConfigError(f"an axis is given twice: {', '.join(names)}")
        if "l_index" in names and self.l_index is not None:
            raise ConfigError("give L_index either as an axis or as --l-index, not both")
        if not self.strategies:
            raise ConfigError("a map needs at least one strategy")
        for s in self.strategies:
            if s not in CASES:
                raise ConfigError(f"unknown strategy {quote(s)}; valid: {', '.join(CASES)}")
        if len(set(self.strategies)) != len(self.strategies):
            raise ConfigError("a strategy is given twice")
        if self.scenario not in SCENARIOS:
            raise ConfigError(f"unknown scenario {quote(self.scenario)}; valid: "
                              f"{', '.join(SCENARIOS)}")
        if self.l_index is not None and not (math.isfinite(self.l_index) and self.l_index > 0):
            raise ConfigError(f"L_index must be > 0 [N*s], got {quote(self.l_index)}")
        for name in ("velocity", "tissue_scale"):
            try:
                check_range(name, getattr(self, name))
            except ParameterError as exc:
                raise ConfigError(str(exc)) from None
        if self.n_cells * len(self.strategies) > max_cells():   # before any cell is listed
            raise ConfigError(too_many_cells(self.n_cells * len(self.strategies),
                                             " x ".join(f"{len(a.values):,} {a.name}"
                                                        for a in self.axes)
                                             + f" x {len(self.strategies)} strateg"
                                             + ("y" if len(self.strategies) == 1 else "ies")))

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a.values) for a in self.axes)

    @property
    def n_cells(self) -> int:
        return math.prod(self.shape)

    def cells(self) -> list[dict]:
        """Every cell as {axis name: value}, the last axis fastest (C order)."""
        names = [a.name for a in self.axes]
        return [dict(zip(names, combo)) for combo in
                itertools.product(*(a.values for a in self.axes))]

    def to_dict(self) -> dict:
        return {"axes": [a.to_dict() for a in self.axes], "strategies": list(self.strategies),
                "scenario": self.scenario, "l_index_Ns": self.l_index,
                "body_region": self.body_region, "contact": self.contact,
                "velocity_m_s": self.velocity, "tissue": self.tissue,
                "tissue_scale": self.tissue_scale, "dt_s": self.dt}

    @classmethod
    def from_dict(cls, d: dict) -> MapSpec:
        return cls(axes=tuple(axis_from_values(a["name"], a["values"], a.get("log", False))
                              for a in d["axes"]),
                   strategies=tuple(d["strategies"]), scenario=d["scenario"],
                   l_index=d.get("l_index_Ns"), body_region=d["body_region"],
                   contact=d["contact"], velocity=d["velocity_m_s"], tissue=d.get("tissue"),
                   tissue_scale=d.get("tissue_scale", 1.0), dt=d.get("dt_s"))


def cell_config(spec: MapSpec, strategy: str, cell: dict):
    """The :class:`~momsafe_cli.sim.SimConfig` of one cell and strategy."""
    velocity = float(cell.get("velocity", spec.velocity))
    region = cell.get("body_region", spec.body_region)
    l_index = cell.get("l_index", spec.l_index)
    inputs = criterion_inputs(l_index=l_index, body_region=None if l_index else region,
                              contact=spec.contact, velocity=velocity)
    gains = {name: cell[key] for key, name in (("k1", "K1"), ("k2", "K2")) if key in cell}
    nonideal = NonIdeal(encoder_noise=float(cell.get("encoder_noise", 0.0)),
                        model_error=float(cell.get("model_error", 0.0)),
                        delay=int(cell.get("delay", 0)))
    return sim_config(criterion=criterion_record(inputs), tissue=spec.tissue, case=strategy,
                      scenario=spec.scenario, velocity=velocity, dt=spec.dt, point=gains,
                      tissue_scale=float(cell.get("tissue_scale", spec.tissue_scale)),
                      body_region=region, nonideal=nonideal)


def _row(summary: dict) -> dict:
    li = min(summary["L_index_Ns"])
    peak = summary["peak_contact_momentum_Ns"]
    f_peak, f_lim = summary["peak_force_N"], summary["force_limit_N"]
    px, py = summary["peak_contact_momentum_per_axis_Ns"]
    safe = bool(summary["criterion_met"] and summary["force_criterion_met"]
                and summary["outcome"] not in ("diverged", "clamped", "chattering", "pinned"))
    return {"outcome": summary["outcome"], "safe": safe,
            "delivered_over_L_index": None if peak is None else peak / li,
            "peak_contact_momentum_Ns": peak, "peak_contact_momentum_x_Ns": px,
            "peak_contact_momentum_y_Ns": py, "L_index_Ns": li,
            "peak_estimated_momentum_Ns": summary["peak_estimated_momentum_Ns"],
            "peak_force_N": f_peak, "force_limit_N": f_lim,
            "force_over_limit": None if f_peak is None else f_peak / f_lim,
            "final_force_N": summary["final_force_N"],
            "criterion_met": summary["criterion_met"],
            "force_criterion_met": summary["force_criterion_met"],
            "first_contact_s": summary["first_contact_s"], "engaged_s": summary["engaged_s"],
            "max_retreat_mm": summary["max_retreat_mm"], "end_s": summary["end_s"],
            "free_motion_peak_estimated_momentum_Ns":
                summary["free_motion_peak_estimated_momentum_Ns"],
            "observer_rms_error_Ns": summary["observer_rms_error_Ns"],
            "outcome_reason": summary["outcome_reason"], "error": ""}


def failed_row(message: str) -> dict:
    """The row of a cell that could not run: every figure empty, the reason in ``error``."""
    row = dict.fromkeys(FIELDS)
    row.update(outcome="failed", safe=False, error=message, outcome_reason="")
    return row


def run_cells(spec: MapSpec, strategy: str, cells: list[dict],
              snapshot: bool = True) -> list[dict]:
    """Run ``cells`` under ``strategy`` (summaries only: no signals are recorded); a cell that
    cannot run gets :func:`failed_row` with the reason and never stops the others.

    With ``snapshot`` the cells resume from the pre-contact motion of their group, run once
    per process (:mod:`momsafe_cli.maps.snapshot`): the same rows bitwise, in less than half
    the time; without, every cell runs from the start.
    """
    rows: list[dict] = []
    how: Counter = Counter()
    for cell in cells:
        try:
            config = cell_config(spec, strategy, cell)
        except MomsafeError as exc:
            rows.append(failed_row(str(exc)))
            continue
        summary, ran = cell_summary(config, snapshot)
        how[ran] += 1
        rows.append(_row(summary))
    log.debug("map: %d cells of %s: %s", len(cells), strategy,
              ", ".join(f"{n} {k}" for k, n in how.items()))
    return [{"strategy": strategy, **cell, **row} for cell, row in zip(cells, rows)]
