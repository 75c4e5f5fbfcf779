"""Scenarios: desired end-effector path and the environment (docs/model.md §5; Table III, Fig. 6).

A scenario is a sequence of straight-line motion segments (quintic rest-to-rest or constant
velocity) separated by holds, a tissue surface (normal +x) at x_s with its base fixed
(clamped: the worst case), the start pose and the run duration.  Compression
δ = max(0, x − x_s) [mm]; the tissue pushes back with F_ext = (−F, 0) [N].

``paper-clamp`` (Table III)::

    M-I    (0, −370) → (30, −298) mm     0–1 s   quintic  (decision, docs/model.md §5)
    stop                                 1–3 s
    M-II   (30, −298) → (150, 0) mm      3–7 s   quintic  (decision, docs/model.md §5)
    stop                                 7–10 s
    M-III  (150, 0) → (282.4, 0) mm      from 10 s at 250 mm/s (contact at 10.4 s)
    hold                                 to 20 s
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from momsafe_cli.errors import ParameterError, quote
from momsafe_cli.ranges import check_range
from momsafe_cli.robot.registry import load_robot
from momsafe_cli.sim.contact import GEOMETRIES
from momsafe_cli.sim.environment import ENVIRONMENTS

#: The human side: the environment's base fixed, or a free body part behind it.
HUMANS = ("clamped", "free")

QUINTIC = 0
LINEAR = 1
_KINDS = {"quintic": QUINTIC, "linear": LINEAR}


@dataclass(frozen=True)
class Segment:
    """One straight-line motion of the end effector.

    Parameters
    ----------
    t0, t1 : float
        Start and end time [s], t1 > t0.
    start, end : (float, float) or (float, float, float)
        Start and end position [m] (three coordinates in a spatial scenario).
    profile : str
        ``"quintic"`` (rest to rest, s = 10τ³ − 15τ⁴ + 6τ⁵) or ``"linear"`` (constant velocity).
    name : str
        Label (e.g. ``"M-I"``).
    """

    t0: float
    t1: float
    start: tuple
    end: tuple
    profile: str = "quintic"
    name: str = ""

    def __post_init__(self):
        if not (math.isfinite(self.t0) and math.isfinite(self.t1) and self.t1 > self.t0 >= 0):
            raise ParameterError(f"segment {self.name or '?'}: need 0 <= t0 < t1 [s], "
                                 f"got {self.t0}, {self.t1}")
        if self.profile not in _KINDS:
            raise ParameterError(f"segment profile must be one of {sorted(_KINDS)}, "
                                 f"got {quote(self.profile)}")
        object.__setattr__(self, "start", tuple(float(v) for v in self.start))
        object.__setattr__(self, "end", tuple(float(v) for v in self.end))


@dataclass(frozen=True)
class ScenarioConfig:
    """A clamping scenario.

    Parameters
    ----------
    name : str
        Scenario name.
    segments : tuple of Segment
        Motions in time order; between segments and after the last the setpoint holds.
    surface_x : float
        Tissue surface position x_s [m] (normal +x).
    duration : float
        Simulated time [s]; must cover the last motion.
    theta0 : (float, float)
        Start joint angles [rad] (at rest).
    free_motion_end : float
        End of the free-motion window for the tracking figures [s] (nominal contact time).
    safe_stop_armed_from : float
        Time from which the safe-stop baseline may trigger [s].
    approach_speed : float
        Speed of the approach motion M-III [m/s] (the contact velocity v_c).
    geometry : {"plane", "circle"}
        The end effector against a plane through (surface_x, surface_y) with inward unit normal
        ``normal``, or a limb cross-section (``limb_center``, ``limb_radius``) that either link
        can strike (:mod:`momsafe_cli.sim.contact`).
    surface_y : float
        Second coordinate of the plane's point [m].
    normal : (float, float)
        Inward unit normal of the plane (into the human) [-]; also the direction a free human
        moves along.
    limb_center : (float, float)
        Centre of the limb cross-section [m] (``circle``).
    limb_radius : float
        Its radius [m] (``circle``, ``capsule``).
    limb_axis : tuple
        ``capsule``: the two ends of the limb capsule's axis, (a, b), each (x, y, z) [m].
    robot : str or None
        The robot a spatial scenario is written for (a name of ``momsafe robots``): its runs
        go through the loop over that robot's chain (docs/model.md §12).
    environment : {"tissue", "spring", "rigid"}
        What the arm touches (:mod:`momsafe_cli.sim.environment`).
    human : {"clamped", "free"}
        The environment's base fixed (the paper's worst case) or a free body part of the body
        region's effective mass m_H behind it.
    description : str
        One line for ``--list-scenarios``.
    """

    name: str
    segments: tuple
    surface_x: float
    duration: float
    theta0: tuple = (-math.pi / 2, 0.0)
    free_motion_end: float = 0.0
    safe_stop_armed_from: float = 0.0
    approach_speed: float = 0.25
    geometry: str = "plane"
    surface_y: float = 0.0
    normal: tuple = (1.0, 0.0)
    limb_center: tuple = (0.0, 0.0)
    limb_radius: float = 0.0
    environment: str = "tissue"
    human: str = "clamped"
    description: str = ""
    limb_axis: tuple = ()
    robot: str | None = None

    def __post_init__(self):
        if not self.segments:
            raise ParameterError("a scenario needs at least one motion segment")
        last = 0.0
        for s in self.segments:
            if s.t0 < last - 1e-12:
                raise ParameterError(f"segments overlap or are out of order at {s.name or s.t0}")
            last = s.t1
        if not math.isfinite(self.surface_x):
            raise ParameterError("surface_x must be finite [m]")
        for name, value, valid in (("geometry", self.geometry, GEOMETRIES),
                                   ("environment", self.environment, ENVIRONMENTS),
                                   ("human", self.human, HUMANS)):
            if value not in valid:
                raise ParameterError(f"scenario {name} must be one of {', '.join(valid)}, "
                                     f"got {quote(value)}")
        norm = math.hypot(*self.normal)
        if not (math.isfinite(norm) and abs(norm - 1.0) < 1e-9):
            raise ParameterError(f"the contact normal must be a unit vector, got {self.normal}")
        if self.geometry == "capsule" and len(self.limb_axis) != 2:
            raise ParameterError("a limb capsule needs the two ends of its axis")
        if self.geometry in ("circle", "capsule") and not (math.isfinite(self.limb_radius)
                                              and self.limb_radius > 0):
            raise ParameterError(f"a limb cross-section needs a radius > 0 [m], got "
                                 f"{quote(self.limb_radius)}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ParameterError(f"duration must be > 0 [s], got {quote(self.duration)}")
        if self.duration < self.motion_end - 1e-9:
            raise ParameterError(f"duration {self.duration:g} s is shorter than the scenario "
                                 f"'{self.name}' (its motions end at {self.motion_end:g} s)")

    @property
    def motion_end(self) -> float:
        """End time of the last motion [s]."""
        return self.segments[-1].t1

    def with_duration(self, duration: float) -> ScenarioConfig:
        return _replace(self, duration=float(duration))

    @property
    def task_dim(self) -> int:
        """Coordinates of the path [-]: 2 (the planar 2R's) or 3 (a spatial arm's)."""
        return len(self.normal)

    def limb_gap(self, point) -> float:
        """Distance [m] of ``point`` (x, y, z) from the limb capsule's axis (``capsule``)."""
        a, b = (np.asarray(e, dtype=float) for e in self.limb_axis)
        d = b - a
        p = np.asarray(point, dtype=float)
        f = float(np.clip((p - a) @ d / (d @ d), 0.0, 1.0))
        return float(np.linalg.norm(p - a - f * d))

    def segment_array(self) -> np.ndarray:
        """Segments packed as rows (t0, t1, x0, y0, x1, y1, kind) for the compiled core, and
        (z0, z1) after them in a spatial scenario."""
        if self.task_dim == 3:
            return np.array([[s.t0, s.t1, s.start[0], s.start[1], s.end[0], s.end[1],
                              _KINDS[s.profile], s.start[2], s.end[2]]
                             for s in self.segments], dtype=float)
        return np.array([[s.t0, s.t1, *s.start, *s.end, _KINDS[s.profile]]
                         for s in self.segments], dtype=float)

    def to_dict(self) -> dict:
        return {"name": self.name, "surface_x_m": self.surface_x, "duration_s": self.duration,
                "theta0_rad": list(self.theta0), "free_motion_end_s": self.free_motion_end,
                "safe_stop_armed_from_s": self.safe_stop_armed_from,
                "approach_speed_m_s": self.approach_speed, "geometry": self.geometry,
                "surface_y_m": self.surface_y, "normal": list(self.normal),
                "limb_center_m": list(self.limb_center), "limb_radius_m": self.limb_radius,
                "environment": self.environment, "human": self.human,
                "description": self.description,
                **({"limb_axis_m": [list(e) for e in self.limb_axis], "robot": self.robot}
                   if self.robot is not None else {}),
                "segments": [{"name": s.name, "t0_s": s.t0, "t1_s": s.t1,
                              "start_m": list(s.start), "end_m": list(s.end),
                              "profile": s.profile} for s in self.segments]}

    @classmethod
    def from_dict(cls, d: dict) -> ScenarioConfig:
        segs = tuple(Segment(s["t0_s"], s["t1_s"], tuple(s["start_m"]), tuple(s["end_m"]),
                             s["profile"], s.get("name", "")) for s in d["segments"])
        return cls(name=d["name"], segments=segs, surface_x=d["surface_x_m"],
                   duration=d["duration_s"], theta0=tuple(d["theta0_rad"]),
                   free_motion_end=d["free_motion_end_s"],
                   safe_stop_armed_from=d["safe_stop_armed_from_s"],
                   approach_speed=d["approach_speed_m_s"],
                   # run files written before the scenarios beyond the paper's clamp
                   geometry=d.get("geometry", "plane"), surface_y=d.get("surface_y_m", 0.0),
                   normal=tuple(d.get("normal", (1.0, 0.0))),
                   limb_center=tuple(d.get("limb_center_m", (0.0, 0.0))),
                   limb_radius=d.get("limb_radius_m", 0.0),
                   environment=d.get("environment", "tissue"),
                   human=d.get("human", "clamped"), description=d.get("description", ""),
                   limb_axis=tuple(tuple(e) for e in d.get("limb_axis_m", ())),
                   robot=d.get("robot"))


def _replace(obj, **kw):
    return dataclasses.replace(obj, **kw)


def paper_clamp(approach_speed: float = 0.25, surface_x: float = 0.250,
                compression: float = 0.0324, duration: float = 20.0,
                approach_start: float = 10.0) -> ScenarioConfig:
    """The paper's clamping test (Table III), parameterised.

    Parameters
    ----------
    approach_speed : float
        M-III speed, the contact velocity v_c [m/s] (paper: 0.25).
    surface_x : float
        Tissue surface x_s [m] (paper: 0.250).
    compression : float
        Commanded penetration beyond the surface at the end of M-III [m] (paper: 0.0324,
        i.e. M-III ends at x = 282.4 mm).
    duration : float
        Simulated time [s] (paper: 20).
    approach_start : float
        Start time of M-III [s] (paper: 10).
    """
    check_range("velocity", approach_speed)
    if not (math.isfinite(compression) and compression > 0):
        raise ParameterError(f"compression must be > 0 [m], got {quote(compression)}")
    if not (math.isfinite(approach_start) and approach_start >= 7.0):
        raise ParameterError("approach_start must be >= 7 s (after M-II)")
    p0 = (0.0, -0.370)
    p1 = (0.030, -0.298)
    p2 = (0.150, 0.0)
    p3 = (surface_x + compression, 0.0)
    if p3[0] <= p2[0]:
        raise ParameterError(f"tissue surface x_s = {surface_x} m must lie beyond the M-III "
                             f"start x = {p2[0]} m")
    t3 = approach_start + (p3[0] - p2[0]) / approach_speed
    segs = (Segment(0.0, 1.0, p0, p1, "quintic", "M-I"),
            Segment(3.0, 7.0, p1, p2, "quintic", "M-II"),
            Segment(approach_start, t3, p2, p3, "linear", "M-III"))
    t_contact = approach_start + (surface_x - p2[0]) / approach_speed
    return ScenarioConfig("paper-clamp", segs, surface_x, float(duration),
                          free_motion_end=t_contact, safe_stop_armed_from=approach_start,
                          approach_speed=float(approach_speed),
                          description="the paper's clamp (Table III): the end effector into "
                                      "tissue at x = 250 mm, base fixed")


def _paper_variant(name: str, description: str, **fields):
    """A scenario on the paper's path (Table III) with another environment or human side."""
    def build(approach_speed: float = 0.25, duration: float = 20.0) -> ScenarioConfig:
        return dataclasses.replace(paper_clamp(approach_speed=approach_speed, duration=duration),
                                   name=name, description=description, **fields)
    build.__doc__ = f"``{name}``: {description} (the paper's path at ``approach_speed`` [m/s])."
    return build


rigid_clamp = _paper_variant(
    "rigid-clamp", "the paper's path against a rigid obstacle at x = 250 mm (penalty contact)",
    environment="rigid")
iso_clamp = _paper_variant(
    "iso-clamp", "the paper's path against the ISO/TS 15066 spring of the body region at "
    "x = 250 mm", environment="spring")
free_bump = _paper_variant(
    "free-bump", "the paper's approach into a free limb of the region's mass m_H (no backing: "
    "a transient contact)", human="free")

#: ``oblique-clamp``: the approach point and direction (45° to both axes).
OBLIQUE_START = (0.100, -0.100)
OBLIQUE_NORMAL = (math.sqrt(0.5), math.sqrt(0.5))
#: Distance of the surface from the approach point along the normal [m] (contact 0.4 s into
#: the approach at 250 mm/s, as in the paper).
OBLIQUE_GAP = 0.100


def oblique_clamp(approach_speed: float = 0.25, duration: float = 20.0,
                  compression: float = 0.0324) -> ScenarioConfig:
    """``oblique-clamp``: M-I as the paper's, M-II to (100, −100) mm, then the approach at 45°
    to both axes, u = (1, 1)/√2, into tissue whose surface is 100 mm ahead, commanded
    ``compression`` [m] beyond it; clamped.  The per-axis L_index of eq. 18 then lets the norm
    of the momentum reach √2 L_index before both axes engage.

    Parameters
    ----------
    approach_speed : float
        Approach speed v_c [m/s].
    duration : float
        Simulated time [s].
    compression : float
        Commanded penetration [m].
    """
    check_range("velocity", approach_speed)
    ux, uy = OBLIQUE_NORMAL
    a = OBLIQUE_START
    s = (a[0] + OBLIQUE_GAP * ux, a[1] + OBLIQUE_GAP * uy)
    end = (s[0] + compression * ux, s[1] + compression * uy)
    t0 = 10.0
    t1 = t0 + (OBLIQUE_GAP + compression) / approach_speed
    segs = (Segment(0.0, 1.0, (0.0, -0.370), (0.030, -0.298), "quintic", "M-I"),
            Segment(3.0, 7.0, (0.030, -0.298), a, "quintic", "M-II"),
            Segment(t0, t1, a, end, "linear", "M-III"))
    return ScenarioConfig("oblique-clamp", segs, s[0], float(duration), surface_y=s[1],
                          normal=OBLIQUE_NORMAL, free_motion_end=t0 + OBLIQUE_GAP / approach_speed,
                          safe_stop_armed_from=t0, approach_speed=float(approach_speed),
                          description="a clamp approached at 45° to both axes (the per-axis "
                                      "L_index question)")


#: ``link-clamp``: the limb cross-section link 2 strikes (centre, radius) [m].
LINK_CLAMP_LIMB = ((0.170, -0.088), 0.040)


def _elbow_up_links(x: float, y: float, l1: float = 0.160, l2: float = 0.210):
    """Elbow and end effector of the Table II arm with the end effector at (x, y) [m], on the
    branch θ2 > 0 the paper's path keeps."""
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    th2 = math.acos(max(-1.0, min(1.0, c2)))
    th1 = math.atan2(y, x) - math.atan2(l2 * math.sin(th2), l1 + l2 * math.cos(th2))
    return (l1 * math.cos(th1), l1 * math.sin(th1)), (x, y)


def _segment_distance(a, b, c) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    f = max(0.0, min(1.0, ((c[0] - a[0]) * dx + (c[1] - a[1]) * dy) / (dx * dx + dy * dy)))
    return math.hypot(c[0] - a[0] - f * dx, c[1] - a[1] - f * dy)


def link_clamp(approach_speed: float = 0.25, duration: float = 20.0) -> ScenarioConfig:
    """``link-clamp``: the paper's path, but a clamped limb (a circle of radius 40 mm centred at
    (170, −88) mm, tissue) lies where link 2, not the end effector, strikes it during M-III:
    the commanded path would push link 2's middle 30 mm into it while the end effector stays
    more than 48 mm away.  ``free_motion_end`` is when the commanded (perfectly tracked) link
    first touches it.

    Parameters
    ----------
    approach_speed : float
        M-III speed [m/s].
    duration : float
        Simulated time [s].
    """
    base = paper_clamp(approach_speed=approach_speed, duration=duration)
    centre, radius = LINK_CLAMP_LIMB
    m3 = base.segments[-1]
    lo, hi = m3.start[0], m3.end[0]
    for _ in range(60):   # bisection on the approach: the commanded link 2 meets the circle
        mid = 0.5 * (lo + hi)
        elbow, tip = _elbow_up_links(mid, 0.0)
        if _segment_distance(elbow, tip, centre) > radius:
            lo = mid
        else:
            hi = mid
    t_touch = m3.t0 + (hi - m3.start[0]) / approach_speed
    return dataclasses.replace(
        base, name="link-clamp", geometry="circle", limb_center=centre, limb_radius=radius,
        free_motion_end=t_touch, description="link 2 (not the end effector) strikes a clamped "
                                             "limb; the end effector never touches")


def with_approach_speed(sc: ScenarioConfig, approach_speed: float) -> ScenarioConfig:
    """The scenario at another contact velocity [m/s]: ``paper-clamp`` keeps its surface,
    penetration, M-III start and duration; the other named scenarios are rebuilt at that speed
    with their duration."""
    if sc.name != "paper-clamp":
        return get_scenario(sc.name, approach_speed=approach_speed, duration=sc.duration)
    approach = sc.segments[-1]
    return paper_clamp(approach_speed=approach_speed, surface_x=sc.surface_x,
                       compression=approach.end[0] - sc.surface_x,
                       duration=sc.duration, approach_start=approach.t0)


#: Natural start poses of the shipped spatial robots [rad]: the Panda's "ready" pose
#: (franka_ros), the UR5 with its tool pointing down in front of the base.
ARM_POSES = {"panda": (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4),
             "ur5": (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)}
#: Radius of the upper arm's capsule [m] (the limb of ``link-clamp``) and its half-length.
UPPER_ARM_RADIUS, UPPER_ARM_HALF_LENGTH = LINK_CLAMP_LIMB[1], 0.15


def arm_clamp(robot: str, approach_speed: float = 0.25, duration: float = 20.0,
              gap: float = 0.05, compression: float = 0.0324,
              approach_start: float = 1.0) -> ScenarioConfig:
    """``<robot>-clamp``: from the robot's natural pose (:data:`ARM_POSES`, at rest) the tool
    point moves straight down (−z) at ``approach_speed`` onto a clamped upper arm lying on a
    rigid support along y, its axis ``gap`` + the limb's radius below the tool; the path ends
    ``compression`` inside the limb's surface and holds (docs/model.md §12).

    Parameters
    ----------
    robot : str
        A shipped robot with a pose in :data:`ARM_POSES`.
    approach_speed : float
        Speed of the approach, the contact velocity v_c [m/s].
    duration : float
        Simulated time [s].
    gap : float
        Free travel before the contact [m], > 0.
    compression : float
        Commanded penetration at the end of the approach [m], > 0 (the paper's 32.4 mm).
    approach_start : float
        Start of the approach [s] (the arm rests at its pose before).
    """
    check_range("velocity", approach_speed)
    q0 = ARM_POSES[robot]
    p0 = tuple(float(v) for v in load_robot(robot).tool_position(np.array(q0)))
    r = UPPER_ARM_RADIUS
    centre = (p0[0], p0[1], p0[2] - gap - r)
    axis = ((centre[0], centre[1] - UPPER_ARM_HALF_LENGTH, centre[2]),
            (centre[0], centre[1] + UPPER_ARM_HALF_LENGTH, centre[2]))
    p1 = (p0[0], p0[1], p0[2] - gap - compression)
    t1 = approach_start + (gap + compression) / approach_speed
    t_contact = approach_start + gap / approach_speed
    segs = (Segment(approach_start, t1, p0, p1, "linear", "approach"),)
    return ScenarioConfig(f"{robot}-clamp", segs, 0.0, float(duration), theta0=q0,
                          free_motion_end=t_contact, safe_stop_armed_from=approach_start,
                          approach_speed=float(approach_speed), geometry="capsule",
                          normal=(0.0, 0.0, -1.0), limb_center=centre, limb_radius=r,
                          limb_axis=axis, robot=robot,
                          description=f"the {robot}'s tool down onto a clamped upper arm on a "
                                      f"support, from its natural pose (3-D)")


def panda_clamp(approach_speed: float = 0.25, duration: float = 20.0) -> ScenarioConfig:
    """``panda-clamp``: :func:`arm_clamp` on the Franka Panda."""
    return arm_clamp("panda", approach_speed, duration)


def ur5_clamp(approach_speed: float = 0.25, duration: float = 20.0) -> ScenarioConfig:
    """``ur5-clamp``: :func:`arm_clamp` on the UR5."""
    return arm_clamp("ur5", approach_speed, duration)


#: Spatial scenarios, each run on its robot's chain (not in maps or the pipeline yet: those
#: resume runs from snapshots, which the chain's loop does not take).
ARM_SCENARIOS = {"panda-clamp": panda_clamp, "ur5-clamp": ur5_clamp}

#: Named scenarios.
SCENARIOS = {"paper-clamp": paper_clamp, "rigid-clamp": rigid_clamp, "iso-clamp": iso_clamp,
             "oblique-clamp": oblique_clamp, "link-clamp": link_clamp, "free-bump": free_bump}


def scenario_descriptions(spatial: bool = True) -> dict:
    """Scenario name -> its one-line description (``momsafe simulate --list-scenarios``);
    without ``spatial`` only the planar ones (what maps and pipelines run)."""
    builders = (*SCENARIOS.items(), *(ARM_SCENARIOS.items() if spatial else ()))
    return {name: build().description for name, build in builders}


def get_scenario(name: str, **kw) -> ScenarioConfig:
    """Build a named scenario; an unknown name lists the valid ones."""
    build = SCENARIOS.get(name) or ARM_SCENARIOS.get(name)
    if build is None:
        raise ParameterError(f"unknown scenario {quote(name)}; valid: "
                             f"{', '.join(sorted(SCENARIOS))}; on their robots: "
                             f"{', '.join(sorted(ARM_SCENARIOS))}")
    return build(**kw)


@njit(cache=True, inline="always")
def compression_mm(x, surface_x):
    """Tissue compression δ = max(0, x − x_s) [mm] for the end-effector x [m] and the surface
    x_s [m] (docs/model.md §5); the tissue pushes back with F_ext = (−F, 0)."""
    return max(0.0, x - surface_x) * 1000.0


#: Columns of :meth:`ScenarioConfig.segment_array`.
SEG_T0, SEG_T1, SEG_X0, SEG_Y0, SEG_X1, SEG_Y1, SEG_KIND = range(7)
#: ... and of a spatial path's z0, z1.
SEG_Z0, SEG_Z1 = 7, 8


#: Where :func:`path_phase` finds the setpoint: moving along a segment, resting at a
#: segment's end (between segments, after the last) or at its start (before the first).
MOVING, AT_END, AT_START = 0, 1, 2


@njit(cache=True, inline="always")
def path_phase(t, seg, i):
    """The segment of the path at time t [s] and the progress along it, searching from row
    ``i`` on (t only grows in a run): (i, row, where, s [-], ds/dt [1/s]) with ``where`` one
    of :data:`MOVING`, :data:`AT_END`, :data:`AT_START`; s is quintic (rest to rest) or
    linear in time by the segment's kind."""
    n = seg.shape[0]
    while i < n and t > seg[i, SEG_T1]:
        i += 1
    if i == n:
        return i, n - 1, AT_END, 0.0, 0.0
    t0 = seg[i, SEG_T0]
    if t < t0:
        if i == 0:
            return i, 0, AT_START, 0.0, 0.0
        return i, i - 1, AT_END, 0.0, 0.0
    T = seg[i, SEG_T1] - t0
    tau = (t - t0) / T
    if seg[i, SEG_KIND] == QUINTIC:
        s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        ds = 30.0 * tau * tau * (1.0 - 2.0 * tau + tau * tau) / T
    else:
        s = tau
        ds = 1.0 / T
    return i, i, MOVING, s, ds


@njit(cache=True, inline="always")
def path_coordinate(seg, row, where, s, ds, c0, c1):
    """One coordinate of the setpoint and its rate [m, m/s] from :func:`path_phase`, for the
    segment table's start and end columns ``c0``, ``c1``."""
    if where == AT_END:
        return seg[row, c1], 0.0
    if where == AT_START:
        return seg[row, c0], 0.0
    d = seg[row, c1] - seg[row, c0]
    return seg[row, c0] + s * d, ds * d


@njit(cache=True, inline="always")
def desired_from(t, seg, i):
    """Desired position and velocity at time t [s], searching the segments from row ``i`` on.

    Parameters
    ----------
    t : float
        Time [s].
    seg : numpy.ndarray
        Segment table of :meth:`ScenarioConfig.segment_array` [s, m].
    i : int
        First segment that may still contain t: 0, or the index this function returned for an
        earlier time (t only grows in a run, so the search never goes back).

    Returns
    -------
    x_d, y_d, x_d', y_d', i : float, float, float, float, int
        Setpoint [m] and its velocity [m/s]; the segment index to pass at the next time.
        Before the first segment the setpoint is its start, between segments the previous end
        (hold), after the last its end.
    """
    i, row, where, s, ds = path_phase(t, seg, i)
    x, vx = path_coordinate(seg, row, where, s, ds, SEG_X0, SEG_X1)
    y, vy = path_coordinate(seg, row, where, s, ds, SEG_Y0, SEG_Y1)
    return x, y, vx, vy, i


@njit(cache=True, inline="always")
def desired_from3(t, seg, i):
    """:func:`desired_from` of a spatial path (a :meth:`ScenarioConfig.segment_array` with
    z0, z1 after the planar columns): (x_d, y_d, z_d, x_d', y_d', z_d', i) [m, m/s, -]."""
    i, row, where, s, ds = path_phase(t, seg, i)
    x, vx = path_coordinate(seg, row, where, s, ds, SEG_X0, SEG_X1)
    y, vy = path_coordinate(seg, row, where, s, ds, SEG_Y0, SEG_Y1)
    z, vz = path_coordinate(seg, row, where, s, ds, SEG_Z0, SEG_Z1)
    return x, y, z, vx, vy, vz, i


@njit(cache=True)
def desired(t, seg):
    """Desired position and velocity (x_d, y_d, x_d', y_d') [m, m/s] at time t [s]
    (:func:`desired_from` searching from the first segment)."""
    xd, yd, vxd, vyd, _ = desired_from(t, seg, 0)
    return xd, yd, vxd, vyd
