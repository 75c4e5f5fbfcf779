"""The fit stage: the 5-element tissue model per subject, with uncertainty (``momsafe fit``).

Reads a subject folder, a raw tree or a store and writes ``<out_dir>/<name>/fit.json`` per
subject, atomically.  The stage never modifies what it reads (a store stays the ingest
stage's output; the fits are their own files).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import h5py

from momsafe_cli.atomic import guard_not_raw, write_text_atomic
from momsafe_cli.errors import InputError, MomsafeError, quote
from momsafe_cli.layout import FIT_NAME, FITS_DIR
from momsafe_cli.owned import refuse_foreign
from momsafe_cli.rawdata import is_store, subject_dirs
from momsafe_cli.stages.common import StageReport, read_subjects
from momsafe_cli.store import read_store
from momsafe_cli.tissue.fit import MODELS, fit_subject
from momsafe_cli.wording import counted

#: Default fits directory for a raw source (a store's fits go next to it: <dir>/fits).
DEFAULT_FITS = Path("out") / FITS_DIR

log = logging.getLogger(__name__)


def default_fits_dir(path) -> Path:
    """``<dir>/fits`` beside a store, ``out/fits`` for raw data."""
    if is_store(path):
        return Path(path).parent / FITS_DIR
    return DEFAULT_FITS


def _store_subject(store, subject: str):
    """Subject ``subject`` of a store (by subject_id, the name of its outputs)."""
    try:
        with h5py.File(store, "r") as h5:
            held = "subjects" in h5 and subject in h5["subjects"]
    except OSError:
        held = True  # not an HDF5 file: read_store says what is wrong with it
    if not held:
        raise InputError(f"subject {subject} is not in the store", path=store)
    return read_store(store, [subject])


def fit(source, out_dir=None, *, subject: str | None = None, model: str = "ode",
        n_bootstrap: int = 0, bootstrap_method: str = "blocks", seed: int = 0,
        max_nfev: int | None = None, decimate: int = 1, write: bool = True,
        progress=None, force: bool | None = None) -> StageReport:
    """Fit every subject of ``source`` and write ``<out_dir>/<name>/fit.json``.

    Parameters
    ----------
    source : path-like
        A subject folder, a raw tree or a store from the ingest stage.
    out_dir : path-like, optional
        Output directory (default: :func:`default_fits_dir`).
    subject : str, optional
        Fit only the subject of this subject_id (a store only).  Fits are named by subject_id
        (``<out_dir>/<subject_id>/fit.json``), whatever folder the subject came from.
    model, n_bootstrap, bootstrap_method, seed, max_nfev, decimate
        See :func:`momsafe_cli.tissue.fit.fit_subject` (``n_bootstrap`` [-], ``decimate`` [-]).
    write : bool
        Write fit.json files.
    force : bool or None
        Replace a fit.json momsafe did not write (False: refuse it before fitting,
        :func:`momsafe_cli.owned.refuse_foreign`); None: the caller knows its outputs (the
        pipeline runner, by its stamps).
    progress : callable, optional
        Wraps the subject iterable (e.g. a progress bar).

    Returns
    -------
    StageReport
        ``results`` holds one FitResult per fitted subject; ``failures`` the subjects that could
        not be read or fitted.
    """
    if model not in MODELS:
        raise InputError(f"unknown model {quote(model)} (known: {', '.join(MODELS)})")
    out_dir = Path(out_dir) if out_dir is not None else default_fits_dir(source)
    if write:
        guard_not_raw(out_dir)
    failures: list = []
    if subject is not None:
        if not is_store(source):
            raise InputError("selecting a subject needs a store", path=source)
        subjects = _store_subject(source, subject)
    elif is_store(source):
        subjects = read_store(source)
    else:
        subjects, failures = read_subjects(subject_dirs(source))
    if write and force is not None:
        refuse_foreign([out_dir / s.subject_id / FIT_NAME for s in subjects], force)
    report = StageReport(failures=list(failures))
    log.info("read %s from %s%s; fitting model %s with %s", counted(len(subjects), "subject"),
             source,
             f" ({len(failures)} unreadable)" if failures else "", model,
             f"{counted(n_bootstrap, 'bootstrap refit')} ({bootstrap_method})" if n_bootstrap
             else "ESS-corrected Jacobian CIs")
    iterable = progress(subjects) if progress is not None else subjects
    for s in iterable:
        started = time.perf_counter()
        try:
            res = fit_subject(s, model, n_bootstrap=n_bootstrap, bootstrap_method=bootstrap_method,
                              seed=seed, max_nfev=max_nfev, decimate=decimate)
        except MomsafeError as exc:
            log.info("fit of %s failed after %.2f s: %s", s.subject_id,
                     time.perf_counter() - started, exc)
            report.failures.append((s.subject_id, exc))
            continue
        report.subjects.append(s)
        report.results.append(res)
        target = out_dir / s.subject_id / FIT_NAME
        if write:
            write_text_atomic(target, res.to_json())
            report.written.append(target)
        log.info("fitted %s (%s): R^2 %.5f, RMSE %.4g N, %s in %.2f s%s",
                 s.subject_id, counted(res.n_trials, "trial"), res.r2, res.rmse_N,
                 counted(len(res.warnings), "warning"),
                 time.perf_counter() - started, f"; wrote {target}" if write else "")
    report.status = "written" if write else "fitted"
    return report


def fit_task(store: str, subject: str, fits_dir: str, model: str, n_bootstrap: int,
             seed: int) -> dict:
    """One pipeline fit item: subject ``subject`` (its subject_id); raises if it fails."""
    report = fit(store, fits_dir, subject=subject, model=model, n_bootstrap=n_bootstrap,
                 seed=seed)
    report.raise_for_failures("fit")
    doc = report.results[0].to_dict()
    return {"rmse_N": doc["rmse_N"], "warnings": len(doc["warnings"])}
