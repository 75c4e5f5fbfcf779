"""The map stage: a robustness map over 1 to 3 axes for one or more strategies
(``momsafe map``, pipeline ``[map]``; docs/maps.md).

Cells are run in chunks (:func:`map_chunk`), each a task of the executor (local processes or
Dask), summaries only, so memory stays flat in the number of cells; :func:`write_map` joins
the chunks into ``map.csv``, ``map.h5`` and ``map.pdf``.  :func:`run_map` is both for the CLI.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

from momsafe_cli.atomic import guard_not_raw, write_text_atomic
from momsafe_cli.jsonsafe import json_ready
from momsafe_cli.maps.figures import write_pdf
from momsafe_cli.maps.grid import MapSpec, failed_row, run_cells
from momsafe_cli.maps.output import map_frame, write_csv, write_h5

log = logging.getLogger(__name__)

#: Cells per task (about 3 s of work at 30 ms a cell).
CHUNK = 100
MAP_CSV, MAP_H5, MAP_PDF = "map.csv", "map.h5", "map.pdf"


def map_chunk(spec: dict, strategy: str, cells: list[dict], out_json: str | None = None) -> list:
    """Run one chunk of cells (``spec`` is :meth:`MapSpec.to_dict`, picklable); write its rows
    to ``out_json`` atomically when given; return them."""
    started = time.perf_counter()
    rows = json_ready(run_cells(MapSpec.from_dict(spec), strategy, cells))
    if out_json is not None:
        write_text_atomic(out_json, json.dumps(rows))
    log.info("map: %d cells of %s in %.2f s", len(cells), strategy,
             time.perf_counter() - started)
    return rows


def chunks(spec: MapSpec, size: int = CHUNK) -> list[tuple[str, int, list[dict]]]:
    """(strategy, first cell, cells) of every task, in order."""
    cells = spec.cells()
    return [(s, i, cells[i:i + size]) for s in spec.strategies
            for i in range(0, len(cells), size)]


def safe_shares(frame) -> dict:
    """Share of safe cells per strategy [-]."""
    return {s: float(part["safe"].mean()) for s, part in frame.groupby("strategy", sort=False)}


def write_map(spec: dict, rows_or_files: list, out_dir) -> dict:
    """Write ``map.csv``, ``map.h5`` and ``map.pdf`` into ``out_dir`` from the rows of every
    chunk (lists of rows, or the JSON files :func:`map_chunk` wrote); return a summary."""
    spec_obj = MapSpec.from_dict(spec)
    rows = []
    for part in rows_or_files:
        rows += json.loads(Path(part).read_text()) if isinstance(part, (str, Path)) else part
    frame = map_frame(spec_obj, rows)
    out = guard_not_raw(out_dir)
    write_csv(frame, out / MAP_CSV)
    write_h5(spec_obj, frame, out / MAP_H5)
    pages = write_pdf(spec_obj, frame, out / MAP_PDF)
    failed = int((frame["outcome"] == "failed").sum())
    log.info("map: wrote %s, %s and %s (%d pages)", MAP_CSV, MAP_H5, MAP_PDF, pages)
    return {"cells": spec_obj.n_cells, "strategies": list(spec_obj.strategies),
            "safe_share": safe_shares(frame), "failed_cells": failed, "pages": pages,
            "outcomes": {s: part["outcome"].value_counts().to_dict()
                         for s, part in frame.groupby("strategy", sort=False)}}


@dataclass
class MapResult:
    """What ``momsafe map`` did."""

    out_dir: Path
    summary: dict
    seconds: float
    files: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"out_dir": str(self.out_dir), "seconds": round(self.seconds, 3),
                "files": [str(f) for f in self.files], **self.summary}


def run_map(spec: MapSpec, out_dir, executor, progress=None, chunk: int = CHUNK) -> MapResult:
    """Run every cell of ``spec`` on ``executor`` and write the map's files into ``out_dir``.

    Parameters
    ----------
    spec : MapSpec
        The map.
    out_dir : path-like
        Output folder (never under data/raw).
    executor : momsafe_cli.pipeline.executor.Executor
        An entered executor.
    progress : callable, optional
        ``progress(n)`` is called with the number of cells each finished task ran.
    chunk : int
        Cells per task [-].
    """
    out = guard_not_raw(out_dir)
    started = time.perf_counter()
    tasks = chunks(spec, chunk)
    d = spec.to_dict()

    def done(i, outcome):
        if progress is not None:
            progress(len(tasks[i][2]))

    results = executor.map(map_chunk, [(d, s, cells) for s, _i, cells in tasks], done)
    rows = []
    for (s, _i, cells), res in zip(tasks, results):
        if res.ok:
            rows.append(res.value)
        else:  # the whole task failed (e.g. a worker died): its cells say why
            rows.append([{"strategy": s, **c, **failed_row(res.error)} for c in cells])
    summary = write_map(d, rows, out)
    files = [out / MAP_CSV, out / MAP_H5, out / MAP_PDF]
    return MapResult(out, summary, time.perf_counter() - started, files)
