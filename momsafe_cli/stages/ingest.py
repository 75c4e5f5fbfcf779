"""The ingest stage: validate raw subjects and write the HDF5 store (``momsafe ingest``)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

from momsafe_cli.atomic import guard_not_raw
from momsafe_cli.errors import InputError
from momsafe_cli.rawdata import is_store, subject_dirs
from momsafe_cli.stages.common import StageReport, read_subjects
from momsafe_cli.store import write_store
from momsafe_cli.wording import counted

#: Default store when ``ingest`` gets no output.
DEFAULT_STORE = Path("out") / "store.h5"

log = logging.getLogger(__name__)


def ingest(raw, out=None, *, check: bool = False, overwrite: bool = False) -> StageReport:
    """Validate raw subjects and write them to an HDF5 store.

    Over several subjects a bad one does not stop the others: the good ones are written and the
    failures returned, for the caller to list (the runner keeps going, the CLI exits 2).

    Parameters
    ----------
    raw : path-like or list of path-like
        A subject folder, a raw tree (folder of subject folders), or a list of subject folders
        (the pipeline's selection).
    out : path-like, optional
        Store path (default ``out/store.h5``); never inside the raw data it reads.
    check : bool
        Validate only; write nothing.
    overwrite : bool
        Replace ``out`` even if it is not a momsafe store (the runner, for a store its stamp
        says momsafe wrote, now damaged); see :func:`momsafe_cli.store.write_store`.

    Returns
    -------
    StageReport
        ``status`` is ``"checked"``, ``"written"``, ``"unchanged"`` (store left untouched) or
        ``"nothing to write"``.
    """
    if isinstance(raw, (list, tuple)):
        dirs = [Path(d) for d in raw]
        root = dirs[0].parent if dirs else Path(".")
    else:
        if is_store(raw):
            raise InputError("ingest reads raw data (subject folders), not a store", path=raw)
        dirs, root = subject_dirs(raw), Path(raw)
    started = time.perf_counter()
    subjects, failures = read_subjects(dirs)
    log.info("read %s, %s from %s%s in %.2f s", counted(len(subjects), "subject"),
             counted(sum(len(s.trials) for s in subjects), "trial"), root,
             f" ({len(failures)} rejected)" if failures else "", time.perf_counter() - started)
    report = StageReport(subjects=subjects, failures=failures)
    if check:
        report.status = "checked"
        return report
    if not subjects:
        report.status = "nothing to write"
        return report
    target = Path(out) if out is not None else DEFAULT_STORE
    guard_not_raw(target)
    resolved = target.resolve()
    if any(Path(d).resolve() in resolved.parents for d in [root, *dirs]):
        raise InputError("the store would be written inside the raw data it reads; choose an "
                         "output outside it", path=target)
    started = time.perf_counter()
    report.status = write_store(subjects, target, source=str(root), overwrite=overwrite)
    report.written.append(target)
    log.info("store %s %s in %.2f s", target,
             "left unchanged (same inputs)" if report.status == "unchanged" else "written",
             time.perf_counter() - started)
    return report
