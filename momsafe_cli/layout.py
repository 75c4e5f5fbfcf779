"""Where each stage puts its output inside a run directory (one home for these names).

A run directory (RUN_DIR) is what ``momsafe report`` reads and ``momsafe run`` writes::

    RUN_DIR/store.h5                     ingest: validated trials (HDF5)
    RUN_DIR/fits/<subject>/fit.json      fit: one per subject
    RUN_DIR/criteria.json                criteria: E_index, v_c, L_index and their source
    RUN_DIR/sims/<subject>/<case>.h5     simulate: one closed-loop run per subject and case
    RUN_DIR/sims/<subject>/<case>.json   its JSON summary
    RUN_DIR/sweep/<subject>/chunk_NNNN.json, RUN_DIR/sweep/summary.csv   sweep (optional)
    RUN_DIR/map/chunks/<strategy>/chunk_NNNN.json, RUN_DIR/map/map.{csv,h5,pdf}   map (optional)
    RUN_DIR/pipeline.json                the pipeline's options (written by ``momsafe run``)
    RUN_DIR/failures.json                what failed in that run, shown by the report

A report ``reports/NAME.pdf`` has its numbers beside it in ``NAME.summary.json`` and
``NAME.summary.csv`` (so several reports can share one folder).

A *case* names a strategy variant (``momsafe_cli.sim.config.CASES``): ``adjust``, ``none``,
``no-compensator``, ``safe-stop``, ...
"""

from __future__ import annotations

import json
from pathlib import Path

STORE_NAME = "store.h5"
FITS_DIR = "fits"
FIT_NAME = "fit.json"
CRITERIA_NAME = "criteria.json"
SIMS_DIR = "sims"
SWEEP_DIR = "sweep"
MAP_DIR = "map"
SWEEP_SUMMARY = "summary.csv"
PIPELINE_RECORD = "pipeline.json"
#: Items of the last ``momsafe run`` that failed or were skipped (the report lists them).
FAILURES_RECORD = "failures.json"



def store_path(run_dir) -> Path:
    return Path(run_dir) / STORE_NAME


def fit_path(run_dir, subject: str) -> Path:
    return Path(run_dir) / FITS_DIR / subject / FIT_NAME


def criteria_path(run_dir) -> Path:
    return Path(run_dir) / CRITERIA_NAME


def sim_path(run_dir, subject: str, case: str, suffix: str = ".h5") -> Path:
    return Path(run_dir) / SIMS_DIR / subject / f"{case}{suffix}"


def sweep_summary_path(run_dir) -> Path:
    return Path(run_dir) / SWEEP_DIR / SWEEP_SUMMARY


def report_summary_paths(pdf) -> tuple[Path, Path]:
    """``NAME.summary.json`` and ``NAME.summary.csv`` beside ``NAME.pdf``."""
    pdf = Path(pdf)
    return pdf.with_suffix(".summary.json"), pdf.with_suffix(".summary.csv")


def default_report_path(run_dir) -> Path:
    """Where the report of a run folder goes when no file is named: ``RUN_DIR/<name>.pdf``,
    ``<name>`` the pipeline's (``RUN_DIR/pipeline.json``) or else the folder's own name —
    the same file ``momsafe run`` writes into the folder."""
    run_dir = Path(run_dir)
    try:
        name = json.loads((run_dir / PIPELINE_RECORD).read_text(encoding="utf-8"))["name"]
    except (OSError, ValueError, KeyError, TypeError):
        name = None
    if not isinstance(name, str) or not name.strip() or "/" in name:
        name = run_dir.resolve().name
    return run_dir / f"{name}.pdf"
