"""Pipeline specification: the TOML file that describes a study, validated on load.

Example (``pipelines/upper_arm_validation.toml``)::

    [pipeline]
    name = "upper_arm_validation"

    [data]
    raw = "data/raw"          # relative to the pipeline file's repository root
    subjects = "*"            # glob over subject folder names

    [fit]
    model = "ode"             # ode | closed-form
    bootstrap = 0

    [criteria]
    body_region = "upper_arm_elbow"   # or: energy = 1.5 [J]   or: l_index = [10, 10] [N*s]
    contact = "transient"             # transient | quasi-static
    velocity = 0.25                   # contact velocity v_c [m/s]

    [simulate]
    scenario = "paper-clamp"      # or rigid-clamp, iso-clamp, oblique-clamp, link-clamp, free-bump
    tissue_scale = 1.0            # multiplies the environment's stiffness
    cases = ["adjust", "none", "no-compensator", "safe-stop"]
    tissue = "fit"            # fit (each subject's fitted tissue) | table1

    [sweep]                   # optional: summary-only runs of the adjust case
    l_index = [5.0, 10.0, 15.0]                  # [N*s]
    velocity = { start = 0.1, stop = 0.4, num = 4 }   # v_c [m/s]
    monte_carlo = { samples = 20, seed = 1 }   # tissue drawn from each fit's 95 % CIs
    gains = { Kp = [1200, 1600] }              # Kp, Kd, K1, K2, gc (both axes)
    tissue = { c2 = [0.3, 0.4] }               # gamma1..c3, replacing the fitted value

    [report]                  # optional
    output = "reports/upper_arm_validation.pdf"   # default: <output folder>/<name>.pdf

Every unknown key and every bad value is reported with the file and the expected form.  The
criterion and sweep keys are unit-less, their units documented (docs/pipelines.md), and named
like the command line's options; the old unit-suffixed spellings (:data:`RENAMED`) are
accepted for one release, each with a note in :attr:`PipelineSpec.deprecations`.  The
internal form (``criteria``, sweep points) keeps the unit-suffixed names, so the records a run
writes do not change.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from momsafe_cli.atomic import guard_not_raw
from momsafe_cli.criteria import ISO_TS_15066_BODY_MODEL, criterion_record
from momsafe_cli.errors import ConfigError, InputError, quote
from momsafe_cli.maps.axes import AXES, MAX_AXES, axis_from_values
from momsafe_cli.maps.grid import MapSpec
from momsafe_cli.ranges import check_range
from momsafe_cli.sim.config import CASES, DEFAULT_BODY_REGION, DEFAULT_DT, MAX_STEP_RATE
from momsafe_cli.sim.inputs import gains_with
from momsafe_cli.sim.scenario import SCENARIOS
from momsafe_cli.tissue.model import PARAM_NAMES, PARAM_UNITS

_FIT_MODELS = ("ode", "closed-form")
#: Most sweep points per subject a pipeline may ask for (a typo in a range is caught early).
MAX_SWEEP_POINTS = 1_000_000
_CONTACTS = ("transient", "quasi-static")
_TISSUES = ("fit", "table1")
#: The default study, relative to the project root.
DEFAULT_PIPELINE = Path("pipelines") / "upper_arm_validation.toml"

#: Old spellings of pipeline keys, accepted for one release: section -> {old key: new key}.
RENAMED = {
    "criteria": {"velocity_m_s": "velocity", "energy_J": "energy", "l_index_Ns": "l_index"},
    "sweep": {"v_c_m_s": "velocity", "l_index_Ns": "l_index"},
}


@dataclass(frozen=True)
class SweepRange:
    """A sweep axis: explicit values, or ``{start, stop, num}`` (inclusive linspace)."""

    values: tuple[float, ...]


@dataclass(frozen=True)
class PipelineSpec:
    """A validated pipeline file. Paths are absolute (resolved against ``root``)."""

    path: Path
    root: Path
    name: str
    raw: Path
    subjects: str = "*"
    fit_model: str = "ode"
    fit_bootstrap: int = 0
    fit_seed: int = 0
    criteria: dict = field(default_factory=dict)
    scenario: str = "paper-clamp"
    cases: tuple[str, ...] = tuple(CASES)
    tissue: str = "fit"
    dt_s: float | None = None
    sweep_l_index: tuple[float, ...] = ()
    sweep_v_c: tuple[float, ...] = ()
    sweep_gains: dict = field(default_factory=dict)
    sweep_tissue: dict = field(default_factory=dict)
    tissue_scale: float = 1.0
    sweep_tissue_scale: tuple[float, ...] = ()
    monte_carlo_samples: int = 0
    monte_carlo_seed: int = 0
    sweep_chunk: int = 50
    report_output: Path | None = None  # [report] output or --report; None: in the run folder
    report_enabled: bool = True
    deprecations: tuple[str, ...] = ()  # one note per old key spelling the file used
    map: dict | None = None  # [map]: a MapSpec.to_dict(), or None
    map_chunk: int = 100

    @property
    def default_out(self) -> Path:
        """Where a run writes when no ``--out-dir`` is given: ``<root>/out/<name>``."""
        return self.root / "out" / self.name

    def report_path(self, out_dir) -> Path | None:
        """The report a run into ``out_dir`` builds: ``[report] output`` (or ``--report``) if
        given, else ``<out_dir>/<name>.pdf``; None when ``[report] enabled = false``."""
        if not self.report_enabled:
            return None
        if self.report_output is not None:
            return self.report_output
        return Path(out_dir).resolve() / f"{self.name}.pdf"

    def with_report(self, path) -> PipelineSpec:
        """This spec with its report written to ``path`` (``momsafe run --report``; enables
        the report even when the file says ``enabled = false``)."""
        return dataclasses.replace(self, report_output=_report_file(path, str(path), "--report"),
                                   report_enabled=True)

    @property
    def has_sweep(self) -> bool:
        return bool(self.sweep_l_index or self.sweep_v_c or self.monte_carlo_samples
                    or self.sweep_gains or self.sweep_tissue or self.sweep_tissue_scale)

    def sweep_points(self) -> list[dict]:
        """The Cartesian product of the sweep axes, each point a dict (deterministic order).

        Monte Carlo samples add an index ``mc`` (0..samples-1); the tissue draw for a sample is
        made from the subject's fit with a seed derived from ``monte_carlo_seed`` and ``mc``.
        """
        axes = []
        if self.sweep_l_index:
            axes.append([("l_index_Ns", v) for v in self.sweep_l_index])
        if self.sweep_v_c:
            axes.append([("v_c_m_s", v) for v in self.sweep_v_c])
        if self.sweep_tissue_scale:
            axes.append([("tissue_scale", v) for v in self.sweep_tissue_scale])
        for gain, values in sorted(self.sweep_gains.items()):
            axes.append([(gain, v) for v in values])
        for param, values in sorted(self.sweep_tissue.items()):
            axes.append([(param, v) for v in values])
        if self.monte_carlo_samples:
            axes.append([("mc", i) for i in range(self.monte_carlo_samples)])
        if not axes:
            return []
        return [dict(combo) for combo in itertools.product(*axes)]


def _err(path, message):
    return ConfigError(message, path=path)


def _take(table: dict, allowed: dict, path, section: str) -> dict:
    """Check a table's keys against ``allowed`` (key -> expected form) and return it."""
    if not isinstance(table, dict):
        raise _err(path, f"[{section}] must be a table")
    for key in table:
        if key not in allowed:
            forms = ", ".join(f"{k} ({v})" for k, v in allowed.items())
            raise _err(path, f"unknown key '{key}' in [{section}]; expected one of: {forms}")
    return table


def _take_renamed(table, allowed: dict, path, section: str, notes: list) -> tuple[dict, dict]:
    """:func:`_take` after renaming the old spellings of :data:`RENAMED` (a note in ``notes``
    for each); also returns new key -> the spelling the file used (for error messages)."""
    if not isinstance(table, dict):
        raise _err(path, f"[{section}] must be a table")
    out: dict = {}
    spelled: dict = {}
    for key, value in table.items():
        new = RENAMED.get(section, {}).get(key, key)
        if new in out:
            raise _err(path, f"[{section}] gives both {spelled[new]} and {key}: keep {new}")
        out[new], spelled[new] = value, key
        if new != key:
            notes.append(f"[{section}] {key} is deprecated and will be removed in the next "
                         f"release; use {new}")
    return _take(out, allowed, path, section), spelled


def _integer(value, path, where, *, positive=True) -> int:
    """A whole number of the pipeline file (see :func:`_number`)."""
    return int(_number(value, path, where, positive=positive, integer=True))


def _number(value, path, where, *, positive=True, integer=False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if integer:
        ok = ok and float(value).is_integer()
    if ok and positive:
        ok = value > 0
    if not ok:
        kind = "integer" if integer else "number"
        form = f"a positive {kind}" if positive else f"an {kind}" if integer else f"a {kind}"
        raise _err(path, f"{where} must be {form}, got {quote(value)}")
    return int(value) if integer else float(value)


def _in_range(name: str, value, path, where) -> float:
    """A value of option ``name`` within the range a run takes (:mod:`momsafe_cli.ranges`)."""
    try:
        return check_range(name, value, where)
    except InputError as exc:
        raise _err(path, str(exc)) from None


def _choice(value, choices, path, where) -> str:
    if value not in choices:
        raise _err(path, f"{where} must be one of {', '.join(choices)}; got {quote(value)}")
    return value


def _sweep_axis(value, path, where) -> tuple[float, ...]:
    if isinstance(value, list):
        if not value:
            raise _err(path, f"{where} must not be empty")
        return tuple(_number(v, path, f"{where} entries") for v in value)
    if isinstance(value, dict):
        _take(value, {"start": "number", "stop": "number", "num": "integer >= 2"}, path, where)
        try:
            start, stop, num = value["start"], value["stop"], value["num"]
        except KeyError as exc:
            raise _err(path, f"{where} needs start, stop and num (missing {exc.args[0]})") from None
        start = _number(start, path, f"{where}.start")
        stop = _number(stop, path, f"{where}.stop")
        num = _integer(num, path, f"{where}.num")
        if num < 2:
            raise _err(path, f"{where}.num must be >= 2, got {num}")
        if num > MAX_SWEEP_POINTS:   # before the values are listed
            raise _err(path, f"{where}.num = {num:,} is more than {MAX_SWEEP_POINTS:,} values")
        return tuple(start + (stop - start) * i / (num - 1) for i in range(num))
    raise _err(path, f"{where} must be a list of numbers or {{start, stop, num}}, "
                     f"got {quote(value)}")


def _check_criteria(criteria: dict, path) -> None:
    """Derive the criterion once now, so that an unknown or non-permissible body region is
    reported with the pipeline file before anything runs."""
    try:
        criterion_record(criteria)
    except InputError as exc:
        raise _err(path, f"[criteria] {exc}") from None


def _check_step(dt_s, gains: dict, path) -> None:
    """The control step against the stability bound for the largest swept gains."""
    rate = gains_with({g: max(v) for g, v in gains.items()}).max_rate()
    dt = dt_s if dt_s is not None else DEFAULT_DT
    if dt * rate > MAX_STEP_RATE:
        raise _err(path, f"[simulate] dt_s = {dt:g} s is too large for stability with the "
                         f"fastest loop rate {rate:g} 1/s: use dt_s <= {MAX_STEP_RATE / rate:g}")


def _report_file(target, given: str, where: str, spec_path=None) -> Path:
    """A report PDF path, checked: ends in .pdf and is not under data/raw."""
    def err(message):
        return _err(spec_path, message) if spec_path is not None else ConfigError(message)

    if not str(given).endswith(".pdf"):
        raise err(f"{where} must be a path ending in .pdf, got {quote(given)}")
    try:
        return guard_not_raw(target)
    except InputError:
        raise err(f"{where} {quote(given)} is under data/raw (raw data is read-only)") from None


def _inside_project(root: Path, given: str, where: str, spec_path) -> Path:
    """``root / given``, refused unless it lies inside the project ``root`` (after ``..`` and
    symbolic links): a pipeline file, which may come from anyone, writes nowhere else.  A file
    outside the project is named on the command line (``momsafe run --report FILE``)."""
    target = root / given
    if Path(given).is_absolute() or root.resolve() not in target.resolve().parents:
        raise _err(spec_path, f"{where} {quote(given)} leads outside the project {root}: give "
                              "a path inside it, or name a file elsewhere on the command line "
                              "(momsafe run --report FILE)")
    return target


def _check_name(name, path) -> str:
    """A pipeline's name, which names its output folder and report (``out/<name>/<name>.pdf``):
    a non-empty string that is one plain file name, without a leading dot (``..`` would be the
    folder above ``out/``, ``.x`` a hidden report), a separator or a control character."""
    if (not isinstance(name, str) or not name.strip() or name.startswith(".")
            or any(c in name for c in "/\\") or any(ord(c) < 32 or ord(c) == 127 for c in name)):
        raise _err(path, "[pipeline] name must be a file name (not empty, no '/' or '\\', no "
                         f"leading '.', no control character), got {quote(name)}")
    return name


def find_default_pipeline(start=None) -> Path:
    """The default study (:data:`DEFAULT_PIPELINE`) of the project holding ``start`` (the
    current folder by default): looked up in ``start`` and each of its parents.

    Raises
    ------
    ConfigError
        No parent holds it: names where it looked and how to name a pipeline file.
    """
    here = Path(start if start is not None else Path.cwd()).resolve()
    for folder in (here, *here.parents):
        candidate = folder / DEFAULT_PIPELINE
        if candidate.is_file():
            return candidate
    raise ConfigError(f"no pipeline file given and no {DEFAULT_PIPELINE} in {here} or any "
                      "folder above it: name one, e.g. momsafe run path/to/study.toml")


def _map_table(table, path, criteria: dict, scenario: str, tissue_scale: float, dt_s):
    """The ``[map]`` table as a :meth:`MapSpec.to_dict` (None without one), and its chunk."""
    if table is None:
        return None, 100
    m = _take(table, {"scenario": "|".join(SCENARIOS), "strategies": "list of cases",
                      "vary": "table of axis -> list or {start, stop, num, log}",
                      "l_index": "number [N*s]", "body_region": "ISO/TS 15066 region",
                      "velocity": "number [m/s]", "tissue_scale": "number > 0",
                      "chunk": "cells per task"}, path, "map")
    vary = m.get("vary")
    if not isinstance(vary, dict) or not vary:
        raise _err(path, "[map] needs vary = { AXIS = [values] or {start, stop, num, log}, "
                         f"... }} with 1 to {MAX_AXES} axes (axes: {', '.join(AXES)})")
    axes = []
    for name, value in vary.items():
        where = f"[map.vary] {name}"
        if name not in AXES:
            raise _err(path, f"{where}: unknown axis; valid: {', '.join(AXES)}")
        log = False
        if name == "body_region":
            values = (list(ISO_TS_15066_BODY_MODEL) if value == "all" else value)
            if not isinstance(values, list) or not all(isinstance(v, str) for v in values):
                raise _err(path, f"{where} must be \"all\" or a list of region names")
        elif isinstance(value, dict) and "log" in value:
            log = value["log"]
            if not isinstance(log, bool):
                raise _err(path, f"{where}.log must be true or false")
            rng = {k: v for k, v in value.items() if k != "log"}
            values = _sweep_axis(rng, path, where)
            if log:
                start, stop, num = values[0], values[-1], len(values)
                if start <= 0 or stop <= 0:
                    raise _err(path, f"{where}: a log range needs start and stop > 0")
                values = tuple(start * (stop / start) ** (i / (num - 1)) for i in range(num))
        else:
            values = _sweep_axis(value, path, where)
        try:
            axes.append(axis_from_values(name, values, log, where))
        except ConfigError as exc:
            raise _err(path, str(exc)) from None
    strategies = m.get("strategies", ["adjust"])
    if not isinstance(strategies, list) or not all(isinstance(s, str) for s in strategies):
        raise _err(path, "[map] strategies must be a list of cases")
    l_index = m.get("l_index")
    if l_index is None and "l_index_Ns" in criteria:
        l_index = min(criteria["l_index_Ns"])
    if l_index is not None and "l_index" not in vary:
        l_index = _number(l_index, path, "[map] l_index")
    else:
        l_index = None
    try:
        spec = MapSpec(axes=tuple(axes), strategies=tuple(strategies),
                       scenario=m.get("scenario", scenario), l_index=l_index,
                       body_region=m.get("body_region",
                                         criteria.get("body_region", DEFAULT_BODY_REGION)),
                       contact=criteria.get("contact", "transient"),
                       velocity=_number(m.get("velocity", criteria["velocity_m_s"]), path,
                                        "[map] velocity"),
                       tissue_scale=_number(m.get("tissue_scale", tissue_scale), path,
                                            "[map] tissue_scale"), dt=dt_s)
    except ConfigError as exc:
        raise _err(path, f"[map] {exc}") from None
    chunk = _integer(m.get("chunk", 100), path, "[map] chunk")
    return spec.to_dict(), chunk


def find_root(path: Path) -> Path:
    """The project root for a pipeline file: the parent of ``pipelines/``, else its folder."""
    folder = path.parent
    return folder.parent if folder.name == "pipelines" else folder


def load_spec(path) -> PipelineSpec:
    """Read and validate a pipeline TOML file.

    Parameters
    ----------
    path : str or Path
        The pipeline file.

    Raises
    ------
    ConfigError
        Unreadable or malformed TOML (with line and column), an unknown key, or a bad value.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise _err(path, "pipeline file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise _err(path, f"cannot read pipeline file: {exc}") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _err(path, f"invalid TOML: {exc}") from None

    _take(doc, {"pipeline": "table", "data": "table", "fit": "table", "criteria": "table",
                "simulate": "table", "sweep": "table", "map": "table", "report": "table"},
          path, "top level")
    root = find_root(path.resolve())

    pipe = _take(doc.get("pipeline", {}), {"name": "string", "description": "string"},
                 path, "pipeline")
    name = _check_name(pipe.get("name", path.stem), path)

    data = _take(doc.get("data", {}), {"raw": "path", "subjects": "glob"}, path, "data")
    raw = data.get("raw", "data/raw")
    subjects = data.get("subjects", "*")
    if not isinstance(raw, str) or not isinstance(subjects, str):
        raise _err(path, "[data] raw and subjects must be strings")

    fit = _take(doc.get("fit", {}), {"model": "|".join(_FIT_MODELS),
                                     "bootstrap": "integer >= 0", "seed": "integer"},
                path, "fit")
    model = _choice(fit.get("model", "ode"), _FIT_MODELS, path, "[fit] model")
    bootstrap = _integer(fit.get("bootstrap", 0), path, "[fit] bootstrap",
                        positive=False)
    if bootstrap < 0:
        raise _err(path, "[fit] bootstrap must be >= 0")
    seed = _integer(fit.get("seed", 0), path, "[fit] seed", positive=False)

    notes: list[str] = []
    crit, said = _take_renamed(doc.get("criteria", {}),
                               {"body_region": "ISO/TS 15066 region", "energy": "[J] > 0",
                                "l_index": "[N*s] number or [x, y]",
                                "contact": "|".join(_CONTACTS), "velocity": "[m/s] > 0"},
                               path, "criteria", notes)
    given = [said[k] for k in ("body_region", "energy", "l_index") if k in crit]
    if len(given) > 1:
        raise _err(path, f"[criteria] takes one of body_region, energy, l_index; got {given}")
    # The internal form keeps the unit-suffixed names (criteria.json "inputs" unchanged).
    criteria = {"velocity_m_s": _number(crit.get("velocity", 0.25), path,
                                        f"[criteria] {said.get('velocity', 'velocity')}"),
                "contact": _choice(crit.get("contact", "transient"), _CONTACTS, path,
                                   "[criteria] contact")}
    if "energy" in crit:
        criteria["energy_J"] = _number(crit["energy"], path, f"[criteria] {said['energy']}")
    elif "l_index" in crit:
        value = crit["l_index"]
        values = value if isinstance(value, list) else [value, value]
        if len(values) != 2:
            raise _err(path, f"[criteria] {said['l_index']} must be a number or [x, y]")
        criteria["l_index_Ns"] = [_number(v, path, f"[criteria] {said['l_index']}")
                                  for v in values]
    else:
        region = crit.get("body_region", "upper_arm_elbow")
        if not isinstance(region, str):
            raise _err(path, f"[criteria] body_region must be a string, got {quote(region)}")
        criteria["body_region"] = region

    _check_criteria(criteria, path)

    sim = _take(doc.get("simulate", {}), {"scenario": "|".join(SCENARIOS),
                                          "tissue_scale": "number > 0",
                                          "cases": "list of cases",
                                          "tissue": "|".join(_TISSUES), "dt_s": "number > 0"},
                path, "simulate")
    scenario = _choice(sim.get("scenario", "paper-clamp"), tuple(SCENARIOS), path,
                       "[simulate] scenario")
    tissue_scale = _in_range("tissue_scale", sim.get("tissue_scale", 1.0), path,
                             "[simulate] tissue_scale")
    cases = sim.get("cases", list(CASES))
    if not isinstance(cases, list) or not cases:
        raise _err(path, f"[simulate] cases must be a non-empty list from {', '.join(CASES)}")
    for case in cases:
        _choice(case, tuple(CASES), path, "[simulate] cases entries")
    tissue = _choice(sim.get("tissue", "fit"), _TISSUES, path, "[simulate] tissue")
    dt_s = _number(sim["dt_s"], path, "[simulate] dt_s") if "dt_s" in sim else None
    if model != "ode" and tissue == "fit":
        raise _err(path, f"[fit] model = {quote(model)} cannot feed the simulation, which needs "
                         "rate-form (ode) tissue parameters: use model = 'ode' or "
                         "[simulate] tissue = 'table1'")

    sweep, said = _take_renamed(doc.get("sweep", {}),
                                {"l_index": "[N*s] list or {start, stop, num}",
                                 "velocity": "[m/s] list or range",
                                 "tissue_scale": "[-] list or range",
                                 "gains": "table of gain -> list or range",
                                 "tissue": "table of tissue parameter -> list or range",
                                 "monte_carlo": "{samples, seed}", "chunk": "points per task"},
                                path, "sweep", notes)
    l_axis = _sweep_axis(sweep["l_index"], path, f"[sweep] {said['l_index']}") \
        if "l_index" in sweep else ()
    v_axis = _sweep_axis(sweep["velocity"], path, f"[sweep] {said['velocity']}") \
        if "velocity" in sweep else ()
    scale_axis = _sweep_axis(sweep["tissue_scale"], path, "[sweep] tissue_scale") \
        if "tissue_scale" in sweep else ()
    for option, axis, key in (("l_index", l_axis, said.get("l_index")),
                              ("velocity", v_axis, said.get("velocity")),
                              ("tissue_scale", scale_axis, "tissue_scale")):
        for v in axis:
            _in_range(option, v, path, f"[sweep] {key}")
    gains = {}
    if "gains" in sweep:
        gain_names = {"Kp": "list or range", "Kd": "list or range", "K1": "list or range",
                      "K2": "list or range", "gc": "list or range"}
        for gname, axis in _take(sweep["gains"], gain_names, path, "sweep.gains").items():
            gains[gname] = _sweep_axis(axis, path, f"[sweep.gains] {gname}")
    tissue_axes = {}
    if "tissue" in sweep:

        allowed = {n: f"list or range [{PARAM_UNITS[n]}]" for n in PARAM_NAMES}
        for pname, axis in _take(sweep["tissue"], allowed, path, "sweep.tissue").items():
            tissue_axes[pname] = _sweep_axis(axis, path, f"[sweep.tissue] {pname}")
    mc = _take(sweep.get("monte_carlo", {}), {"samples": "integer > 0", "seed": "integer"},
               path, "sweep.monte_carlo")
    mc_samples = _integer(mc["samples"], path, "[sweep.monte_carlo] samples") \
        if "samples" in mc else 0
    mc_seed = _integer(mc.get("seed", 0), path, "[sweep.monte_carlo] seed",
                      positive=False)
    chunk = _integer(sweep.get("chunk", 50), path, "[sweep] chunk")

    if dt_s is not None or gains:
        _check_step(dt_s, gains, path)
    n_points = math.prod(len(axis) for axis in (l_axis, v_axis, scale_axis, *gains.values(),
                                                *tissue_axes.values()) if axis)
    n_points *= max(mc_samples, 1)
    if n_points > MAX_SWEEP_POINTS:
        raise _err(path, f"[sweep] asks for {n_points:,} points per subject "
                         f"(at most {MAX_SWEEP_POINTS:,})")

    rep = _take(doc.get("report", {}), {"output": "path to a .pdf", "enabled": "true|false"},
                path, "report")
    output = rep.get("output")
    report_output = None
    if output is not None:
        if not isinstance(output, str):
            raise _err(path, f"[report] output must be a path ending in .pdf, got {quote(output)}")
        report_output = _report_file(_inside_project(root, output, "[report] output", path),
                                     output, "[report] output", path)
    enabled = rep.get("enabled", True)
    if not isinstance(enabled, bool):
        raise _err(path, f"[report] enabled must be true or false, got {quote(enabled)}")

    map_spec, map_chunk = _map_table(doc.get("map"), path, criteria, scenario, tissue_scale, dt_s)

    return PipelineSpec(
        map=map_spec, map_chunk=map_chunk,
        path=path.resolve(), root=root, name=name, raw=(root / raw).resolve(),
        subjects=subjects, fit_model=model, fit_bootstrap=bootstrap, fit_seed=seed,
        criteria=criteria, scenario=scenario, cases=tuple(cases), tissue=tissue, dt_s=dt_s,
        sweep_l_index=l_axis, sweep_v_c=v_axis, sweep_gains=gains, sweep_tissue=tissue_axes,
        tissue_scale=tissue_scale, sweep_tissue_scale=scale_axis,
        monte_carlo_samples=mc_samples, monte_carlo_seed=mc_seed, sweep_chunk=chunk,
        report_output=report_output, report_enabled=enabled, deprecations=tuple(notes),
    )
