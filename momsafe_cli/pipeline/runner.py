"""Run a pipeline: ingest -> fit -> criteria -> simulate (+ sweep) -> report, cached and resumable.

The run is planned first: every stage item (``fit/S01``, ``simulate/S01/adjust``, ...) gets its
inputs' hashes, its options and so its cache key, before anything runs — downstream items take
upstream keys as inputs, so ``--dry-run`` can say exactly what would run and why.  Then the stages
run in order; the independent items of a stage go to the executor (process pool or Dask).

Failure isolation: an item that fails (a bad subject, a diverging sweep point) is reported and its
downstream items are skipped; the others go on.  Stale outputs of a failed or skipped item are
removed so the report never shows results from an older input.  Outputs are written atomically
and an item's stamp only after its outputs, so a run killed at any moment resumes cleanly.
"""

from __future__ import annotations

import contextlib
import fnmatch
import functools
import json
import logging
import math
import signal
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from momsafe_cli import layout
from momsafe_cli.atomic import guard_not_raw, sha256_file, write_text_atomic
from momsafe_cli.errors import ConfigError, InputError
from momsafe_cli.pipeline.cache import Cache, Decision, canonical_hash, code_fingerprint
from momsafe_cli.pipeline.executor import Executor
from momsafe_cli.pipeline.spec import PipelineSpec

log = logging.getLogger(__name__)

STAGES = ("ingest", "fit", "criteria", "simulate", "sweep", "sweep-summary", "report")


@dataclass
class Item:
    """One unit of cached work."""

    stage: str
    name: str
    inputs: dict
    options: dict
    outputs: list
    task: Callable | None = None
    args: tuple = ()
    deps: list = field(default_factory=list)  # upstream items whose keys are inputs
    after: list = field(default_factory=list)  # upstream items needed first (order only)
    local: bool = False  # run in the main process (cheap, or writes a shared file)
    decision: Decision | None = None
    status: str = "pending"  # would run | up to date | ran | reused | failed | skipped
    message: str = ""
    value: object = None

    @property
    def id(self) -> str:
        return f"{self.stage}/{self.name}"


@dataclass
class RunReport:
    """What a run did, item by item."""

    out_dir: Path
    items: list
    report_path: Path | None = None
    stage_seconds: dict = field(default_factory=dict)

    def counts(self) -> dict:
        out: dict = {}
        for it in self.items:
            out.setdefault(it.stage, {}).setdefault(it.status, 0)
            out[it.stage][it.status] += 1
        return out

    @property
    def failures(self) -> list:
        return [it for it in self.items if it.status in ("failed", "skipped")]

    def to_dict(self) -> dict:
        return {"out_dir": str(self.out_dir),
                "report": str(self.report_path) if self.report_path else None,
                "counts": self.counts(),
                "stage_seconds": self.stage_seconds,
                "items": [{"id": it.id, "status": it.status,
                           "reason": it.decision.reason if it.decision else "",
                           "message": it.message} for it in self.items]}


# ----------------------------------------------------------------------------- tasks
# Top-level functions (picklable) run by the executor in worker processes.

def _store_subject(store: str, folder: str):
    """The subject ingested from raw folder ``folder`` (outputs are named by folder)."""
    import h5py

    from momsafe_cli.store import read_store

    with h5py.File(store, "r") as h5:
        ids = [name for name, g in h5["subjects"].items()
               if Path(str(g.attrs["source"])).name == folder]
    if not ids:
        raise InputError(f"subject folder {folder} is not in the store", path=store)
    return read_store(store, ids[:1])[0]


def task_fit(store: str, folder: str, out: str, model: str, bootstrap: int, seed: int):
    """Fit one subject from the store and write its fit.json atomically."""
    from momsafe_cli.tissue.fit import fit_subject

    res = fit_subject(_store_subject(store, folder), model, n_bootstrap=bootstrap, seed=seed)
    doc = res.to_dict()
    write_text_atomic(out, res.to_json())
    return {"rmse_N": doc["rmse_N"], "warnings": len(doc["warnings"])}


def _tissue(fit_file: str | None):
    from momsafe_cli.tissue.model import TABLE_I

    if fit_file is None:
        return TABLE_I, "table1", None
    from momsafe_cli.tissue.fit import load_fit_json

    params, doc = load_fit_json(fit_file, require_model="ode")
    return params, f"fit:{doc.get('subject', '?')}", doc


def _l_index_for(criteria: dict, v_c: float) -> tuple:
    """L_index per axis [N*s] at contact velocity ``v_c`` [m/s] from the criteria record."""
    if criteria.get("E_index_J") is not None:
        from momsafe_cli.criteria import momentum_index

        value = momentum_index(criteria["E_index_J"], v_c)  # 2 E_index / v_c (MODEL.md §2)
        return (value, value)
    li = criteria["L_index_Ns"]
    return tuple(li) if isinstance(li, (list, tuple)) else (li, li)


def _sim_config(fit_file, criteria: dict, case: str, dt, point: dict | None = None):
    """The SimConfig of one case (and optional sweep point)."""
    import dataclasses

    from momsafe_cli.sim import SimConfig, get_scenario
    from momsafe_cli.sim.closed_loop import case_config
    from momsafe_cli.tissue.model import PARAM_NAMES, TissueParams

    point = point or {}
    tissue, source, doc = _tissue(fit_file)
    v_c = point.get("v_c_m_s", criteria["v_c_m_s"])
    l_index = _l_index_for(criteria, v_c)
    if "l_index_Ns" in point:
        l_index = (point["l_index_Ns"], point["l_index_Ns"])
    if "mc" in point:
        if doc is None:
            raise ConfigError("a Monte Carlo sweep needs fitted tissue ([simulate] tissue = 'fit')")
        tissue = draw_tissue(doc, point["mc_seed"])
        source += f":mc{point['mc']}"
    values = {n: point[n] for n in PARAM_NAMES if n in point}
    if values:
        tissue = TissueParams(**{**tissue.to_dict(), **values})
    gains = {k.lower(): v for k, v in point.items() if k in ("Kp", "Kd", "K1", "K2", "gc")}
    from momsafe_cli.control.controller import PAPER_GAINS

    g = dataclasses.replace(PAPER_GAINS, **{k: (v if k == "gc" else (v, v))
                                            for k, v in gains.items()})
    kw = {} if dt is None else {"dt": dt}
    base = SimConfig(scenario=get_scenario("paper-clamp", approach_speed=float(v_c)),
                     tissue=tissue, tissue_source=source,
                     l_index=tuple(float(x) for x in l_index), gains=g, criteria=criteria, **kw)
    return case_config(case, base)


def draw_tissue(fit_doc: dict, seed: int):
    """Draw tissue parameters from a fit's uncertainty: a log-normal around the fitted values.

    In log space each parameter has σ_i = (ln hi − ln lo) / (2 · 1.96) from its 95 % CI and the
    draws are correlated with the fit's log-parameter correlation matrix (``fit.json``
    ``correlation``; γ2 and c2 are typically strongly correlated, so independent draws would
    exaggerate the spread of the force curve).  Without a usable correlation matrix the draws
    are independent; a parameter without a usable CI keeps its fitted value.
    """
    import numpy as np

    from momsafe_cli.tissue.model import PARAM_NAMES, TissueParams

    value = np.array([float(fit_doc["params"][n]["value"]) for n in PARAM_NAMES])
    sigma = np.zeros(len(PARAM_NAMES))
    for i, name in enumerate(PARAM_NAMES):
        lo, hi = fit_doc["params"][name].get("ci95") or (None, None)
        if lo and hi and 0 < lo < hi:
            sigma[i] = (math.log(hi) - math.log(lo)) / (2 * 1.96)
    z = np.random.default_rng(seed).standard_normal(len(PARAM_NAMES))
    corr = np.asarray(fit_doc.get("correlation") or np.eye(len(PARAM_NAMES)), dtype=float)
    try:
        z = np.linalg.cholesky(corr) @ z
    except np.linalg.LinAlgError:
        pass  # not positive definite (e.g. a degenerate fit): independent draws
    return TissueParams.from_array(value * np.exp(sigma * z))


def task_simulate(fit_file, criteria: dict, case: str, dt, out_h5: str, out_json: str):
    """One closed-loop case: the run file and its JSON summary, both atomically."""
    from momsafe_cli.sim import simulate

    config = _sim_config(fit_file, criteria, case, dt)
    res = simulate(config, check_step=True)
    res.save_h5(out_h5)
    write_text_atomic(out_json, json.dumps(res.record(), indent=1, sort_keys=True))
    return {k: res.summary[k] for k in ("peak_force_N", "final_force_N")}


def task_sweep_chunk(fit_file, criteria: dict, case: str, dt, points: list, out_json: str):
    """A chunk of sweep points: summaries only (no time series), one JSON file."""
    from momsafe_cli.sim.closed_loop import simulate_batch
    from momsafe_cli.sim.result import json_ready

    configs = [_sim_config(fit_file, criteria, case, dt, p) for p in points]
    rows = simulate_batch(configs, workers=1)
    out = []
    for p, r in zip(points, rows):
        row = {k: v for k, v in p.items() if k != "mc_seed"}
        row.update({k: v for k, v in r.items() if k != "diagnostics"})
        row["false_alarm_fraction"] = r["diagnostics"].get("free_motion_false_alarm_fraction")
        out.append(row)
    write_text_atomic(out_json, json.dumps(json_ready(out), sort_keys=True))
    return {"points": len(out), "failed": sum(1 for r in out if not r.get("success", True))}


def _merge_sweep(chunks: list, out_csv: str):
    import pandas as pd

    rows = []
    for subject, path in chunks:
        for r in json.loads(Path(path).read_text()):
            li = r.pop("L_index_Ns", None)
            fp = r.pop("final_position_mm", None) or [None, None]
            rows.append({"subject": subject, **r, "L_index_x_Ns": li[0] if li else None,
                         "final_x_mm": fp[0], "final_y_mm": fp[1]})
    frame = pd.DataFrame(rows)
    from momsafe_cli.atomic import atomic_path

    with atomic_path(out_csv) as tmp:
        frame.to_csv(tmp, index=False, float_format="%.6g")
    return {"rows": len(frame)}


def _ingest(subject_dirs: list, store: str):
    """Validate the selected subjects and write the store; per-folder failures returned."""
    from momsafe_cli.rawdata import read_subject_dirs
    from momsafe_cli.store import write_store

    subjects, failed = read_subject_dirs(subject_dirs)
    if subjects:
        write_store(subjects, store, source=str(Path(subject_dirs[0]).parent))
    return {"failures": {Path(folder).name: str(exc) for folder, exc in failed}}


def _criteria(crit: dict, out: str):
    from momsafe_cli.criteria import criteria as compute

    v = crit["velocity_m_s"]
    if "l_index_Ns" in crit:
        record = {"E_index_J": None, "v_c_m_s": v, "L_index_Ns": list(crit["l_index_Ns"]),
                  "source": "L_index given directly"}
    elif "energy_J" in crit:
        record = compute(energy=crit["energy_J"], velocity=v)
    else:
        record = compute(region=crit["body_region"], contact=crit["contact"], velocity=v)
    record["inputs"] = dict(crit)
    write_text_atomic(out, json.dumps(record, indent=1, sort_keys=True))
    return record


def _report(run_dir: str, output: str, title: str):
    from momsafe_cli.report import build_report

    summary = build_report(run_dir, output, title=title)
    return summary.get("verdict", {}) if isinstance(summary, dict) else {}


# ----------------------------------------------------------------------------- planning

def select_subjects(spec: PipelineSpec) -> list[Path]:
    """Subject folders under the raw root whose names match the spec's glob."""
    from momsafe_cli.rawdata import subject_dirs

    dirs = [d for d in subject_dirs(spec.raw) if fnmatch.fnmatch(d.name, spec.subjects)]
    if not dirs:
        raise ConfigError(f"no subject folder under {spec.raw} matches {spec.subjects!r}",
                          path=spec.path)
    return dirs


def subject_hashes(folder: Path) -> dict:
    """sha256 of every file the ingest reads in a subject folder (subject.toml, *.csv)."""
    files = sorted(p for p in folder.iterdir()
                   if p.is_file() and (p.name == "subject.toml" or p.suffix.lower() == ".csv"))
    return {f"{folder.name}/{p.name}": sha256_file(p) for p in files}


def _mc_seed(base: int, subject: str, index: int) -> int:
    # Stable across processes and machines (no Python hash randomisation).
    return (base * 1_000_003 + zlib.crc32(subject.encode()) * 7919 + index) % (2**63)


#: The package source each stage runs (its fingerprint is one of the stage's inputs).
STAGE_CODE = {
    "ingest": ("rawdata.py", "store.py"),
    "fit": ("tissue", "rawdata.py", "store.py"),
    "criteria": ("criteria.py",),
    "simulate": ("sim", "control", "robot", "tissue/model.py", "criteria.py"),
    "sweep": ("sim", "control", "robot", "tissue/model.py", "pipeline/runner.py"),
    "sweep-summary": ("pipeline/runner.py",),
    "report": ("report",),
}


def plan(spec: PipelineSpec, out_dir) -> list[Item]:
    """Every stage item of the run, with inputs, options and outputs (nothing is run)."""
    items = _plan(spec, Path(out_dir))
    code = {stage: code_fingerprint(*parts) for stage, parts in STAGE_CODE.items()}
    for it in items:
        it.inputs[f"code:{it.stage}"] = code[it.stage]
    return items


def _plan(spec: PipelineSpec, out: Path) -> list[Item]:
    dirs = select_subjects(spec)
    hashes = {d.name: subject_hashes(d) for d in dirs}
    store = layout.store_path(out)
    items: list[Item] = []

    ingest = Item("ingest", "store", {k: v for h in hashes.values() for k, v in h.items()}, {},
                  [store], _ingest, ([str(d) for d in dirs], str(store)), local=True)
    items.append(ingest)

    fit_opts = {"model": spec.fit_model, "bootstrap": spec.fit_bootstrap, "seed": spec.fit_seed}
    fits = {}
    for d in dirs:
        # Outputs are named by subject folder (known before ingest runs).
        path = layout.fit_path(out, d.name)
        it = Item("fit", d.name, dict(hashes[d.name]), fit_opts, [path], task_fit,
                  (str(store), d.name, str(path), spec.fit_model, spec.fit_bootstrap,
                   spec.fit_seed), after=[ingest.id])
        fits[d.name] = it
        items.append(it)

    crit = Item("criteria", "L_index", {}, dict(spec.criteria), [layout.criteria_path(out)],
                _criteria, (dict(spec.criteria), str(layout.criteria_path(out))), local=True)
    items.append(crit)

    sims = []
    for d in dirs:
        deps = [crit.id] + ([fits[d.name].id] if spec.tissue == "fit" else [])
        for case in spec.cases:
            h5, js = layout.sim_path(out, d.name, case), layout.sim_path(out, d.name, case,
                                                                         ".json")
            it = Item("simulate", f"{d.name}/{case}", {}, {
                "scenario": spec.scenario, "case": case, "tissue": spec.tissue,
                "dt_s": spec.dt_s, "step_halving": True}, [h5, js], task_simulate, (None, None, case, spec.dt_s,
                                                             str(h5), str(js)), deps=deps)
            sims.append(it)
            items.append(it)

    chunks = []
    points = spec.sweep_points()
    if points:
        for d in dirs:
            deps = [crit.id] + ([fits[d.name].id] if spec.tissue == "fit" else [])
            for start in range(0, len(points), spec.sweep_chunk):
                part = [dict(p) for p in points[start:start + spec.sweep_chunk]]
                for p in part:
                    if "mc" in p:
                        p["mc_seed"] = _mc_seed(spec.monte_carlo_seed, d.name, p["mc"])
                path = out / layout.SWEEP_DIR / d.name / f"chunk_{start // spec.sweep_chunk:04d}.json"
                it = Item("sweep", f"{d.name}/{start // spec.sweep_chunk:04d}", {},
                          {"case": "adjust", "dt_s": spec.dt_s, "points": canonical_hash(part)},
                          [path], task_sweep_chunk, (None, None, "adjust", spec.dt_s, part,
                                                     str(path)), deps=deps)
                chunks.append((d.name, it))
                items.append(it)
        merged = layout.sweep_summary_path(out)
        items.append(Item("sweep-summary", "csv", {}, {}, [merged], _merge_sweep,
                          ([(s, str(it.outputs[0])) for s, it in chunks], str(merged)),
                          deps=[it.id for _, it in chunks], local=True))

    if spec.report_output is not None:
        pdf = spec.report_output
        items.append(Item("report", spec.name, {}, {"output": str(pdf), "name": spec.name},
                          [pdf, *layout.report_summary_paths(pdf)],
                          _report, (str(out), str(pdf), spec.name),
                          deps=[it.id for it in items if it.stage in ("fit", "criteria",
                                                                      "simulate")]
                          + [it.id for it in items if it.stage == "sweep-summary"], local=True))
    return items


def _decide(items: list[Item], cache: Cache, force: bool) -> None:
    """Fill each item's decision; downstream inputs are the upstream keys (known in advance)."""
    keys = {}
    for it in items:
        for dep in it.deps:
            it.inputs[dep] = keys[dep]
        it.decision = cache.decide(it.stage, it.name.replace("/", "__"), it.inputs, it.options,
                                   it.outputs, force=force)
        keys[it.id] = it.decision.key
        it.status = "would run" if it.decision.run else "up to date"


def _remove_stale(it: Item, cache: Cache) -> None:
    """Remove a failed or skipped item's old outputs (and folders left empty) and its stamp."""
    for out in it.outputs:
        path = Path(out)
        try:
            path.unlink(missing_ok=True)
            parent = path.parent
            while parent != cache.out_dir and cache.out_dir in parent.parents:
                parent.rmdir()  # only if empty: OSError otherwise
                parent = parent.parent
        except OSError:
            pass  # not removable (not empty, not a file): nothing stale of ours to remove
    cache.forget(it.stage, it.name.replace("/", "__"))


def _clean_temp_files(out: Path) -> int:
    """Remove temporary files a killed run left behind (``.<name>.<random>.tmp``)."""
    n = 0
    if out.is_dir():
        for p in out.rglob(".*.tmp"):
            p.unlink(missing_ok=True)
            n += 1
    return n


def status(spec: PipelineSpec, out_dir, force: bool = False) -> RunReport:
    """What a run would do, and why (``--dry-run`` / ``momsafe status``); writes nothing."""
    out = Path(out_dir)
    items = plan(spec, out)
    _decide(items, Cache(out), force)
    return RunReport(out, items, spec.report_output)


def run(spec: PipelineSpec, out_dir, executor, force: bool = False,
        progress: Callable | None = None) -> RunReport:
    """Run the pipeline; returns the report (failures are in it, not raised).

    Parameters
    ----------
    spec : PipelineSpec
        The validated pipeline.
    out_dir : path-like
        Output directory (never under data/raw).
    executor : momsafe_cli.pipeline.executor.Executor
        An entered executor.
    force : bool
        Recompute everything.
    progress : callable, optional
        ``progress(stage, total)`` returns a context manager with an ``update(n)`` method.
    """
    out = guard_not_raw(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the output directory: {exc.strerror}",
                         path=out_dir) from None
    removed = _clean_temp_files(out)
    if removed:
        log.info("removed %d temporary files left by an interrupted run", removed)
    cache = Cache(out)
    items = plan(spec, out)
    _decide(items, cache, force)
    write_text_atomic(out / layout.PIPELINE_RECORD, json.dumps(
        {"name": spec.name, "pipeline_file": spec.path.name, "raw": spec.raw.name,
         "subjects": spec.subjects, "fit": {"model": spec.fit_model,
                                            "bootstrap": spec.fit_bootstrap},
         "criteria": spec.criteria, "cases": list(spec.cases), "tissue": spec.tissue,
         "dt_s": spec.dt_s, "sweep_points": len(spec.sweep_points())}, indent=1,
        sort_keys=True))
    with _interrupt_guard() as interrupted:
        return _run_stages(spec, out, items, cache, executor, force, progress, interrupted)


@contextlib.contextmanager
def _interrupt_guard():
    """Ctrl-C stops the run cleanly: the first press sets a flag that is checked as each item
    finishes (the run stops there, nothing half-done is recorded); a second press interrupts at
    once.  Raising from the handler directly could land inside a task that turns exceptions into
    item failures, or inside an interpreter callback that only prints it."""
    interrupted = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield interrupted
        return

    def handler(signum, frame):
        if interrupted.is_set():
            raise KeyboardInterrupt
        interrupted.set()
        log.warning("interrupted: stopping after the items now running (Ctrl-C again to stop "
                    "at once)")

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield interrupted
    finally:
        signal.signal(signal.SIGINT, previous)


def _run_stages(spec, out, items, cache, executor, force, progress, interrupted):
    by_id = {it.id: it for it in items}
    seconds = {}

    for stage in STAGES:
        if interrupted.is_set():
            raise KeyboardInterrupt
        stage_items = [it for it in items if it.stage == stage]
        if not stage_items:
            continue
        started = time.perf_counter()
        todo = []
        for it in stage_items:
            bad = [d for d in it.deps + it.after if by_id[d].status in ("failed", "skipped")]
            if stage == "fit" and it.name in failed_ingest(by_id):
                bad.append(f"ingest of {it.name}: {failed_ingest(by_id)[it.name]}")
            if stage == "report":
                _record_failures(items, out)
                _redecide_report(it, by_id, cache, force)
            elif bad:
                it.status, it.message = "skipped", f"upstream failed: {bad[0]}"
                _remove_stale(it, cache)
                continue
            if not it.decision.run:
                it.status = "reused"
                continue
            _bind(it, by_id, spec)
            todo.append(it)
        if todo:
            log.info("%s: running %d of %d", stage, len(todo), len(stage_items))
            local = [it for it in todo if it.local]
            remote = [it for it in todo if not it.local]
            bar_cm = progress(stage, len(todo)) if progress else contextlib.nullcontext()
            with bar_cm as bar:
                for batch, ex in ((local, Executor("local", 1)), (remote, executor)):
                    ex.map(_call, [(it.task, it.args) for it in batch],
                           functools.partial(_finished, batch, cache, bar, interrupted))
        seconds[stage] = round(time.perf_counter() - started, 3)
    return RunReport(out, items, spec.report_output, seconds)


def _finished(batch: list, cache: Cache, bar, interrupted, index: int, outcome) -> None:
    """Executor callback: record item ``index`` of ``batch`` and advance the progress bar."""
    if interrupted.is_set():
        raise KeyboardInterrupt  # the item may have been cut short: record nothing
    _finish(batch[index], outcome, cache)
    if bar is not None:
        bar.update(1)


def _finish(it: Item, outcome, cache: Cache) -> None:
    """Record a finished item at once: its stamp after its outputs, or its failure."""
    if outcome.ok:
        it.status, it.value = "ran", outcome.value
        if it.stage == "ingest" and outcome.value["failures"]:
            it.message = f"{len(outcome.value['failures'])} subject(s) rejected"
            # Not stamped: the rejected subjects are re-read and re-reported next run.
        else:
            cache.record(it.stage, it.name.replace("/", "__"), it.inputs, it.options,
                         it.outputs)
    else:
        it.status, it.message = "failed", outcome.error
        _remove_stale(it, cache)


def _call(task, args):
    return task(*args)


def failed_ingest(by_id: dict) -> dict:
    """Subject folders the ingest rejected this run: folder -> error."""
    it = by_id["ingest/store"]
    return (it.value or {}).get("failures", {}) if it.status == "ran" else {}


def _record_failures(items: list, out: Path) -> None:
    """failures.json: the items that failed or were skipped this run (the report lists them)."""
    failed = [{"id": it.id, "status": it.status, "message": it.message}
              for it in items if it.status in ("failed", "skipped")]
    path = out / layout.FAILURES_RECORD
    text = json.dumps({"items": failed}, indent=1, sort_keys=True)
    if not path.is_file() or path.read_text(encoding="utf-8") != text:
        write_text_atomic(path, text)


def _redecide_report(it: Item, by_id: dict, cache: Cache, force: bool) -> None:
    """The report covers what succeeded: its inputs are the keys of the finished items and a
    marker for each failed one, so a later fix of a failed subject rebuilds the report."""
    for dep in it.deps:
        it.inputs[dep] = (it.inputs[dep] if by_id[dep].status in ("ran", "reused")
                          else "failed")
    it.decision = cache.decide(it.stage, it.name, it.inputs, it.options, it.outputs, force=force)


def _bind(it: Item, by_id: dict, spec: PipelineSpec) -> None:
    """Fill in arguments known only after upstream stages ran (fit file, criteria record)."""
    if it.stage in ("simulate", "sweep") and it.task is not _merge_sweep:
        subject = it.name.split("/")[0]
        fit_file = str(by_id[f"fit/{subject}"].outputs[0]) if spec.tissue == "fit" else None
        crit = json.loads(Path(by_id["criteria/L_index"].outputs[0]).read_text())
        crit.pop("inputs", None)
        it.args = (fit_file, crit) + tuple(it.args[2:])
