"""Configuration of one closed-loop run: arm, gains, tissue, scenario, strategy, step."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from momsafe_cli.control.bounded import BOUNDED_DEFAULTS, BoundedParams
from momsafe_cli.control.controller import PAPER_GAINS, Gains
from momsafe_cli.control.residual import RESIDUAL_DEFAULTS, ResidualParams
from momsafe_cli.criteria import get_region
from momsafe_cli.errors import ParameterError, quote
from momsafe_cli.ranges import check_range
from momsafe_cli.robot.arm import ARM_FIELDS, TABLE_II, ArmParams
from momsafe_cli.sim.chain_run import check_supported, robot_chain
from momsafe_cli.sim.contact import GEOMETRIES
from momsafe_cli.sim.environment import (
    LINEAR,
    MAX_CONTACT_STEP_RATE,
    REFERENCE_MASS,
    RIGID_DAMPING_RATIO,
    RIGID_STIFFNESS,
    SPRING_DAMPING_RATIO,
    TISSUE,
    linear_damping,
)
from momsafe_cli.sim.scenario import (
    ScenarioConfig,
    _elbow_up_links,
    _segment_distance,
    paper_clamp,
)
from momsafe_cli.sim.slots import OBSERVER_CODES, P_NAMES, STRATEGY_CODES
from momsafe_cli.tissue.model import (
    DEFAULT_EXPONENTS,
    PARAM_NAMES,
    TABLE_I,
    TissueParams,
)

STRATEGIES = ("adjust", "none", "safe-stop", "bounded")
#: Observers of the external contact (docs/model.md §4 and §9.1).
OBSERVERS = tuple(OBSERVER_CODES)
#: The observer a strategy runs with unless one is chosen: the paper's for the paper's
#: strategies, the residual observer for ``bounded`` (docs/model.md §9).
DEFAULT_OBSERVER = {"adjust": "paper", "none": "paper", "safe-stop": "paper",
                    "bounded": "residual"}

#: The strategy comparison every report shows: case -> (strategy, compensator on?).
CASES = {
    "adjust": ("adjust", True),
    "none": ("none", True),
    "no-compensator": ("none", False),  # docs/model.md §4: `none` without the compensator
    "safe-stop": ("safe-stop", True),
    # docs/model.md §9: the compensator acts until the first detected contact, then is off
    "bounded": ("bounded", True),
}

#: Default integration / control step [s] (the paper's 0.1 ms).
DEFAULT_DT = 1e-4
#: Control steps per period 2π/ω of the contact oscillation the automatic step resolves [-]
#: (docs/model.md §5.2: measured, ``rigid-clamp`` under ``safe-stop`` needs ≥ 600 for its
#: peak momentum, peak force and final force to move < 2 % when the step is halved).
CONTACT_STEPS_PER_PERIOD = 600
#: Default spacing of the recorded signals [s].
DEFAULT_RECORD_DT = 1e-3
#: Stability bound on dt * max(g_c, K_d, K2, sqrt(K_p), sqrt(K1)) [-].
MAX_STEP_RATE = 0.2
#: Body region of the environment when none is given (the paper's upper arm).
DEFAULT_BODY_REGION = "upper_arm_elbow"
#: A joint faster than this counts as diverged [rad/s] (about 10 m/s at the Table II arm's
#: end effector: far beyond any commanded motion, well before the numbers overflow).
MAX_JOINT_SPEED = 50.0


@dataclass(frozen=True)
class NonIdeal:
    """Sensor, actuator and model non-idealities of a run (all off by default; docs/model.md §5.5).

    Parameters
    ----------
    encoder_resolution : float
        Quantisation step of the joint angles the controller reads [rad] (0: exact).
    encoder_noise : float
        Standard deviation of white noise on those angles [rad].
    torque_noise : float
        Standard deviation of white noise on the applied joint torques [N*m].
    friction : (float, float)
        Joint friction of the plant: Coulomb [N*m] (smoothed, τ_c tanh(θ'/0.01 rad/s)) and
        viscous [N*m*s/rad].
    model_error : float
        The controller's link masses and inertias are (1 + model_error) times the plant's
        (a payload or identification error) [-], > −1.
    delay : int
        The torque reaches the joints this many control steps late [-].
    seed : int
        Seed of the noise [-]: the same seed gives the same run.
    """

    encoder_resolution: float = 0.0
    encoder_noise: float = 0.0
    torque_noise: float = 0.0
    friction: tuple = (0.0, 0.0)
    model_error: float = 0.0
    delay: int = 0
    seed: int = 0

    def __post_init__(self):
        fr = tuple(float(v) for v in self.friction)
        object.__setattr__(self, "friction", fr)
        for name in ("encoder_resolution", "encoder_noise", "torque_noise", "model_error"):
            check_range(name, getattr(self, name))
        for name, v in (("Coulomb friction [N*m]", fr[0] if fr else 0.0),
                        ("viscous friction [N*m*s/rad]", fr[1] if len(fr) > 1 else 0.0)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ParameterError(f"{name} must be a finite number >= 0, got {quote(v)}")
        if len(fr) != 2:
            raise ParameterError(f"friction is (Coulomb [N*m], viscous [N*m*s/rad]), got {fr}")
        if isinstance(self.delay, bool) or not isinstance(self.delay, int) or self.delay < 0:
            raise ParameterError(f"delay must be a whole number of steps >= 0, got "
                                 f"{quote(self.delay)}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ParameterError(f"seed must be a whole number >= 0, got {quote(self.seed)}")

    @property
    def active(self) -> bool:
        return self != NonIdeal(seed=self.seed)

    def controller_arm(self, arm: ArmParams) -> ArmParams:
        """The controller's model of ``arm``: masses and inertias scaled by 1 + model_error."""
        if self.model_error == 0.0:
            return arm
        f = 1.0 + self.model_error
        return dataclasses.replace(arm, m1=arm.m1 * f, m2=arm.m2 * f, I1=arm.I1 * f,
                                   I2=arm.I2 * f)

    def noise(self, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
        """Per-step encoder noise [rad] and torque noise [N*m], shape (n_steps + 1, 2) each
        (shape (0, 2) when off): independent streams of :attr:`seed`."""
        def draw(stream: int, sigma: float) -> np.ndarray:
            if sigma == 0.0:
                return np.zeros((0, 2))
            return sigma * np.random.default_rng([self.seed, stream]).standard_normal(
                (n_steps + 1, 2))
        return draw(1, self.encoder_noise), draw(2, self.torque_noise)

    def to_dict(self) -> dict:
        return {"encoder_resolution_rad": self.encoder_resolution,
                "encoder_noise_rad": self.encoder_noise, "torque_noise_Nm": self.torque_noise,
                "friction": {"coulomb_Nm": self.friction[0],
                             "viscous_Nms_rad": self.friction[1]},
                "model_error": self.model_error, "delay_steps": self.delay, "seed": self.seed}

    @classmethod
    def from_dict(cls, d: dict | None) -> NonIdeal:
        if not d:
            return cls()
        fr = d.get("friction", {})
        return cls(encoder_resolution=d.get("encoder_resolution_rad", 0.0),
                   encoder_noise=d.get("encoder_noise_rad", 0.0),
                   torque_noise=d.get("torque_noise_Nm", 0.0),
                   friction=(fr.get("coulomb_Nm", 0.0), fr.get("viscous_Nms_rad", 0.0)),
                   model_error=d.get("model_error", 0.0), delay=int(d.get("delay_steps", 0)),
                   seed=int(d.get("seed", 0)))


def contact_step(stiffness: float, mass: float = REFERENCE_MASS, base: float = DEFAULT_DT,
                 steps_per_period: float = CONTACT_STEPS_PER_PERIOD) -> float:
    """The step that resolves a contact: the largest base / 2^j (j = 0, 1, ...) with
    dt <= T / N, T = 2π / ω the period of the contact oscillation, ω = √(k / m)
    (docs/model.md §5.2).

    Halving ``base`` keeps the step a power-of-two refinement of the paper's 0.1 ms, so a
    recording spacing that is a multiple of ``base`` stays a multiple of the step.  The step is
    non-increasing in ``stiffness`` and non-decreasing in ``mass``.

    Parameters
    ----------
    stiffness : float
        Contact stiffness k [N/m], >= 0 (0: no contact to resolve, the step is ``base``).
    mass : float
        Effective mass m of the arm against the contact [kg], > 0.
    base : float
        The largest step [s], > 0.
    steps_per_period : float
        Steps N per period of the contact oscillation [-], > 0.

    Returns
    -------
    float
        The step [s].
    """
    if not (math.isfinite(stiffness) and stiffness >= 0 and mass > 0 and base > 0
            and steps_per_period > 0):
        raise ParameterError(f"contact_step needs a finite k >= 0, m > 0, base > 0, N > 0; "
                             f"got k = {stiffness!r} N/m, m = {mass!r} kg, base = {base!r} s, "
                             f"N = {steps_per_period!r}")
    if stiffness == 0.0:
        return base
    bound = contact_step_bound(stiffness, mass, steps_per_period)
    halvings = max(0, math.ceil(math.log2(base / bound) - 1e-9))
    return base / 2.0 ** halvings


def contact_step_bound(stiffness: float, mass: float = REFERENCE_MASS,
                       steps_per_period: float = CONTACT_STEPS_PER_PERIOD) -> float:
    """The largest step that resolves a contact, 2π / (N √(k / m)) [s] (:func:`contact_step`;
    k [N/m] > 0, m [kg] > 0, N [-] > 0)."""
    return 2.0 * math.pi / (steps_per_period * math.sqrt(stiffness / mass))


def tissue_tangent_stiffness(tissue: TissueParams, exponents, depth_mm: float,
                             scale: float = 1.0) -> float:
    """Instantaneous stiffness of the rate-form tissue at a compression [N/m]: the elastic
    branch's dF1/dδ = (n1 + 1) γ1 δ^n1 plus the Maxwell springs k2 = γ2 δ^n2, k3 = γ3 δ^n3
    (a fast oscillation sees them as springs; docs/model.md §1).

    Parameters
    ----------
    tissue : TissueParams
        γ1, γ2, γ3 [N/mm^(n+1)] (c2, c3 unused).
    exponents : (float, float, float)
        n1, n2, n3 [-].
    depth_mm : float
        Compression δ [mm], >= 0.
    scale : float
        ``tissue_scale``: multiplies γ1, γ2, γ3 [-].
    """
    n1, n2, n3 = exponents
    d = max(float(depth_mm), 0.0)
    k_n_mm = ((n1 + 1.0) * tissue.gamma1 * d ** n1 + tissue.gamma2 * d ** n2
              + tissue.gamma3 * d ** n3)
    return 1000.0 * scale * k_n_mm


def commanded_compression_mm(scenario: ScenarioConfig, l1: float = TABLE_II.l1,
                              l2: float = TABLE_II.l2) -> float:
    """How deep the path commands the arm into the environment [mm], >= 0: the penetration of
    the path's last point past the plane along its normal; for a limb, of the deeper link of
    the arm (link lengths l1, l2 [m], elbow up) with its end effector there (30 mm in
    ``link-clamp``)."""
    if not scenario.segments:
        return 0.0
    if scenario.geometry == "capsule":   # the tool point into the limb capsule
        return max(0.0, 1000.0 * (scenario.limb_radius - scenario.limb_gap(
            scenario.segments[-1].end)))
    ex, ey = scenario.segments[-1].end
    if scenario.geometry != "plane":
        elbow, tip = _elbow_up_links(ex, ey, l1, l2)
        gap = min(_segment_distance((0.0, 0.0), elbow, scenario.limb_center),
                  _segment_distance(elbow, tip, scenario.limb_center))
        return max(0.0, 1000.0 * (scenario.limb_radius - gap))
    return max(0.0, 1000.0 * ((ex - scenario.surface_x) * scenario.normal[0]
                              + (ey - scenario.surface_y) * scenario.normal[1]))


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
    strategy : {"adjust", "none", "safe-stop", "bounded"}
        Safety strategy.
    compensator : bool
        External-momentum compensator on (p_ref = M̄ v_ref − L̂_ext) or off.
    l_index : (float, float)
        Momentum limit per axis L_index [N*s], > 0.
    dt : float
        Control and integration step [s]; with ``auto_step`` the largest one (see there).
    record_dt : float
        Spacing of recorded samples [s] (rounded to a multiple of dt).
    criteria : dict or None
        Provenance of L_index (the ``criteria`` record), stored with the run.
    tissue_scale : float
        Multiplies the environment's stiffness: γ1, γ2, γ3 of the tissue (never c2, c3), k of
        the spring and of the rigid obstacle [-], > 0.
    body_region : str or None
        ISO/TS 15066 body region of the environment: the spring's k, a free human's mass m_H
        and the force limit F_max (default: the upper arm; the stages pass the criterion's).
    nonideal : NonIdeal
        Sensor, actuator and model non-idealities (default: none).
    observer : {"paper", "residual"} or None
        Observer of the contact: the paper's (eqs. 13–15) or the generalized-momentum residual
        (docs/model.md §9.1); None: the strategy's default (:data:`DEFAULT_OBSERVER`, see
        :attr:`observer_name`).
    residual : ResidualParams
        Residual observer and contact monitor parameters.
    bounded : BoundedParams
        Parameters of the ``bounded`` strategy.
    auto_step : bool
        Refine ``dt`` by halving until it resolves the contact (:func:`contact_step` of
        :meth:`contact_stiffness`, docs/model.md §5.2): on by default; off for a step the
        user chose, which is kept (:attr:`step_warning` says when it cannot resolve the
        contact).
    robot : str or None
        A shipped robot's name or a URDF path: the run goes through the loop over that
        chain (:mod:`momsafe_cli.sim.chain_kernel`, docs/model.md §12); None: the
        closed-form 2R kernel (the fast path).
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
    tissue_scale: float = 1.0
    body_region: str | None = None
    nonideal: NonIdeal = NonIdeal()
    observer: str | None = None
    residual: ResidualParams = RESIDUAL_DEFAULTS
    bounded: BoundedParams = BOUNDED_DEFAULTS
    auto_step: bool = True
    robot: str | None = None

    def __post_init__(self):
        if self.robot is None and self.scenario.robot is not None:
            object.__setattr__(self, "robot", self.scenario.robot)   # a spatial scenario
        if self.robot is None and self.scenario.geometry == "capsule":
            raise ParameterError(f"scenario {self.scenario.name}: a limb capsule needs a "
                                 f"robot (--robot)")
        check_range("tissue_scale", self.tissue_scale)
        check_range("velocity", self.scenario.approach_speed)
        get_region(self.region)  # an unknown region lists the valid ones
        if self.strategy not in STRATEGIES:
            raise ParameterError(f"unknown strategy {quote(self.strategy)}; valid: "
                                 f"{', '.join(STRATEGIES)}")
        if self.observer is not None and self.observer not in OBSERVERS:
            raise ParameterError(f"unknown observer {quote(self.observer)}; valid: "
                                 f"{', '.join(OBSERVERS)}")
        li = np.broadcast_to(np.asarray(self.l_index, dtype=float), (2,))
        for v in li:
            check_range("l_index", float(v))
        object.__setattr__(self, "l_index", (float(li[0]), float(li[1])))
        object.__setattr__(self, "compensator", bool(self.compensator))
        for name in ("dt", "record_dt"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(f"{name} must be a finite number > 0 [s], got {quote(v)}")
        rate = self.gains.max_rate()
        if self.observer_name == "residual":
            rate = max(rate, self.residual.max_rate())
        if self.dt * rate > MAX_STEP_RATE:
            raise ParameterError(
                f"step dt = {self.dt:g} s is too large for stability: the fastest loop rate is "
                f"{rate:g} 1/s, use dt <= {MAX_STEP_RATE / rate:g} s")
        object.__setattr__(self, "auto_step", bool(self.auto_step))
        if self.robot is not None:
            # an unknown robot, a bad URDF or what the chain's loop cannot run: one line
            check_supported(self, robot_chain(str(self.robot)))
        if self.auto_step:   # a stable step, refined until it resolves the contact
            object.__setattr__(self, "dt", contact_step(self.contact_stiffness(),
                                                        base=float(self.dt)))
        if self.scenario.environment != "tissue":
            k, _c = self.linear_law()
            rate = self.dt * math.sqrt(k / REFERENCE_MASS)
            if rate > MAX_CONTACT_STEP_RATE:
                raise ParameterError(
                    f"the {self.scenario.environment} contact (k = {k:.4g} N/m) needs "
                    f"dt <= {MAX_CONTACT_STEP_RATE / math.sqrt(k / REFERENCE_MASS):.3g} s to be "
                    f"resolved (dt * sqrt(k / {REFERENCE_MASS:g} kg) <= "
                    f"{MAX_CONTACT_STEP_RATE:g}); got dt = {self.dt:g} s")
        if self.dt > self.scenario.duration:
            raise ParameterError("dt is longer than the run duration")
        if self.n_steps > MAX_STEPS:
            raise ParameterError(f"{self.n_steps:,} control steps (duration / dt) is more than "
                                 f"{MAX_STEPS:,}: shorten the duration or enlarge dt")
        if self.record_dt > self.scenario.duration:
            raise ParameterError(f"record_dt = {self.record_dt:g} s is longer than the run "
                                 f"({self.scenario.duration:g} s): record_dt must be dt "
                                 f"({self.dt:g} s) to the duration")
        if self.nonideal.delay > self.n_steps:
            raise ParameterError(f"delay = {self.nonideal.delay:,} steps is more than the run's "
                                 f"{self.n_steps:,} control steps (duration / dt): the torque "
                                 f"would never arrive; delay must be 0 to {self.n_steps:,}")
        if self.n_steps // self.stride + 1 > MAX_RECORDED_SAMPLES:
            raise ParameterError(f"{self.n_steps // self.stride + 1:,} recorded samples is more "
                                 f"than {MAX_RECORDED_SAMPLES:,}: enlarge record_dt")
        reach = self.arm.l1 + self.arm.l2
        for s in self.scenario.segments if self.robot is None else ():   # the 2R's workspace
            for p in (s.start, s.end):
                r = math.hypot(*p)
                if r > reach + 1e-12 or r < abs(self.arm.l1 - self.arm.l2):
                    raise ParameterError(f"scenario point {p} m of {s.name or 'a segment'} is "
                                         f"outside the arm's workspace")
        if len(self.exponents) != 3 or not all(math.isfinite(e) and e >= 0 for e in self.exponents):
            raise ParameterError("tissue exponents must be three finite numbers >= 0")

    @property
    def observer_name(self) -> str:
        """The observer the run uses: the one given, else the strategy's default."""
        return self.observer or DEFAULT_OBSERVER[self.strategy]

    @property
    def region(self) -> str:
        """The environment's body region: the one given, else the upper arm."""
        return self.body_region or DEFAULT_BODY_REGION

    def linear_law(self) -> tuple[float, float]:
        """(k [N/m], c [N*s/m]) of a ``spring`` or ``rigid`` environment (docs/model.md §5.2)."""
        if self.scenario.environment == "rigid":
            k = RIGID_STIFFNESS * self.tissue_scale
            return k, linear_damping(k, RIGID_DAMPING_RATIO)
        k = get_region(self.region).k * 1000.0 * self.tissue_scale
        return k, linear_damping(k, SPRING_DAMPING_RATIO)

    def contact_stiffness(self) -> float:
        """Stiffness of the run's contact [N/m] for the step rule (docs/model.md §5.2): k of a
        spring or rigid environment, the tissue's tangent stiffness at the commanded
        compression (:func:`tissue_tangent_stiffness`, :func:`commanded_compression_mm`)."""
        if self.scenario.environment != "tissue":
            return self.linear_law()[0]
        return tissue_tangent_stiffness(self.tissue, self.exponents,
                                        commanded_compression_mm(self.scenario, self.arm.l1,
                                                                 self.arm.l2),
                                        self.tissue_scale)

    def step_rule(self) -> dict:
        """The step rule of this run (JSON-ready): the contact's stiffness [N/m], mass [kg],
        frequency [Hz], the largest step that resolves it [s], whether dt does, and whether dt
        was chosen by the rule."""
        k = self.contact_stiffness()
        bound = contact_step_bound(k) if k > 0 else None
        return {"auto_step": self.auto_step, "contact_stiffness_N_m": k,
                "contact_mass_kg": REFERENCE_MASS,
                "contact_frequency_Hz": math.sqrt(k / REFERENCE_MASS) / (2.0 * math.pi),
                "steps_per_period": CONTACT_STEPS_PER_PERIOD, "largest_resolving_dt_s": bound,
                "resolves_contact": bound is None or self.dt <= bound * (1.0 + 1e-9)}

    @property
    def step_warning(self) -> str | None:
        """Why the step cannot resolve the contact (a step the user chose: ``auto_step``
        off), else None."""
        rule = self.step_rule()
        if rule["resolves_contact"]:
            return None
        return (f"dt = {self.dt:g} s cannot resolve the {self.scenario.environment} contact "
                f"(k = {rule['contact_stiffness_N_m']:.4g} N/m, "
                f"{rule['contact_frequency_Hz']:.3g} Hz against {REFERENCE_MASS:g} kg): its "
                f"figures may not converge; the rule's step is "
                f"{contact_step(rule['contact_stiffness_N_m']):g} s "
                f"(<= {rule['largest_resolving_dt_s']:.3g} s, "
                f"{CONTACT_STEPS_PER_PERIOD} steps per period; docs/model.md §5.2)")

    @property
    def human_mass(self) -> float:
        """Effective mass m_H of the body region [kg] (a free human's inertia)."""
        return get_region(self.region).m_h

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
                "record_dt_s": self.record_dt, "criteria": self.criteria,
                "tissue_scale": self.tissue_scale, "body_region": self.region,
                "nonideal": self.nonideal.to_dict(), "observer": self.observer_name,
                "residual": self.residual.to_dict(), "bounded": self.bounded.to_dict(),
                "auto_step": self.auto_step, "step_rule": self.step_rule(),
                **({"robot": self.robot} if self.robot is not None else {})}

    @classmethod
    def from_dict(cls, d: dict) -> SimConfig:
        g: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v)
                             for k, v in d["gains"].items()}
        return cls(scenario=ScenarioConfig.from_dict(d["scenario"]), arm=ArmParams(**d["arm"]),
                   gains=Gains(**g),
                   tissue=TissueParams(**d["tissue"]), tissue_source=d["tissue_source"],
                   exponents=tuple(d["exponents"]), strategy=d["strategy"],
                   compensator=d["compensator"], l_index=tuple(d["L_index_Ns"]),
                   dt=d["dt_s"], record_dt=d["record_dt_s"], criteria=d.get("criteria"),
                   tissue_scale=d.get("tissue_scale", 1.0), body_region=d.get("body_region"),
                   nonideal=NonIdeal.from_dict(d.get("nonideal")),
                   # the strategy's default is stored by name: read back as "the default"
                   observer=(None if d.get("observer", DEFAULT_OBSERVER.get(d["strategy"]))
                             == DEFAULT_OBSERVER.get(d["strategy"]) else d["observer"]),
                   residual=ResidualParams.from_dict(d.get("residual")),
                   bounded=BoundedParams.from_dict(d.get("bounded")),
                   # files before the rule recorded the step they ran at: keep it
                   auto_step=d.get("auto_step", False), robot=d.get("robot"))

    def packed(self) -> np.ndarray:
        """The packed parameter vector of the compiled core, in ``slots.P_NAMES`` order."""
        g = self.gains
        sc = self.scenario
        values = dict(zip(ARM_FIELDS, self.arm.as_array()))
        for gain in ("kp", "kd", "k1", "k2"):
            values[f"{gain}_x"], values[f"{gain}_y"] = getattr(g, gain)
        tissue = self.tissue.as_array().copy()
        tissue[:3] *= self.tissue_scale          # γ1, γ2, γ3; never the dampers
        values.update(zip((f"tissue_{n}" for n in PARAM_NAMES), tissue))
        values.update(zip(("n1", "n2", "n3"), self.exponents))
        values.update(
            gc=g.gc, alpha=g.alpha, L_index_x=self.l_index[0], L_index_y=self.l_index[1],
            surface_x=sc.surface_x, strategy=STRATEGY_CODES[self.strategy],
            compensator=1.0 if self.compensator else 0.0, safe_stop_force=g.safe_stop_force,
            safe_stop_armed_from=sc.safe_stop_armed_from, free_motion_end=sc.free_motion_end,
            theta1_0=sc.theta0[0], theta2_0=sc.theta0[1])
        ni = self.nonideal
        ctrl = ni.controller_arm(self.arm)
        values.update(zip((f"ctrl_{n}" for n in ARM_FIELDS), ctrl.as_array()))
        k, c = self.linear_law() if sc.environment != "tissue" else (0.0, 0.0)
        values.update(
            ctrl_exact=1.0 if (ctrl == self.arm and ni.encoder_noise == 0.0
                               and ni.encoder_resolution == 0.0) else 0.0,
            geometry=GEOMETRIES[sc.geometry], surface_y=sc.surface_y, normal_x=sc.normal[0],
            normal_y=sc.normal[1], limb_cx=sc.limb_center[0], limb_cy=sc.limb_center[1],
            limb_r=sc.limb_radius, environment=TISSUE if sc.environment == "tissue" else LINEAR,
            env_k=k, env_c=c, human_free=1.0 if sc.human == "free" else 0.0,
            human_mass=self.human_mass, encoder_resolution=ni.encoder_resolution,
            friction_coulomb=ni.friction[0], friction_viscous=ni.friction[1],
            delay=float(ni.delay), max_joint_speed=MAX_JOINT_SPEED,
            reach=self.arm.l1 + self.arm.l2)
        rp, bp = self.residual, self.bounded
        values.update(
            observer=OBSERVER_CODES[self.observer_name], ko_1=rp.gain[0], ko_2=rp.gain[1],
            contact_on=rp.contact_on, contact_off=rp.contact_off,
            model_uncertainty=rp.model_uncertainty, fit_window=rp.fit_window,
            singular_floor=rp.singular_floor,
            reaction_time=bp.reaction_time, retreat_speed=bp.retreat_speed,
            retreat_clearance=bp.clearance, retreat_brake_time=bp.brake_time,
            max_retreat=bp.max_retreat)
        return np.array([values[n] for n in P_NAMES], dtype=float)
