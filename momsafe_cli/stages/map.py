"""The map stage, cells: a robustness map's cells run in chunks (:func:`map_chunk`), each a
task of the executor (local processes or Dask), summaries only, so memory stays flat in the
number of cells (``momsafe map``, pipeline ``[map]``; docs/maps.md).  Joining them into files
is :mod:`momsafe_cli.stages.map_files`, a module of its own so that a change of the figures
reruns no cell.
"""

from __future__ import annotations

import json
import logging
import time

from momsafe_cli.atomic import write_text_atomic
from momsafe_cli.jsonsafe import json_ready
from momsafe_cli.maps.grid import MapSpec, run_cells
from momsafe_cli.wording import counted

log = logging.getLogger(__name__)

#: Cells per task (about 3 s of work at 30 ms a cell).
CHUNK = 100


def map_chunk(spec: dict, strategy: str, cells: list[dict], out_json: str | None = None,
              snapshot: bool = True) -> list:
    """Run one chunk of cells (``spec`` is :meth:`MapSpec.to_dict`, picklable); write its rows
    to ``out_json`` atomically when given; return them.  ``snapshot``: resume the cells from
    their group's pre-contact motion, run once per worker process (the same rows;
    :func:`~momsafe_cli.maps.grid.run_cells`)."""
    started = time.perf_counter()
    rows = json_ready(run_cells(MapSpec.from_dict(spec), strategy, cells, snapshot))
    if out_json is not None:
        write_text_atomic(out_json, json.dumps(rows))
    log.info("map: %s of %s in %.2f s", counted(len(cells), "cell"), strategy,
             time.perf_counter() - started)
    return rows


def chunks(spec: MapSpec, size: int = CHUNK) -> list[tuple[str, int, list[dict]]]:
    """(strategy, first cell, cells) of every task, in order."""
    cells = spec.cells()
    return [(s, i, cells[i:i + size]) for s in spec.strategies
            for i in range(0, len(cells), size)]
