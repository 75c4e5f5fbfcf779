"""Run a pipeline: ingest -> fit -> criteria -> simulate (+ sweep) -> report, cached and resumable.

The run is planned first: every stage item (``fit/S01``, ``simulate/S01/adjust``, ...) gets its
inputs' hashes, its options and so its cache key, before anything runs — downstream items take
upstream keys as inputs, so ``--dry-run`` can say exactly what would run and why.  Then the stages
run in order; the independent items of a stage go to the executor (process pool or Dask).

Failure isolation: an item that fails (a bad subject, a diverging sweep point) is reported and its
downstream items that would have to run are skipped; the others go on, and a downstream item
whose outputs are up to date keeps them.  The stale outputs of a failed or skipped item (written
by momsafe, for older inputs) are removed so the report never shows results from an older input;
good outputs are never removed because something else failed.  Outputs are written atomically
and an item's stamp only after its outputs, so a run killed at any moment resumes cleanly.  A
full disk stops the run at once, keeping what finished.  One run at a time holds an output
folder (:mod:`momsafe_cli.pipeline.lock`).

Subjects are named by the ``subject_id`` of their subject.toml (items ``fit/<subject_id>``,
outputs ``fits/<subject_id>/``, ``sims/<subject_id>/``); the folder is only where a subject came
from (:func:`identify_subjects`).

What leaves the study takes its outputs with it: a subject (the ``[data] subjects`` glob no
longer selects its folder, or the folder is gone), a case dropped from ``[simulate] cases``, a
``[sweep]`` or ``[map]`` table removed (or fewer of its chunks).  Before the stages run, the
files the stamps of items no longer planned say momsafe wrote in the run's own folders are
removed, and the run says so (:func:`departed`), so the report covers exactly what the pipeline
runs.  A report no longer built is kept, and said to be so (:func:`unbuilt_reports`).
"""

from __future__ import annotations

import contextlib
import fnmatch
import functools
import json
import logging
import os
import signal
import threading
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from momsafe_cli import layout
from momsafe_cli.atomic import (
    guard_not_raw,
    is_disk_full,
    remove_temp_files,
    sha256_file,
    write_text_atomic,
)
from momsafe_cli.errors import ConfigError, DiskFullError, InputError, quote
from momsafe_cli.maps.grid import MapSpec
from momsafe_cli.owned import has_mark
from momsafe_cli.pipeline.cache import (
    FORCED,
    SOURCE_INPUT,
    STAMPS_DIR,
    Cache,
    Decision,
    canonical_hash,
)
from momsafe_cli.pipeline.executor import Executor, pin_numeric_threads
from momsafe_cli.pipeline.lock import run_lock
from momsafe_cli.pipeline.sources import fingerprint, reached_modules
from momsafe_cli.pipeline.spec import RENAMED, PipelineSpec
from momsafe_cli.rawdata import (
    SUBJECT_FILE,
    declared_subject_id,
    duplicate_message,
    duplicate_subject_ids,
    subject_dirs,
    trial_files,
)
from momsafe_cli.report.build import build_report
from momsafe_cli.report.progress import PageProgress
from momsafe_cli.stages.criteria import criteria as criteria_stage
from momsafe_cli.stages.fit import fit_task
from momsafe_cli.stages.ingest import ingest as ingest_stage
from momsafe_cli.stages.map import chunks as map_chunks
from momsafe_cli.stages.map import map_chunk
from momsafe_cli.stages.map_files import MAP_CSV, MAP_H5, MAP_PDF, write_map
from momsafe_cli.stages.simulate import simulate_task
from momsafe_cli.stages.sweep import merge_sweep, sweep_chunk
from momsafe_cli.wording import counted

log = logging.getLogger(__name__)

STAGES = ("ingest", "fit", "criteria", "simulate", "sweep", "sweep-summary", "map",
          "map-summary", "report")
#: The stages with items per subject: their outputs lie in ``<stage folder>/<subject_id>/``.
SUBJECT_STAGES = ("fit", "simulate", "sweep")
#: The run folder's own subfolders: only there are the outputs of items that left the study
#: removed (:func:`departed`).
OWN_FOLDERS = (layout.FITS_DIR, layout.SIMS_DIR, layout.SWEEP_DIR, layout.MAP_DIR)


#: stage -> {option of its items: the pipeline file's key it comes from}, for the reasons a
#: status gives (the options keep their internal, unit-suffixed names: the cache keys and
#: criteria.json do not change).
OPTION_KEYS = {
    "fit": {k: f"[fit] {k}" for k in ("model", "bootstrap", "seed")},
    "criteria": {"body_region": "[criteria] body_region", "contact": "[criteria] contact",
                 **{old: f"[criteria] {new}" for old, new in RENAMED["criteria"].items()}},
    "simulate": {"case": "[simulate] cases", "step_halving": "step halving",
                 **{k: f"[simulate] {k}" for k in ("scenario", "tissue", "tissue_scale", "dt_s")}},
    "sweep": {"points": "[sweep] points of the chunk", "case": "case",
              **{k: f"[simulate] {k}" for k in ("scenario", "tissue_scale", "dt_s")}},
    "map": {"map": "[map]", "strategy": "[map] strategies", "cells": "[map] cells of the chunk"},
    "map-summary": {"map": "[map]"},
    "report": {"output": "[report] output", "name": "[pipeline] name"},
}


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
    folder: str = ""  # fit: the subject folder (relative to the raw root) it came from
    decision: Decision | None = None
    status: str = "pending"  # would run | up to date | ran | reused | failed | skipped
    message: str = ""
    value: object = None
    stamp_name: str = ""  # its stamp's name when not its name (a report: also its path)

    @property
    def id(self) -> str:
        return f"{self.stage}/{self.name}"

    @property
    def stamp(self) -> str:
        """The item's name in the stamps (:class:`~momsafe_cli.pipeline.cache.Cache`)."""
        return self.stamp_name or self.name.replace("/", "__")


def report_stamp(name: str, pdf: Path, out: Path) -> str:
    """The stamp of a report: its pipeline's name and where it goes, so that a report written
    elsewhere by a later run (``[report] output`` changed) leaves the earlier one stamped, to
    be listed as no longer rebuilt (:func:`unbuilt_reports`)."""
    where = Cache(out).relative(pdf)
    return f"{name.replace('/', '__')}__{zlib.crc32(where.encode()):08x}"


@dataclass
class RunReport:
    """What a run did, item by item."""

    out_dir: Path
    items: list
    report_path: Path | None = None
    stage_seconds: dict = field(default_factory=dict)
    #: What left the study (:func:`departed`: a subject, a case, ``[sweep]``, ...) -> its
    #: outputs (relative to ``out_dir``) removed by this run, or that a run would remove
    #: (:func:`status`).
    departed: dict = field(default_factory=dict)
    #: Reports of earlier runs no longer built, kept -> why (:func:`unbuilt_reports`).
    unbuilt: dict = field(default_factory=dict)
    #: Files at output paths that momsafe did not write (:func:`foreign_outputs`): a run
    #: refuses them (:func:`status` lists them).
    foreign: list = field(default_factory=list)

    def foreign_line(self) -> str:
        return foreign_line([Path(p) for p in self.foreign])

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
                "sources": stage_sources(self.items),
                "departed": self.departed,
                "not_rebuilt": self.unbuilt,
                "foreign": [str(p) for p in self.foreign],
                "items": [{"id": it.id, "status": it.status,
                           "reason": it.decision.reason if it.decision else "",
                           "message": it.message} for it in self.items]}


# ----------------------------------------------------------------------------- planning

def select_subjects(spec: PipelineSpec) -> list[Path]:
    """Subject folders under the raw root whose names match the spec's glob."""
    try:
        found = subject_dirs(spec.raw)
    except OSError as exc:
        raise ConfigError(f"cannot read the raw data folder: {exc.strerror}",
                          path=exc.filename or spec.raw) from None
    dirs = [d for d in found if fnmatch.fnmatch(d.name, spec.subjects)]
    if not dirs:
        raise ConfigError(f"no subject folder under {spec.raw} matches {quote(spec.subjects)}",
                          path=spec.path)
    return dirs


def identify_subjects(dirs: list[Path], cache: Cache) -> dict[str, Path]:
    """subject_id -> subject folder, for the selected folders (in their order).

    A subject is the ``subject_id`` its subject.toml declares.  When that cannot be read (an
    unreadable or invalid subject.toml: the ingest rejects the subject and says why), it keeps
    the name its fit stamp recorded for the folder, so that its outputs are neither renamed
    nor taken for a departed subject's; a folder never fitted is named by itself.

    Raises
    ------
    ConfigError
        Two folders are the same subject (naming both).
    """
    found, recorded = [], None
    for d in dirs:
        sid = declared_subject_id(d)
        if sid is None:
            if recorded is None:
                recorded = _recorded_folders(cache)
            sid = recorded.get(d.name, d.name)
        found.append((d, sid))
    for sid, folders in duplicate_subject_ids(found).items():
        raise ConfigError(duplicate_message(sid, folders), path=folders[-1] / SUBJECT_FILE)
    return {sid: d for d, sid in found}


def _recorded_folders(cache: Cache) -> dict[str, str]:
    """Subject folder -> the subject_id its last fit was stamped under."""
    out: dict[str, str] = {}
    for name in cache.stamped("fit"):
        for key, value in (cache.read("fit", name) or {}).get("inputs", {}).items():
            if key.startswith(SOURCE_INPUT) and isinstance(value, str):
                out.setdefault(value, key[len(SOURCE_INPUT):])
    return out


def subject_hashes(folder: Path) -> dict:
    """sha256 of every file the ingest reads in a subject folder (subject.toml and the trial
    files, :func:`momsafe_cli.rawdata.trial_files`).

    A file that cannot be read (or a folder that cannot be listed: ``<folder>/``) hashes to
    None: the items that read it cannot be decided (:func:`_decide`), so they neither run nor
    lose their outputs while it stays unreadable; the ingest rejects the subject and says why.
    """
    try:
        toml = folder / SUBJECT_FILE
        files = sorted([*([toml] if toml.is_file() else []), *trial_files(folder)])
    except OSError:
        return {f"{folder.name}/": None}
    out: dict = {}
    for p in files:
        try:
            out[f"{folder.name}/{p.name}"] = sha256_file(p)
        except OSError:
            out[f"{folder.name}/{p.name}"] = None
    return out


def _mc_seed(base: int, subject: str, index: int) -> int:
    # Stable across processes and machines (no Python hash randomisation).
    return (base * 1_000_003 + zlib.crc32(subject.encode()) * 7919 + index) % (2**63)


def _task_module(task) -> str:
    """The module defining a task (through ``functools.partial``)."""
    return getattr(task, "func", task).__module__


def stage_sources(items: list[Item]) -> dict[str, list[str]]:
    """Per stage, the momsafe modules its fingerprint covers (every module its stage function
    reaches through imports)."""
    out: dict[str, list[str]] = {}
    for it in items:
        if it.task is not None and it.stage not in out:
            out[it.stage] = list(reached_modules(_task_module(it.task)))
    return out


def plan(spec: PipelineSpec, out_dir, read_source=None) -> list[Item]:
    """Every stage item of the run, with inputs, options and outputs (nothing is run).

    Each item's inputs include ``code:<stage>``, the fingerprint of the source its stage
    function reaches (``read_source(path) -> bytes`` replaces reading it, for tests).
    """
    items = _plan(spec, Path(out_dir))
    prints: dict[str, str] = {}
    for it in items:
        module = _task_module(it.task)
        if module not in prints:
            prints[module] = fingerprint(reached_modules(module), read=read_source)
        it.inputs[f"code:{it.stage}"] = prints[module]
    return items


def _plan(spec: PipelineSpec, out: Path) -> list[Item]:
    subjects = identify_subjects(select_subjects(spec), Cache(out))
    # A subject's inputs: its files, named by where they lie (<folder>/<file>), and the folder
    # it comes from (a renamed folder reruns what reads it, and says so).
    hashes = {sid: {**subject_hashes(d), f"{SOURCE_INPUT}{sid}": d.name}
              for sid, d in subjects.items()}
    store = layout.store_path(out)
    items: list[Item] = []

    ingest = Item("ingest", "store", {k: v for h in hashes.values() for k, v in h.items()}, {},
                  [store], ingest_stage, ([str(d) for d in subjects.values()], str(store)),
                  local=True)
    items.append(ingest)

    fit_opts = {"model": spec.fit_model, "bootstrap": spec.fit_bootstrap, "seed": spec.fit_seed}
    fits = {}
    for sid, d in subjects.items():
        path = layout.fit_path(out, sid)
        it = Item("fit", sid, dict(hashes[sid]), fit_opts, [path], fit_task,
                  (str(store), sid, str(out / layout.FITS_DIR), spec.fit_model,
                   spec.fit_bootstrap, spec.fit_seed), after=[ingest.id], folder=d.name)
        fits[sid] = it
        items.append(it)

    crit_file = layout.criteria_path(out)
    crit = Item("criteria", "L_index", {}, dict(spec.criteria), [crit_file], criteria_stage,
                (dict(spec.criteria), str(crit_file)), local=True)
    items.append(crit)

    def tissue_of(sid: str):
        """The simulation's tissue input and the items it depends on."""
        if spec.tissue == "fit":
            return str(fits[sid].outputs[0]), [crit.id, fits[sid].id]
        return None, [crit.id]

    for sid in subjects:
        tissue, deps = tissue_of(sid)
        for case in spec.cases:
            h5, js = (layout.sim_path(out, sid, case),
                      layout.sim_path(out, sid, case, ".json"))
            items.append(Item(
                "simulate", f"{sid}/{case}", {},
                {"scenario": spec.scenario, "case": case, "tissue": spec.tissue,
                 "tissue_scale": spec.tissue_scale, "dt_s": spec.dt_s, "step_halving": True},
                [h5, js], simulate_task,
                (tissue, str(crit_file), case, spec.scenario, spec.dt_s, str(h5), str(js),
                 spec.tissue_scale),
                deps=deps))

    chunks = []
    points = spec.sweep_points()
    if points:
        for sid in subjects:
            tissue, deps = tissue_of(sid)
            for start in range(0, len(points), spec.sweep_chunk):
                part = [dict(p) for p in points[start:start + spec.sweep_chunk]]
                for p in part:
                    if "mc" in p:
                        p["mc_seed"] = _mc_seed(spec.monte_carlo_seed, sid, p["mc"])
                index = f"{start // spec.sweep_chunk:04d}"
                path = out / layout.SWEEP_DIR / sid / f"chunk_{index}.json"
                it = Item("sweep", f"{sid}/{index}", {},
                          {"case": "adjust", "dt_s": spec.dt_s, "points": canonical_hash(part),
                           "scenario": spec.scenario, "tissue_scale": spec.tissue_scale},
                          [path], sweep_chunk, (tissue, str(crit_file), "adjust", spec.scenario,
                                                spec.dt_s, part, str(path), spec.tissue_scale),
                          deps=deps)
                chunks.append((sid, it))
                items.append(it)
        merged = layout.sweep_summary_path(out)
        items.append(Item("sweep-summary", "csv", {}, {}, [merged], merge_sweep,
                          ([(s, str(it.outputs[0])) for s, it in chunks], str(merged)),
                          deps=[it.id for _, it in chunks], local=True))

    if spec.map is not None:
        _plan_map(spec, out, items)

    pdf = spec.report_path(out)
    if pdf is not None:
        items.append(Item("report", spec.name, {}, {"output": str(pdf), "name": spec.name},
                          [pdf, *layout.report_summary_paths(pdf)],
                          functools.partial(build_report, title=spec.name), (str(out), str(pdf)),
                          deps=[it.id for it in items if it.stage in ("fit", "criteria",
                                                                      "simulate")]
                          + [it.id for it in items if it.stage in ("sweep-summary",
                                                                      "map-summary")],
                          local=True, stamp_name=report_stamp(spec.name, pdf, out)))
    return items


def _plan_map(spec: PipelineSpec, out: Path, items: list[Item]) -> None:
    """The ``[map]`` items: one per chunk of cells and strategy, then the files of the map."""
    assert spec.map is not None
    mspec = MapSpec.from_dict(spec.map)
    map_dir = out / layout.MAP_DIR
    parts = []
    for strategy, first, cells in map_chunks(mspec, spec.map_chunk):
        name = f"{strategy}/{first // spec.map_chunk:04d}"
        path = map_dir / "chunks" / strategy / f"chunk_{first // spec.map_chunk:04d}.json"
        it = Item("map", name, {}, {"map": spec.map, "strategy": strategy,
                                    "cells": canonical_hash(cells)},
                  [path], map_chunk, (spec.map, strategy, cells, str(path)))
        parts.append(it)
        items.append(it)
    items.append(Item("map-summary", "map", {}, {"map": spec.map},
                      [map_dir / MAP_CSV, map_dir / MAP_H5, map_dir / MAP_PDF], write_map,
                      (spec.map, [str(it.outputs[0]) for it in parts], str(map_dir)),
                      deps=[it.id for it in parts], local=True))


def _decide(items: list[Item], cache: Cache, force: bool) -> None:
    """Fill each item's decision; downstream inputs are the upstream keys (known in advance).

    An input that could not be read (None) makes the item's key unknown (None), and so its
    downstream items' keys: they must run, but nothing says their outputs are stale.
    """
    keys: dict[str, str | None] = {}
    for it in items:
        for dep in it.deps:
            it.inputs[dep] = keys[dep]
        unknown = sorted(k for k, v in it.inputs.items() if v is None)
        if unknown:
            what = unknown[0]
            it.decision = Decision(True, f"input {what} cannot be read" if what not in keys
                                   else f"input {what} unknown (its input cannot be read)", None)
        else:
            it.decision = cache.decide(it.stage, it.stamp, it.inputs, it.options, it.outputs,
                                       force=force, names=OPTION_KEYS.get(it.stage))
        keys[it.id] = it.decision.key
        it.status = "would run" if it.decision.run else "up to date"


def _remove_stale(it: Item, cache: Cache) -> None:
    """Remove a failed or skipped item's stale outputs (the files its stamp says momsafe wrote;
    never a file momsafe did not write), folders left empty, and its stamp."""
    _remove_outputs(cache, it.stage, it.stamp, it.outputs)


def _remove_outputs(cache: Cache, stage: str, name: str, outputs=None) -> list[Path]:
    """Remove the outputs of stamp ``stage/name`` that are among ``outputs`` (default: all it
    records) — only files momsafe wrote there —, the folders of the run they leave empty, and
    the stamp; the files removed."""
    ours = cache.intact(stage, name)   # a file changed since (the user's now) is kept
    wanted = ours if outputs is None else [p for p in map(Path, outputs) if p in set(ours)]
    for path in set(cache.written(stage, name)) - set(ours):
        if os.path.lexists(path) and (outputs is None or path in set(map(Path, outputs))):
            log.warning("%s: kept: it changed since momsafe wrote it", path)
    removed = []
    for path in wanted:
        try:
            if path.is_file() or path.is_symlink():
                path.unlink()
                removed.append(path)
            parent = path.parent
            while parent != cache.out_dir and cache.out_dir in parent.parents:
                parent.rmdir()  # only if empty: OSError otherwise
                parent = parent.parent
        except OSError:
            pass  # not removable (not empty, not a file): nothing stale of ours to remove
    cache.forget(stage, name)
    return removed


def departed(items: list[Item], cache: Cache) -> dict[str, list[tuple[str, str, list[Path]]]]:
    """What left the study, and what momsafe wrote for it: what -> (stage, item, files) of the
    stamped items no longer planned (:func:`plan`), the files being :func:`_owned` ones that
    are still there (what without such files is not listed).

    ``what`` says why the item is not planned any more (:func:`_left`): a subject (``S02``:
    ``[data] subjects`` no longer selects its folder, or the folder is gone), ``case none``
    (no longer in ``[simulate] cases``), ``[sweep]`` or ``[map]`` (the table is gone), ``[sweep]
    chunks`` or ``[map] chunks`` (fewer points or cells, other chunk sizes or strategies).
    Reports are not here: they are kept (:func:`unbuilt_reports`).
    """
    subjects = {it.name for it in items if it.stage == "fit"}
    out: dict[str, list[tuple[str, str, list[Path]]]] = {}
    for stage, name in _unplanned(items, cache):
        owned = _owned(cache, stage, name)
        files = [p for p in owned if p.is_file() or p.is_symlink()]
        out.setdefault(_left(stage, name, owned, items, subjects, cache), []).append(
            (stage, name, files))
    return {what: stamps for what, stamps in out.items() if any(f for _, _, f in stamps)}


def _unplanned(items: list[Item], cache: Cache) -> list[tuple[str, str]]:
    """The stamps (stage, item) of items not planned any more, but the reports'."""
    planned = {(it.stage, it.stamp) for it in items}
    return [(stage, name) for stage in STAGES if stage != "report"
            for name in cache.stamped(stage) if (stage, name) not in planned]


def _owned(cache: Cache, stage: str, name: str) -> list[Path]:
    """The outputs the stamp of ``stage/name`` records inside the run's own folders
    (:data:`OWN_FOLDERS`) that are still the files momsafe wrote there (:meth:`Cache.intact`:
    one changed since is the user's now).  Never one outside the run folder (a report's
    folder is the user's), nor one a stamp names through ``..``."""
    out = []
    for path in cache.intact(stage, name):
        rel = Path(os.path.relpath(os.path.normpath(path), cache.out_dir))
        if len(rel.parts) > 1 and rel.parts[0] in OWN_FOLDERS:
            out.append(cache.out_dir / rel)
    return out


def _left(stage: str, name: str, owned: list[Path], items: list[Item], subjects: set,
          cache: Cache) -> str:
    """Why the stamped item ``stage/name``, which wrote ``owned`` (:func:`_owned`), is no
    longer planned (see :func:`departed`)."""
    if stage in SUBJECT_STAGES:
        # The subject is the folder its outputs lie in (fits/<subject_id>/fit.json, ...).
        rels = [p.relative_to(cache.out_dir).parts for p in owned]
        found = {rel[1] for rel in rels if len(rel) > 2}
        if len(found) == 1 and not found & subjects:
            return found.pop()
    if stage == "simulate":
        return f"case {name.rpartition('__')[2]}"
    table, _, _ = stage.partition("-")  # sweep-summary: [sweep]; map-summary: [map]
    if table in ("sweep", "map"):
        if any(it.stage == table for it in items):
            return f"[{table}] chunks"
        return f"[{table}]"
    return f"{stage}/{name}"


def remove_departed(items: list[Item], cache: Cache) -> dict[str, list[str]]:
    """Remove what momsafe wrote for the items that left the study (:func:`departed`), the
    folders that leaves empty and their stamps: what -> the files removed, relative to the run
    folder.  The stamps of items that left with no file still there go too, unsaid."""
    removed: dict[str, list[str]] = {}
    for what, stamps in departed(items, cache).items():
        files = [p for stage, name, owned in stamps
                 for p in _remove_outputs(cache, stage, name, owned)]
        removed[what] = _rel_outputs(cache, files)
        log.info("%s", departed_line(what, removed[what]))
    for stage, name in _unplanned(items, cache):
        cache.forget(stage, name)
    return removed


def _rel_outputs(cache: Cache, paths) -> list[str]:
    return [Path(p).relative_to(cache.out_dir).as_posix() for p in paths]


def departed_line(what: str, files: list[str], done: bool = True) -> str:
    """``S02 left the study: removed fits/S02/fit.json, sims/S02/adjust.h5, ...`` (what:
    :func:`departed`)."""
    verb = "removed" if done else "would remove"
    return f"{what} left the study: {verb} {', '.join(files) if files else 'nothing'}"


def unbuilt_reports(items: list[Item], cache: Cache) -> dict[str, str]:
    """Reports an earlier run built that this pipeline no longer builds: PDF (relative to the run
    folder when inside it) -> why (``[report] enabled = false``, or another report is built).

    A report is such when it was turned off, when the pipeline was renamed or when its
    ``[report] output`` moved it (:func:`report_stamp`).  They are kept, not removed: a report
    is what a study hands on, it may lie outside the run folder (``[report] output``), and
    turning the report off to iterate faster and on again reuses it when nothing changed.  But
    it no longer follows the run, so every run and status says so (:func:`unbuilt_line`).  One
    whose files are all gone is not listed.
    """
    planned = [it for it in items if it.stage == "report"]
    building = {Path(it.outputs[0]).resolve() for it in planned}
    out = {}
    for name in cache.stamped("report"):
        if any(it.stamp == name for it in planned):
            continue
        files = cache.written("report", name)
        if not any(p.is_file() for p in files):
            continue
        pdf = next((p for p in files if p.suffix == ".pdf"), files[0])
        if pdf.resolve() in building:   # the same report under an earlier stamp: rebuilt
            continue
        out[cache.relative(pdf)] = (f"the report is now {cache.relative(planned[0].outputs[0])}"
                                    if planned else "[report] enabled = false")
    return out


def unbuilt_line(pdf: str, why: str) -> str:
    """``report small.pdf is no longer rebuilt ([report] enabled = false): ...``"""
    return (f"report {pdf} is no longer rebuilt ({why}): kept, but it shows the run that built "
            "it, not later changes")


def _clean_temp_files(out: Path, items: list[Item]) -> int:
    """Remove the temporary files a killed run left behind (:func:`momsafe_cli.atomic.
    is_temp_name`), only where this run writes: in the run's own subfolders (``fits/``,
    ``sims/``, ``.momsafe/``, ...) those of any output; in the output folder itself and outside
    it (the report's folder) only those of this run's outputs' names."""
    by_folder: dict[Path, set | None] = {out / STAMPS_DIR.parts[0]: None}
    outputs = [Path(o) for it in items for o in it.outputs]
    for path in [*outputs, out / layout.PIPELINE_RECORD, out / layout.FAILURES_RECORD]:
        parent = path.parent
        if out in parent.parents:  # a subfolder of the run: momsafe's own (layout)
            by_folder[out / parent.relative_to(out).parts[0]] = None
        elif by_folder.get(parent, set()) is not None:
            by_folder.setdefault(parent, set()).add(path.name)  # type: ignore[union-attr]
    return sum(remove_temp_files(folder, names, recursive=names is None)
               for folder, names in by_folder.items() if folder.is_dir())


def _check_out_dir(spec: PipelineSpec, out: Path) -> None:
    """Refuse an output folder inside, equal to or above the raw tree, or a report inside it:
    the run writes and cleans up there, and raw data is read-only (whatever its folder's
    name; :func:`momsafe_cli.atomic.guard_not_raw` knows only ``data/raw``)."""
    raw = spec.raw.resolve()
    out = out.resolve()
    named = (f" (the default out/<name> of [pipeline] name = {quote(spec.name)})"
             if out == spec.default_out.resolve() else "")
    if out == raw or raw in out.parents:
        raise InputError(f"the output folder{named} is inside the raw data {raw}; choose one "
                         "outside it", path=out)
    if out in raw.parents:
        raise InputError(f"the output folder{named} contains the raw data {raw}; choose a "
                         "folder that does not (e.g. --out-dir out/NAME)", path=out)
    report = spec.report_path(out)
    if report is not None and raw in Path(report).resolve().parents:
        raise InputError(f"the report would be written inside the raw data {raw}; choose "
                         "another [report] output or --report", path=report)


def status(spec: PipelineSpec, out_dir, force: bool = False, read_source=None) -> RunReport:
    """What a run would do, and why (``--dry-run`` / ``momsafe status``); writes nothing.

    ``read_source`` is passed to :func:`plan` (tests edit modules in memory).
    """
    out = Path(out_dir).resolve()  # as a run names it (its stamps name outputs relative to it)
    _check_out_dir(spec, out)
    items = plan(spec, out, read_source)
    cache = Cache(out)
    _decide(items, cache, force)
    gone = {what: _rel_outputs(cache, [p for _, _, files in stamps for p in files])
            for what, stamps in departed(items, cache).items()}
    return RunReport(out, items, spec.report_path(out), departed=gone,
                     unbuilt=unbuilt_reports(items, cache), foreign=foreign_outputs(items, cache))


def run(spec: PipelineSpec, out_dir, executor, force: bool = False,
        progress: Callable | None = None, wait: bool = True) -> RunReport:
    """Run the pipeline; returns the report (failures are in it, not raised).

    Parameters
    ----------
    spec : PipelineSpec
        The validated pipeline.
    out_dir : path-like
        Output directory (never under data/raw, never holding or inside the raw tree).
    executor : momsafe_cli.pipeline.executor.Executor
        An entered executor.
    force : bool
        Recompute everything.
    progress : callable, optional
        ``progress(stage, total)`` returns a context manager with an ``update(n)`` method.
    wait : bool
        Wait while another run holds ``out_dir``; False raises
        :class:`~momsafe_cli.errors.RunLockedError` at once.

    Raises
    ------
    DiskFullError
        No space left: the run stopped; every finished item is kept and the same call resumes.
    """
    out = guard_not_raw(out_dir)
    _check_out_dir(spec, out)
    pin_numeric_threads()  # the fits and simulations run in this process too
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        if is_disk_full(exc):
            raise DiskFullError("no space left on device", path=out_dir) from None
        raise InputError(f"cannot create the output directory: {exc.strerror}",
                         path=out_dir) from None
    try:
        with run_lock(out, wait=wait):
            return _run_locked(spec, out, executor, force, progress)
    except DiskFullError as exc:
        raise DiskFullError(f"{exc.message}; free some space and run again: finished items "
                            "are kept and the run resumes", path=exc.path) from None


def _records(out: Path) -> list[Path]:
    """The run's own records (:data:`layout.PIPELINE_RECORD`, :data:`layout.FAILURES_RECORD`)."""
    return [out / layout.PIPELINE_RECORD, out / layout.FAILURES_RECORD]


def foreign_outputs(items: list[Item], cache: Cache) -> list[Path]:
    """The files at this run's output paths that momsafe did not write: no stamp or claim of
    the run folder records them (:meth:`Cache.owned`) and they carry no mark of momsafe's
    (:func:`momsafe_cli.owned.has_mark`: a store the ingest wrote beside rejected subjects is
    not stamped; a fit written by ``momsafe fit`` into the folder).  A run never replaces nor
    removes them unless forced.  The run's records count as its own in a folder with stamps
    (runs before claims were kept)."""
    owned = cache.owned()
    records = _records(cache.out_dir)
    found = []
    for path in [*(Path(o) for it in items for o in it.outputs), *records]:
        if not os.path.lexists(path) or os.path.normpath(os.path.abspath(path)) in owned:
            continue
        if (path in records and owned) or has_mark(path):
            continue
        found.append(path)
    return found


def foreign_line(found: list[Path]) -> str:
    """The refusal of a run with files momsafe did not write at its output paths."""
    more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
    return (f"{found[0]}: exists and momsafe did not write it (no stamp of its own)"
            f"{more}; refusing to replace it: move it away, or --force to take it over")


def _run_locked(spec, out, executor, force, progress) -> RunReport:
    cache = Cache(out)
    items = plan(spec, out)  # after taking the lock: a run that held it has stamped its work
    _decide(items, cache, force)
    found = foreign_outputs(items, cache)
    if found and not force:
        raise InputError(foreign_line(found))
    # Before anything is written: an item killed between its outputs and its stamp leaves
    # files the next run must know as its own.  The items that will run (the report, decided
    # again once the others ran, may run if any does).
    runs = [it for it in items if it.decision is not None and it.decision.run]
    reports = [it for it in items if it.stage == "report"]
    cache.claim([*(o for it in items if it in runs or (runs and it in reports)
                   for o in it.outputs),
                 *_records(out)[:1 + bool(reports)]])   # failures.json: with a report only
    try:
        return _run_claimed(spec, out, executor, force, progress, cache, items)
    finally:
        with contextlib.suppress(OSError, InputError):
            cache.settle_claims()


def _run_claimed(spec, out, executor, force, progress, cache, items) -> RunReport:
    removed = _clean_temp_files(out, items)
    if removed:
        log.info("removed %d temporary files left by an interrupted run", removed)
    gone = remove_departed(items, cache)  # before the report: it must not find them
    _allow_store_rebuild(items, cache)   # after the refusal of foreign files above
    write_text_atomic(out / layout.PIPELINE_RECORD, json.dumps(
        {"name": spec.name, "pipeline_file": spec.path.name, "raw": spec.raw.name,
         "subjects": spec.subjects, "fit": {"model": spec.fit_model,
                                            "bootstrap": spec.fit_bootstrap},
         "criteria": spec.criteria, "cases": list(spec.cases), "tissue": spec.tissue,
         "dt_s": spec.dt_s, "sweep_points": len(spec.sweep_points())}, indent=1,
        sort_keys=True))
    with _interrupt_guard() as interrupted:
        report = _run_stages(spec, out, items, cache, executor, force, progress, interrupted)
    report.departed = gone
    report.unbuilt = unbuilt_reports(items, cache)
    return report


def _allow_store_rebuild(items: list[Item], cache: Cache) -> None:
    """The ingest replaces a store momsafe wrote (its stamp says so) even when it is no longer
    a momsafe store (damaged); a file it did not write stays refused."""
    it = next(it for it in items if it.stage == "ingest")
    store = Path(it.outputs[0])
    if it.decision is not None and it.decision.run and (
            store in cache.written(it.stage, it.name) or it.decision.reason == FORCED):
        it.task = functools.partial(ingest_stage, overwrite=True)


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
            rejected = stage == "fit" and it.folder in failed_ingest(by_id)
            if rejected:
                bad.insert(0, f"ingest of {it.folder}: {failed_ingest(by_id)[it.folder]}")
            if stage == "report":
                _record_failures(items, out)
                _redecide_report(it, by_id, cache, force)
            elif rejected or (bad and it.decision.run):
                # Up-to-date outputs of a failed upstream's key stay valid: only a rejected
                # subject, or an item that had to run, is skipped.
                it.status, it.message = "skipped", f"upstream failed: {bad[0]}"
                if it.decision.stale:
                    _remove_stale(it, cache)
                continue
            if not it.decision.run:
                it.status = "reused"
                continue
            todo.append(it)
        if todo:
            log.info("%s: running %d of %d", stage, len(todo), len(stage_items))
            local = [it for it in todo if it.local]
            remote = [it for it in todo if not it.local]
            if stage == "report":
                executor.release()   # its pool's threads would make the page workers spawn
                if progress is not None:
                    for it in todo:  # one item of many pages: the bar counts the pages
                        it.task = functools.partial(it.task, progress=PageProgress(progress))
            bar_cm = progress(stage, len(todo)) if progress else contextlib.nullcontext()
            with bar_cm as bar:
                for batch, ex in ((local, Executor("local", 1)), (remote, executor)):
                    ex.map(_call, [(it.task, it.args) for it in batch],
                           functools.partial(_finished, batch, cache, bar, interrupted))
        seconds[stage] = round(time.perf_counter() - started, 3)
    return RunReport(out, items, spec.report_path(out), seconds)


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
        value, seconds = outcome.value
        it.status, it.value = "ran", value
        if it.stage == "ingest" and value.failures:
            it.message = f"{counted(len(value.failures), 'subject')} rejected"
            # Not stamped: the rejected subjects are re-read and re-reported next run.
        else:
            cache.record(it.stage, it.stamp, it.inputs, it.options,
                         it.outputs)
        log.info("%s: ran in %.2f s%s", it.id, seconds, _wrote(it))
    else:
        it.status, it.message = "failed", outcome.error
        log.info("%s: failed: %s", it.id, outcome.error)
        if outcome.disk_full:  # stop the run; the item's outputs are untouched (atomic)
            raise DiskFullError(str(outcome.error))
        if it.decision is not None and it.decision.stale:
            _remove_stale(it, cache)


def _wrote(it: Item) -> str:
    """What a finished report item wrote (the report module is not the runner's to log from;
    the other stages log their own outputs)."""
    if it.stage != "report" or not isinstance(it.value, dict):
        return ""
    o = it.value.get("outputs", {})
    return (f"; wrote {o.get('pdf')} ({counted(len(it.value.get('pages', [])), 'page')}), "
            f"{o.get('summary_json')} and {o.get('summary_csv')}")


def _call(task, args):
    """Run one item's task where the executor put it; its value and its duration [s]."""
    started = time.perf_counter()
    value = task(*args)
    return value, time.perf_counter() - started


def failed_ingest(by_id: dict) -> dict:
    """Subject folders the ingest rejected this run: folder -> error."""
    it = by_id["ingest/store"]
    return it.value.failures_by_folder() if it.status == "ran" else {}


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
    it.decision = cache.decide(it.stage, it.stamp, it.inputs, it.options, it.outputs, force=force,
                               names=OPTION_KEYS.get(it.stage))
