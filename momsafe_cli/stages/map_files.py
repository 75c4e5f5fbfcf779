"""The map stage, files: the rows of every chunk joined into ``map.csv``, ``map.h5`` and
``map.pdf`` (:func:`write_map`), and :func:`run_map`, the whole map for ``momsafe map``."""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

from momsafe_cli.atomic import guard_not_raw
from momsafe_cli.maps.grid import MapSpec, failed_row
from momsafe_cli.maps.output import map_frame, write_csv, write_h5
from momsafe_cli.stages.map import CHUNK, chunks, map_chunk
from momsafe_cli.wording import counted

log = logging.getLogger(__name__)

MAP_CSV, MAP_H5, MAP_PDF = "map.csv", "map.h5", "map.pdf"
#: The files of a map, in its folder.
MAP_FILES = (MAP_CSV, MAP_H5, MAP_PDF)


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
    # Here, not at the top: planning a run (status, --dry-run) imports this module and must
    # not pay for matplotlib (about 1 s); only writing the map's pages needs it.
    from momsafe_cli.maps.figures import write_pdf

    pages = write_pdf(spec_obj, frame, out / MAP_PDF)
    failed = int((frame["outcome"] == "failed").sum())
    log.info("map: wrote %s, %s and %s (%s)", MAP_CSV, MAP_H5, MAP_PDF, counted(pages, "page"))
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


def run_map(spec: MapSpec, out_dir, executor, progress=None, chunk: int = CHUNK,
            snapshot: bool = True) -> MapResult:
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
    snapshot : bool
        Resume the cells from their group's shared pre-contact motion (the same table;
        :mod:`momsafe_cli.maps.snapshot`); False runs every cell from the start.
    """
    out = guard_not_raw(out_dir)
    started = time.perf_counter()
    tasks = chunks(spec, chunk)
    d = spec.to_dict()

    def done(i, outcome):
        if progress is not None:
            progress(len(tasks[i][2]))

    results = executor.map(map_chunk, [(d, s, cells, None, snapshot) for s, _i, cells in tasks],
                           done)
    rows = []
    for (s, _i, cells), res in zip(tasks, results):
        if res.ok:
            rows.append(res.value)
        else:  # the whole task failed (e.g. a worker died): its cells say why
            rows.append([{"strategy": s, **c, **failed_row(res.error)} for c in cells])
    summary = write_map(d, rows, out)
    files = [out / MAP_CSV, out / MAP_H5, out / MAP_PDF]
    return MapResult(out, summary, time.perf_counter() - started, files)
