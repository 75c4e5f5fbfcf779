"""Configuration of one closed-loop run: arm, gains, tissue, scenario, strategy, step."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from momsafe_cli.control.controller import PAPER_GAINS, Gains
from momsafe_cli.errors import ParameterError
from momsafe_cli.robot.arm import ARM_FIELDS, TABLE_II, ArmParams
from momsafe_cli.sim.kernel import P_NAMES, STRATEGY_CODES
from momsafe_cli.sim.scenario import ScenarioConfig, paper_clamp
from momsafe_cli.tissue.model import (
    DEFAULT_EXPONENTS,
    PARAM_NAMES,
    TABLE_I,
    TissueParams,
)

STRATEGIES = ("adjust", "none", "safe-stop")

#: The strategy comparison every report shows: case -> (strategy, compensator on?).
CASES = {
    "adjust": ("adjust", True),
    "none": ("none", True),
    "no-compensator": ("none", False),  # MODEL.md §4: `none` without the compensator
    "safe-stop": ("safe-stop", True),
}

#: Default integration / control step [s] (the paper's 0.1 ms).
DEFAULT_DT = 1e-4
#: Default spacing of the recorded signals [s].
DEFAULT_RECORD_DT = 1e-3
#: Stability bound on dt * max(g_c, K_d, K2, sqrt(K_p), sqrt(K1)) [-].
MAX_STEP_RATE = 0.2
#: Largest run: control steps (~5 s of compute) and recorded samples (~0.4 GB of signals).
MAX_STEPS = 50_000_000
MAX_RECORDED_SAMPLES = 2_000_000


@dataclass(frozen=True)
class SimConfig:
    """Everything a closed-loop run depends on.

    Parameters
    ----------
    scenario : ScenarioConfig
        Path, tissue surface, duration (default: ``paper-clamp``).
    arm : ArmParams
        Arm link parameters (default: Table II).
    gains : Gains
        Controller/observer gains (default: the paper's).
    tissue : TissueParams
        Tissue parameters (default: Table I).
    tissue_source : str
        Where the tissue came from (``"table1"`` or a fit file's name).
    exponents : (float, float, float)
        Tissue stiffness exponents [-].
    strategy : {"adjust", "none", "safe-stop"}
        Safety strategy.
    compensator : bool
        External-momentum compensator on (p_ref = M̄ v_ref − L̂_ext) or off.
    l_index : (float, float)
        Momentum limit per axis L_index [N*s], > 0.
    dt : float
        Control and integration step [s].
    record_dt : float
        Spacing of recorded samples [s] (rounded to a multiple of dt).
    criteria : dict or None
        Provenance of L_index (the ``criteria`` record), stored with the run.
    """

    scenario: ScenarioConfig = field(default_factory=paper_clamp)
    arm: ArmParams = TABLE_II
    gains: Gains = PAPER_GAINS
    tissue: TissueParams = TABLE_I
    tissue_source: str = "table1"
    exponents: tuple = DEFAULT_EXPONENTS
    strategy: str = "adjust"
    compensator: bool = True
    l_index: tuple = (10.0, 10.0)
    dt: float = DEFAULT_DT
    record_dt: float = DEFAULT_RECORD_DT
    criteria: dict | None = None

    def __post_init__(self):
        if self.strategy not in STRATEGIES:
            raise ParameterError(f"unknown strategy {self.strategy!r}; valid: "
                                 f"{', '.join(STRATEGIES)}")
        li = np.broadcast_to(np.asarray(self.l_index, dtype=float), (2,))
        if not np.all(np.isfinite(li)) or np.any(li <= 0):
            raise ParameterError(f"L_index must be finite and > 0 [N*s], got {self.l_index!r}")
        object.__setattr__(self, "l_index", (float(li[0]), float(li[1])))
        object.__setattr__(self, "compensator", bool(self.compensator))
        for name in ("dt", "record_dt"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(f"{name} must be a finite number > 0 [s], got {v!r}")
        rate = self.gains.max_rate()
        if self.dt * rate > MAX_STEP_RATE:
            raise ParameterError(
                f"step dt = {self.dt:g} s is too large for stability: the fastest loop rate is "
                f"{rate:g} 1/s, use dt <= {MAX_STEP_RATE / rate:g} s")
        if self.dt > self.scenario.duration:
            raise ParameterError("dt is longer than the run duration")
        if self.n_steps > MAX_STEPS:
            raise ParameterError(f"{self.n_steps:,} control steps (duration / dt) is more than "
                                 f"{MAX_STEPS:,}: shorten the duration or enlarge dt")
        if self.n_steps // self.stride + 1 > MAX_RECORDED_SAMPLES:
            raise ParameterError(f"{self.n_steps // self.stride + 1:,} recorded samples is more "
                                 f"than {MAX_RECORDED_SAMPLES:,}: enlarge record_dt")
        reach = self.arm.l1 + self.arm.l2
        for s in self.scenario.segments:
            for p in (s.start, s.end):
                if math.hypot(*p) > reach + 1e-12 or math.hypot(*p) < abs(self.arm.l1 - self.arm.l2):
                    raise ParameterError(f"scenario point {p} m of {s.name or 'a segment'} is "
                                         f"outside the arm's workspace")
        if len(self.exponents) != 3 or not all(math.isfinite(e) and e >= 0 for e in self.exponents):
            raise ParameterError("tissue exponents must be three finite numbers >= 0")

    @property
    def n_steps(self) -> int:
        return int(round(self.scenario.duration / self.dt))  # noqa: RUF046 (NumPy 1 floats)

    @property
    def stride(self) -> int:
        return max(1, int(round(self.record_dt / self.dt)))  # noqa: RUF046 (NumPy 1 floats)

    def replace(self, **kw) -> SimConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict:
        """JSON-ready description (stored in every run file)."""
        return {"scenario": self.scenario.to_dict(), "arm": self.arm.to_dict(),
                "gains": self.gains.to_dict(), "tissue": self.tissue.to_dict(),
                "tissue_source": self.tissue_source, "exponents": list(self.exponents),
                "strategy": self.strategy, "compensator": self.compensator,
                "L_index_Ns": list(self.l_index), "dt_s": self.dt,
                "record_dt_s": self.record_dt, "criteria": self.criteria}

    @classmethod
    def from_dict(cls, d: dict) -> SimConfig:
        g = d["gains"]
        return cls(scenario=ScenarioConfig.from_dict(d["scenario"]), arm=ArmParams(**d["arm"]),
                   gains=Gains(**{k: (tuple(v) if isinstance(v, list) else v)
                                  for k, v in g.items()}),
                   tissue=TissueParams(**d["tissue"]), tissue_source=d["tissue_source"],
                   exponents=tuple(d["exponents"]), strategy=d["strategy"],
                   compensator=d["compensator"], l_index=tuple(d["L_index_Ns"]),
                   dt=d["dt_s"], record_dt=d["record_dt_s"], criteria=d.get("criteria"))

    def packed(self) -> np.ndarray:
        """The packed parameter vector of the compiled core, in ``kernel.P_NAMES`` order."""
        g = self.gains
        sc = self.scenario
        values = dict(zip(ARM_FIELDS, self.arm.as_array()))
        for gain in ("kp", "kd", "k1", "k2"):
            values[f"{gain}_x"], values[f"{gain}_y"] = getattr(g, gain)
        values.update(zip((f"tissue_{n}" for n in PARAM_NAMES), self.tissue.as_array()))
        values.update(zip(("n1", "n2", "n3"), self.exponents))
        values.update(
            gc=g.gc, alpha=g.alpha, L_index_x=self.l_index[0], L_index_y=self.l_index[1],
            surface_x=sc.surface_x, strategy=STRATEGY_CODES[self.strategy],
            compensator=1.0 if self.compensator else 0.0, safe_stop_force=g.safe_stop_force,
            safe_stop_armed_from=sc.safe_stop_armed_from, free_motion_end=sc.free_motion_end,
            theta1_0=sc.theta0[0], theta2_0=sc.theta0[1])
        return np.array([values[n] for n in P_NAMES], dtype=float)
