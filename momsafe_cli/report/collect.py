"""Read a run directory into a plain :class:`ReportData` object, checking what is there.

A run directory (``momsafe_cli.layout``) holds the outputs of the stages::

    store.h5                      ingest      (trials: measured force vs compression)
    fits/<subject>/fit.json       fit         (one per subject)
    criteria.json                 criteria    (E_index, v_c, L_index and their source)
    sims/<subject>/<case>.h5      simulate    (one closed-loop run per subject and case)
    pipeline.json                 optional: the pipeline's name and options
    sweep/summary.csv             optional: a parameter sweep (one row per run)

Anything missing raises :class:`~momsafe_cli.errors.StageMissingError` naming the stage to
run; a file from an older or foreign format raises :class:`~momsafe_cli.errors.InputError`
saying which stage to re-run.  The ``adjust`` case (the controller under test) is required for
every fitted subject; the baselines (``none``, ``no-compensator``, ``safe-stop``) are optional
and shown as "not run" when absent.
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from momsafe_cli import layout
from momsafe_cli.errors import InputError, MomsafeError, StageMissingError, quote
from momsafe_cli.layout import (
    CRITERIA_NAME,
    FIT_NAME,
    FITS_DIR,
    SIMS_DIR,
    STORE_NAME,
    criteria_path,
    fit_path,
    sim_path,
    store_path,
)
from momsafe_cli.sim.config import (
    CASES,
    DEFAULT_BODY_REGION,
    DEFAULT_DT,
    DEFAULT_OBSERVER,
    SimConfig,
)
from momsafe_cli.sim.scenario import get_scenario

#: The case every subject must have: the controller under test.
REQUIRED_CASE = "adjust"
#: Keys a criteria.json must hold.
CRITERIA_KEYS = ("E_index_J", "v_c_m_s", "L_index_Ns", "source")
PIPELINE_NAME = layout.PIPELINE_RECORD


@dataclass
class CaseRun:
    """One simulated case of one subject: the run file's content."""

    case: str
    summary: dict
    diagnostics: dict
    config: dict
    success: bool
    message: str
    t: object            # numpy array [s]
    signals: dict        # name -> numpy array (:data:`REPORT_SIGNALS`)
    units: dict
    path: Path = field(metadata={"page_key": False})   # where, not what: pages do not show it


@dataclass
class ReportData:
    """Everything the report shows, read from one run directory.

    Attributes
    ----------
    run_dir : Path
    subjects : list of str
        Fitted subjects, sorted.
    fits : dict
        subject -> fit.json document.
    trials : dict
        subject -> list of :class:`momsafe_cli.rawdata.Trial` (t [s], delta [mm], force [N]).
    store : dict
        ``fingerprint`` (source hashes), ``source``, ``format_version``.
    criteria : dict
        The criteria.json record (``inputs`` included when the runner recorded them).
    runs : dict
        subject -> case -> :class:`CaseRun` (cases in ``sim.config.CASES`` order).
    pipeline : dict or None
        pipeline.json, if present.
    failures : list of dict
        Pipeline items that failed or were skipped (failures.json of ``momsafe run``): their
        subjects are missing from the report and the verdict says so.
    sweep : pandas.DataFrame or None
        sweep/summary.csv, if present.
    map : dict or None
        The robustness map (map/map.h5 and map.csv of a pipeline's ``[map]``), if present:
        ``{"spec": MapSpec.to_dict(), "rows": [one dict per cell and strategy]}``.
    """

    run_dir: Path
    subjects: list
    fits: dict
    trials: dict
    store: dict
    criteria: dict
    runs: dict
    pipeline: dict | None = None
    sweep: object = None
    map: dict | None = None
    failures: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    @property
    def cases(self) -> list:
        """Cases present for at least one subject, in ``sim.config.CASES`` order."""
        return [c for c in CASES if any(c in self.runs[s] for s in self.subjects)]

    def input_hash(self) -> str:
        """sha256 over the source files' sha256s recorded in the store (subject.toml and every
        trial CSV), i.e. a hash of the raw input data independent of where it lies."""
        return hashlib.sha256(self.store["fingerprint"].encode("utf-8")).hexdigest()


def _read_json(path: Path, stage_hint: str) -> dict:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}; re-run {stage_hint}", path=path) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"malformed JSON ({exc.msg}, line {exc.lineno}); re-run {stage_hint}",
                         path=path) from None
    if not isinstance(doc, dict):
        raise InputError(f"expected a JSON object; re-run {stage_hint}", path=path)
    return doc


def _read_store(run_dir: Path):
    import h5py

    from momsafe_cli.store import STORE_FORMAT, STORE_FORMAT_VERSION, read_store

    p = store_path(run_dir)
    if not p.is_file():
        raise StageMissingError(
            f"no {STORE_NAME}: the ingest stage has not run; run `momsafe ingest RAW -o "
            f"{p}` (or `momsafe run`)", path=run_dir)
    try:
        with h5py.File(p, "r") as h5:
            fmt = h5.attrs.get("format")
            version = h5.attrs.get("format_version")
            fingerprint = str(h5.attrs.get("fingerprint", ""))
            source = str(h5.attrs.get("source", ""))
    except OSError:
        raise InputError(f"not an HDF5 store; re-run `momsafe ingest RAW -o {p}`",
                         path=p) from None
    if fmt != STORE_FORMAT or version is None or int(version) != STORE_FORMAT_VERSION:
        shown = None if version is None else int(version)
        raise InputError(f"store from an older or unknown format (format {quote(fmt)}, version "
                         f"{shown}; this momsafe reads {STORE_FORMAT} version "
                         f"{STORE_FORMAT_VERSION}); re-run `momsafe ingest RAW -o {p}`", path=p)
    subjects = read_store(p)
    return ({s.subject_id: s for s in subjects},
            {"fingerprint": fingerprint, "source": source, "format_version": int(version)})


def _not_ingested_hint(run_dir: Path, sid: str, trees, fit: bool = False) -> str:
    """What to do with the outputs of a subject the store does not hold, either way (it left the
    study, or it belongs and must be ingested), naming folders and commands that do it.

    ``trees``: raw trees (or subject folders) it may have come from, the first that holds a
    folder declaring ``sid`` is named; ``fit``: the subject needs a fit too once ingested."""
    tree = next((t for t in map(_raw_tree, trees) if t is not None and _holds(t, sid)), None)
    store = store_path(run_dir)
    own = [str(p) for p in (run_dir / FITS_DIR / sid, run_dir / SIMS_DIR / sid) if p.exists()]
    then = f" then `momsafe fit {store} --out-dir {run_dir / FITS_DIR}`" if fit else ""
    where = "" if tree is not None else f" (RAW: a raw tree holding {sid}'s folder and theirs)"
    return (f"if {sid} is not part of this study, remove {' and '.join(own)}; if it is, ingest "
            f"it with the others: `momsafe ingest {tree or 'RAW'} -o {store}`{where}{then}")


def _raw_tree(path) -> Path | None:
    """The raw tree of a recorded source: a tree, a subject folder's tree, a trial file's."""
    from momsafe_cli.rawdata import is_subject_dir

    p = Path(path) if path else None
    while p is not None and p != p.parent and (p.is_file() or is_subject_dir(p)):
        p = p.parent
    return p if p is not None and p.is_dir() else None


def _holds(tree: Path, sid: str) -> bool:
    """True if a subject folder of ``tree`` declares ``sid``."""
    from momsafe_cli.rawdata import declared_subject_id, is_subject_dir

    try:
        return any(is_subject_dir(d) and declared_subject_id(d) == sid for d in tree.iterdir())
    except OSError:
        return False


def _misplaced_hint(run_dir: Path, folder: str, sid) -> str:
    """How to put the outputs lying in ``fits/<folder>/`` and ``sims/<folder>/`` where subject
    ``sid``'s belong: rename them, or remove them where ``sid`` has its own."""
    steps = []
    for root in (run_dir / FITS_DIR, run_dir / SIMS_DIR):
        here, there = root / folder, root / str(sid)
        if here.exists():
            steps.append(f"remove {here} ({there} is {sid}'s)" if there.exists()
                         else f"rename {here} to {there}")
    return "; ".join(steps)


def _read_fits(run_dir: Path, stored: dict, source: str = "", excluded=frozenset()) -> dict:
    from momsafe_cli.tissue.fit import FIT_FORMAT, FIT_FORMAT_VERSION, validate_fit_dict

    root = run_dir / FITS_DIR
    dirs = sorted(d for d in root.iterdir()
                  if d.is_dir() and d.name not in excluded) if root.is_dir() else []
    hint = f"`momsafe fit {store_path(run_dir)} --out-dir {root}`"
    if not dirs and excluded:
        raise StageMissingError(f"no subject could be fitted and simulated (failed: "
                                f"{', '.join(sorted(excluded))}; see failures.json)",
                                path=run_dir)
    if not dirs:
        raise StageMissingError(f"no fits ({FITS_DIR}/<subject>/{FIT_NAME}): the fit stage has "
                                f"not run; run {hint}", path=run_dir)
    fits = {}
    for d in dirs:
        p = d / FIT_NAME
        if not p.is_file():
            raise StageMissingError(f"no {FIT_NAME} for subject {d.name}; run {hint}", path=d)
        doc = _read_json(p, hint)
        if doc.get("format") != FIT_FORMAT or doc.get("format_version") != FIT_FORMAT_VERSION:
            raise InputError(f"fit from an older or unknown format (format "
                             f"{quote(doc.get('format'))}, version "
                             f"{quote(doc.get('format_version'))}; this "
                             f"momsafe reads {FIT_FORMAT} version {FIT_FORMAT_VERSION}); re-run "
                             f"{hint}", path=p)
        try:
            validate_fit_dict(doc, path=p)
        except InputError as exc:
            raise InputError(f"{exc.message}; re-run {hint}", path=p) from None
        sid = doc.get("subject")
        if sid != d.name:
            raise InputError(f"fit is for subject {quote(sid)} but lies in {d.name}/ (outputs are "
                             f"named by subject_id): {_misplaced_hint(run_dir, d.name, sid)}",
                             path=p)
        if sid not in stored:
            trials = [x.get("source") for x in doc.get("sources", []) if isinstance(x, dict)]
            raise StageMissingError(f"subject {sid} has a fit but is not in {STORE_NAME}: "
                                    f"{_not_ingested_hint(run_dir, sid, [source, *trials[:1]])}",
                                    path=p)
        fits[sid] = doc
    return fits


def _read_criteria(run_dir: Path) -> dict:
    p = criteria_path(run_dir)
    hint = (f"`momsafe criteria --body-region REGION --contact transient -o {p}` (or `momsafe "
            f"criteria --energy J -o {p}`)")
    if not p.is_file():
        raise StageMissingError(f"no {CRITERIA_NAME}: the criteria stage has not run; run "
                                f"{hint}", path=run_dir)
    doc = _read_json(p, hint)
    missing = [k for k in CRITERIA_KEYS if k not in doc]
    if missing:
        raise InputError(f"criteria record lacks {', '.join(missing)} (older format?); re-run "
                         f"{hint}", path=p)
    li = doc["L_index_Ns"]
    vals = li if isinstance(li, list) else [li]
    if not vals or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0
                           for v in vals):
        raise InputError(f"L_index_Ns must be a positive number [N*s], got {quote(li)}; re-run "
                         f"{hint}", path=p)
    return doc


def _failed_subjects(failures: list) -> set:
    """Subjects the pipeline could not fit or simulate under ``adjust`` (left out of the
    report, listed as failures); a failed optional case leaves its subject in."""
    out = set()
    for f in failures:
        parts = f.get("id", "").split("/")
        if (parts[0] == "fit" and len(parts) == 2) or parts[0] == "simulate" and \
                len(parts) == 3 and parts[2] == REQUIRED_CASE:
            out.add(parts[1])
    return out


#: The recorded signals the report draws or measures (a run file holds 14; reading only these
#: takes a third of the time).
REPORT_SIGNALS = ("L_ext", "L_hat", "F_ext", "F_hat", "x", "x_d")


def _read_run(p: Path, hint: str) -> dict:
    """Summary, diagnostics, configuration and :data:`REPORT_SIGNALS` of one run file (the
    layout of ``momsafe_cli.sim.result``; its ``load_run`` reads every signal), in one open."""
    import h5py

    from momsafe_cli.sim.result import RUN_FORMAT, SUMMARY_KEYS

    older = f"(this momsafe reads {RUN_FORMAT}: an older format?); re-run {hint}"
    try:
        with h5py.File(p, "r") as f:
            if f.attrs.get("format") != RUN_FORMAT:
                raise InputError(f"not a momsafe run file (format {quote(f.attrs.get('format'))}) "
                                 + older, path=p)
            group = f["signals"]
            lacking = [n for n in REPORT_SIGNALS if n not in group]
            summary = json.loads(f.attrs["summary"])
            missing = [k for k in SUMMARY_KEYS if k not in summary]
            if missing or lacking:
                raise InputError(f"run file lacks {', '.join(missing + lacking)} (older "
                                 f"format?); re-run {hint}", path=p)
            return {"summary": summary, "diagnostics": json.loads(f.attrs["diagnostics"]),
                    "config": json.loads(f.attrs["config"]), "success": bool(f.attrs["success"]),
                    "message": str(f.attrs["message"]), "t": f["t"][()],
                    "signals": {n: group[n][()] for n in REPORT_SIGNALS},
                    "units": {n: str(group[n].attrs.get("units", group[n].attrs.get("unit")))
                              for n in REPORT_SIGNALS}}
    except InputError:
        raise
    except OSError as exc:
        raise InputError(f"cannot read run file: {exc} {older}", path=p) from None
    except (KeyError, ValueError) as exc:   # a damaged file: missing group, attribute, JSON
        raise InputError(f"damaged run file ({type(exc).__name__}: {exc}) {older}",
                         path=p) from None


def criterion_flags(crit: dict) -> str:
    """The ``momsafe simulate`` options that reproduce the run's criterion (criteria.json)."""
    inputs = crit.get("inputs") or {}
    v = inputs.get("velocity_m_s", crit.get("v_c_m_s"))
    if "l_index_Ns" in inputs:
        return "--l-index " + ",".join(f"{x:g}" for x in inputs["l_index_Ns"])
    if "energy_J" in inputs:
        return f"--energy {inputs['energy_J']:g} --velocity {v:g}"
    if "body_region" in inputs:
        return (f"--body-region {inputs['body_region']} --contact "
                f"{inputs.get('contact', 'transient')} --velocity {v:g}")
    li = crit.get("L_index_Ns")
    li = li if isinstance(li, list) else [li, li]
    return "--l-index " + ",".join(f"{x:g}" for x in li)


def criteria_command(crit: dict, out: str) -> str:
    """The ``momsafe criteria`` command that wrote ``crit`` (an L_index given directly too:
    ``criteria --l-index`` records it with its v_c)."""
    flags = criterion_flags(crit)
    if flags.startswith("--l-index"):
        v = (crit.get("inputs") or {}).get("velocity_m_s", crit.get("v_c_m_s"))
        flags += "" if v is None else f" --velocity {v:g}"
    return f"momsafe criteria {flags} -o {out}"


@functools.cache
def _default_config(scenario: str) -> dict:
    """``momsafe simulate``'s configuration of ``scenario`` when no option is given (read only)."""
    return SimConfig(scenario=get_scenario(scenario)).to_dict()


def _rule_step(sim: dict) -> float | None:
    """The step ``momsafe simulate`` chooses without ``--dt`` for configuration ``sim``
    (docs/model.md §5.2); None where the configuration cannot be read back."""
    try:
        return SimConfig.from_dict({**sim, "dt_s": DEFAULT_DT, "auto_step": True}).dt
    except (KeyError, TypeError, ValueError, MomsafeError):
        return None


def simulate_flags(sim: dict | None, crit: dict) -> str:
    """The ``momsafe simulate`` options, besides the tissue, strategy and output, that repeat a
    run of configuration ``sim`` (a run file's ``config``; None: only the criterion's).

    The criterion's options (:func:`criterion_flags`) when the approach speed is its v_c, else
    the exact L_index with the body region and the approach speed; then every setting that
    differs from ``momsafe simulate``'s default: scenario, duration, step, record spacing,
    tissue scale, observer and the non-idealities (docs/model.md §5.5).
    """
    flags = criterion_flags(crit)
    if not sim:
        return flags
    sc = sim.get("scenario") or {}
    name = sc.get("name") or "paper-clamp"
    inputs = crit.get("inputs") or {}
    v_c = inputs.get("velocity_m_s", crit.get("v_c_m_s"))
    approach = sc.get("approach_speed_m_s")
    default = _default_config(name)
    ds = default["scenario"]
    out = []
    if name != "paper-clamp":
        out.append(f"--scenario {name}")
    if approach is not None and (v_c is None or abs(approach - v_c) > 1e-12
                                 or flags.startswith("--l-index")):
        li = crit.get("L_index_Ns") or sim.get("L_index_Ns")   # what the report judges by
        li = li if isinstance(li, list) else [li, li]
        out.append("--l-index " + ",".join(f"{x:g}" for x in li))
        if sim.get("body_region"):
            out.append(f"--body-region {sim['body_region']}")
        if abs(approach - ds["approach_speed_m_s"]) > 1e-12:
            out.append(f"--velocity {approach:g}")
    else:
        out.append(flags)
        region = sim.get("body_region")
        if region and region != inputs.get("body_region", DEFAULT_BODY_REGION):
            out.append(f"--body-region {region}")     # the environment's, not the criterion's
    if sc.get("duration_s") not in (None, ds["duration_s"]):
        out.append(f"--duration {sc['duration_s']:g}")
    # the step: said when the user chose it, else when the rule without --dt gives another
    # (docs/model.md §5.2; a configuration too partial to rebuild: against the default's)
    rule = _rule_step(sim) if sim.get("auto_step") else None
    if sim.get("dt_s") is not None and (
            sim.get("auto_step") is False
            or sim["dt_s"] != (default["dt_s"] if rule is None else rule)):
        out.append(f"--dt {sim['dt_s']:g}")
    for key, flag in (("record_dt_s", "--record-dt"), ("tissue_scale", "--tissue-scale")):
        if sim.get(key) not in (None, default[key]):
            out.append(f"{flag} {sim[key]:g}")
    if sim.get("observer") not in (None, DEFAULT_OBSERVER[sim.get("strategy") or "adjust"]):
        out.append(f"--observer {sim['observer']}")
    ni, dni = sim.get("nonideal") or {}, default["nonideal"]
    for key, flag in (("encoder_resolution_rad", "--encoder-resolution"),
                      ("encoder_noise_rad", "--encoder-noise"),
                      ("torque_noise_Nm", "--torque-noise"), ("model_error", "--model-error"),
                      ("delay_steps", "--delay"), ("seed", "--seed")):
        if ni.get(key) not in (None, dni[key]):
            out.append(f"{flag} {ni[key]:g}")
    fr = ni.get("friction") or {}
    if fr and fr != dni["friction"]:
        out.append(f"--friction {fr['coulomb_Nm']:g},{fr['viscous_Nms_rad']:g}")
    return " ".join(out)


def _expected_l_index(crit: dict) -> list[float]:
    li = crit["L_index_Ns"]  # present: _read_criteria checks it
    return [float(x) for x in (li if isinstance(li, list) else [li, li])]


def _read_runs(run_dir: Path, subjects, crit: dict) -> dict:
    runs: dict = {}
    expected = _expected_l_index(crit)
    for sid in subjects:
        runs[sid] = {}
        fitp = fit_path(run_dir, sid)
        for case, (strategy, comp) in CASES.items():
            p = sim_path(run_dir, sid, case)
            flags = f"--strategy {strategy}" + ("" if comp else " --no-compensator")

            def rerun(config=None, fitp=fitp, flags=flags, p=p):
                """The repair: this case under the study's criterion, with the run's own
                settings when its file could be read (built only for an error)."""
                return (f"`momsafe simulate --tissue {fitp} {flags} "
                        f"{simulate_flags(config, crit)} -o {p}`")

            hint = rerun()
            if not p.is_file():
                if case == REQUIRED_CASE:
                    what = ("the simulate stage has not run" if not (run_dir / SIMS_DIR).is_dir()
                            else f"no run of the {case} case for subject {sid}")
                    raise StageMissingError(f"{what}; run {hint} (or `momsafe run`)",
                                            path=run_dir)
                continue
            res = _read_run(p, hint)
            s = res["summary"]
            if s.get("strategy") != strategy or bool(s.get("compensator")) != comp:
                raise InputError(f"run file is strategy {quote(s.get('strategy'))}, compensator "
                                 f"{quote(s.get('compensator'))}, not the {case} case; re-run "
                                 f"{rerun(res.get('config'))}", path=p)
            used = [float(x) for x in s.get("L_index_Ns", expected)]
            if any(abs(a - b) > 1e-9 * max(abs(b), 1.0) for a, b in zip(used, expected)):
                raise InputError(
                    f"simulated with L_index {used[0]:g} N*s but criteria.json says "
                    f"{expected[0]:g} N*s ({crit.get('source', '')}): the report would judge "
                    f"runs of different criteria; re-run {rerun(res.get('config'))}", path=p)
            runs[sid][case] = CaseRun(case=case, path=p, **res)
    return runs


def collect(run_dir) -> ReportData:
    """Read and check a run directory.

    Parameters
    ----------
    run_dir : path-like
        The outputs of ingest, fit, criteria and simulate (``momsafe_cli.layout``).

    Returns
    -------
    ReportData

    Raises
    ------
    StageMissingError
        A stage's output is missing (the message names the command to run).
    InputError
        Not a directory, or a file from an older/foreign format (names the stage to re-run).
    """
    run_dir = Path(run_dir)
    if not run_dir.exists():
        raise InputError("no such run directory", path=run_dir)
    if not run_dir.is_dir():
        raise InputError("not a directory (give the run directory, e.g. out/upper_arm_validation)",
                         path=run_dir)
    if not any(run_dir.iterdir()):
        raise StageMissingError("empty run directory: no stage has run; run `momsafe run` or "
                                f"`momsafe ingest RAW -o {store_path(run_dir)}` first",
                                path=run_dir)
    failures = []
    fp = run_dir / layout.FAILURES_RECORD
    if fp.is_file():
        failures = list(_read_json(fp, "the pipeline (`momsafe run`)").get("items", []))
    excluded = _failed_subjects(failures)
    stored, store = _read_store(run_dir)
    fits = _read_fits(run_dir, stored, store["source"], excluded)
    crit = _read_criteria(run_dir)
    subjects = sorted(fits)
    sims_root = run_dir / SIMS_DIR
    if sims_root.is_dir():
        # Folders holding run files (a folder of other files holds no simulation).
        extra = sorted(d.name for d in sims_root.iterdir()
                       if d.is_dir() and d.name not in fits and d.name not in excluded
                       and any((d / f"{case}.h5").is_file() for case in CASES))
        for sid in extra:
            if sid not in stored:
                raise StageMissingError(
                    f"simulations of {sid} but no fit, and {sid} is not in {STORE_NAME}: "
                    f"{_not_ingested_hint(run_dir, sid, [store['source']], fit=True)}",
                    path=sims_root / sid)
        if extra:
            raise StageMissingError(f"simulations of {', '.join(extra)} but no fit; run "
                                    f"`momsafe fit {store_path(run_dir)} --out-dir "
                                    f"{run_dir / FITS_DIR}`", path=sims_root)
    runs = _read_runs(run_dir, subjects, crit)
    pipeline = None
    pp = run_dir / PIPELINE_NAME
    if pp.is_file():
        pipeline = _read_json(pp, "the pipeline (`momsafe run`)")
    sweep = None
    sp = layout.sweep_summary_path(run_dir)
    if sp.is_file():
        import pandas as pd

        try:
            sweep = pd.read_csv(sp)
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read the sweep summary: {exc}; re-run the sweep stage",
                             path=sp) from None
    return ReportData(run_dir=run_dir, subjects=subjects, fits=fits,
                      trials={s: stored[s].trials for s in subjects}, store=store,
                      criteria=crit, runs=runs, pipeline=pipeline, sweep=sweep,
                      map=_read_map(run_dir), failures=failures)


def map_paths(run_dir) -> tuple[Path, Path]:
    """map/map.h5 and map/map.csv of a run directory (present if its ``[map]`` ran)."""
    folder = Path(run_dir) / layout.MAP_DIR
    return folder / "map.h5", folder / "map.csv"


def _read_map(run_dir: Path) -> dict | None:
    """The robustness map of the run, if its ``[map]`` ran (:func:`map_paths`)."""
    h5, csv = map_paths(run_dir)
    if not h5.is_file():
        return None
    import pandas as pd

    from momsafe_cli.maps.output import read_h5

    spec, _data = read_h5(h5)
    try:
        frame = pd.read_csv(csv, keep_default_na=False, na_values=[""])
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the map: {exc}; re-run the map stage", path=csv) from None
    rows = frame.astype(object).where(frame.notna(), None).to_dict("records")
    return {"spec": spec.to_dict(), "rows": rows}
