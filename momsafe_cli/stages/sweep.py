"""The sweep stage: many closed-loop runs over sweep points, summaries only (pipeline
``[sweep]``), and the merge of their chunks into one CSV."""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import pandas as pd

from momsafe_cli.atomic import atomic_path, write_text_atomic
from momsafe_cli.sim.closed_loop import simulate_batch
from momsafe_cli.sim.inputs import sim_config
from momsafe_cli.sim.result import json_ready
from momsafe_cli.stages.criteria import read_criteria
from momsafe_cli.wording import counted

log = logging.getLogger(__name__)


def sweep_chunk(tissue, criteria_file: str, case: str, scenario: str, dt, points: list,
                out_json: str, tissue_scale: float = 1.0) -> dict:
    """Run a chunk of sweep points (:func:`~momsafe_cli.sim.inputs.sim_config`'s
    ``point``) and write their summaries to one JSON file atomically."""
    started = time.perf_counter()
    criterion, inputs = read_criteria(criteria_file)
    configs = [sim_config(criterion=criterion, tissue=tissue, case=case, scenario=scenario,
                          dt=dt, point=p, body_region=inputs.get("body_region"),
                          tissue_scale=tissue_scale)
               for p in points]
    rows = simulate_batch(configs, workers=1)
    out = []
    for p, r in zip(points, rows):
        row = {k: v for k, v in p.items() if k != "mc_seed"}
        row.update({k: v for k, v in r.items() if k != "diagnostics"})
        row["false_alarm_fraction"] = r["diagnostics"].get("free_motion_false_alarm_fraction")
        out.append(row)
    write_text_atomic(out_json, json.dumps(json_ready(out), sort_keys=True))
    failed = sum(1 for r in out if not r.get("success", True))
    log.info("ran %s of case %s, tissue %s, %d diverged, in %.2f s; wrote %s",
             counted(len(out), "point"), case, tissue or "table1", failed,
             time.perf_counter() - started, out_json)
    return {"points": len(out), "failed": failed}


def merge_sweep(chunks: list, out_csv: str) -> dict:
    """One CSV row per sweep point of every chunk: ``chunks`` is [(subject, chunk file)]."""
    started = time.perf_counter()
    rows = []
    for subject, path in chunks:
        for r in json.loads(Path(path).read_text()):
            li = r.pop("L_index_Ns", None)
            fp = r.pop("final_position_mm", None) or [None, None]
            rows.append({"subject": subject, **r, "L_index_x_Ns": li[0] if li else None,
                         "final_x_mm": fp[0], "final_y_mm": fp[1]})
    frame = pd.DataFrame(rows)
    with atomic_path(out_csv) as tmp:
        frame.to_csv(tmp, index=False, float_format="%.6g")
    log.info("merged %s, %s in %.2f s; wrote %s", counted(len(chunks), "chunk"),
             counted(len(frame), "row"), time.perf_counter() - started, out_csv)
    return {"rows": len(frame)}
