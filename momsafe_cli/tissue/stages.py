"""The ingest and fit stages: library entry points behind ``momsafe ingest`` and ``momsafe fit``.

Both accept a subject folder or a raw tree (fit also a store).  Over a tree, a bad subject does
not stop the others: the good ones are processed and written, the failures are returned so the
caller can list them and exit non-zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from momsafe_cli.errors import FitError, InputError, MomsafeError

#: Default store when ``ingest`` gets no ``-o``.
DEFAULT_STORE = Path("out") / "store.h5"
#: Default fits directory for a raw source (a store's fits go next to it: <dir>/fits).
DEFAULT_FITS = Path("out") / "fits"


@dataclass
class StageReport:
    """What a stage did: processed subjects, written files, and per-subject failures."""

    subjects: list = field(default_factory=list)
    failures: list = field(default_factory=list)  # (subject folder or id, MomsafeError)
    written: list = field(default_factory=list)
    status: str = ""
    results: list = field(default_factory=list)

    def failure_lines(self) -> list[str]:
        """One line per failed subject, to list before the summary (none if the only subject
        failed: its own error is then the one line shown)."""
        if len(self.failures) == 1 and not self.subjects:
            return []
        return [str(exc) for _, exc in self.failures]

    def raise_for_failures(self, what: str) -> None:
        """Raise one summarising error if any subject failed (exit 2, or 3 if only fits failed)."""
        if not self.failures:
            return
        if len(self.failures) == 1 and not self.subjects:
            raise self.failures[0][1]
        names = ", ".join(Path(name).name for name, _ in self.failures)
        total = len(self.failures) + len(self.subjects)
        msg = f"{len(self.failures)} of {total} subjects failed to {what}: {names}"
        if all(isinstance(exc, FitError) for _, exc in self.failures):
            raise FitError(msg)
        raise InputError(msg)


def run_ingest(raw, out=None, *, check: bool = False) -> StageReport:
    """Validate raw subjects and write them to an HDF5 store.

    Parameters
    ----------
    raw : path-like
        A subject folder or a raw tree.
    out : path-like, optional
        Store path (default ``out/store.h5``).
    check : bool
        Validate only; write nothing.

    Returns
    -------
    StageReport
        ``status`` is ``"checked"``, ``"written"`` or ``"unchanged"`` (store left untouched).
    """
    from momsafe_cli.rawdata import is_store, scan_subjects
    from momsafe_cli.store import write_store

    if is_store(raw):
        raise InputError("ingest reads raw data (subject folders), not a store", path=raw)
    subjects, failures = scan_subjects(raw)
    report = StageReport(subjects=subjects, failures=failures)
    if check:
        report.status = "checked"
        return report
    if not subjects:
        report.status = "nothing to write"
        return report
    target = Path(out) if out is not None else DEFAULT_STORE
    if Path(raw).resolve() in target.resolve().parents:
        raise InputError("the store would be written inside the raw data it reads; choose an "
                         "output outside it", path=target)
    report.status = write_store(subjects, target, source=str(raw))
    report.written.append(target)
    return report


def default_fits_dir(path) -> Path:
    """``<dir>/fits`` beside a store, ``out/fits`` for raw data."""
    from momsafe_cli.layout import FITS_DIR
    from momsafe_cli.rawdata import is_store

    if is_store(path):
        return Path(path).parent / FITS_DIR
    return DEFAULT_FITS


def run_fit(path, out_dir=None, *, model: str = "ode", n_bootstrap: int = 0,
            bootstrap_method: str = "blocks", seed: int = 0, max_nfev: int | None = None,
            decimate: int = 1, write: bool = True, progress=None) -> StageReport:
    """Fit every subject under ``path`` and write ``<out_dir>/<subject>/fit.json``.

    Parameters
    ----------
    path : path-like
        A subject folder, a raw tree or a store.  For a store the fits are also attached to it.
    out_dir : path-like, optional
        Output directory (default: :func:`default_fits_dir`).
    model, n_bootstrap, bootstrap_method, seed, max_nfev, decimate
        See :func:`momsafe_cli.tissue.fit.fit_subject`.
    write : bool
        Write fit.json files (and into the store).
    progress : callable, optional
        Wraps the subject iterable (e.g. a progress bar).

    Returns
    -------
    StageReport
        ``results`` holds one FitResult per fitted subject.
    """
    from momsafe_cli.atomic import guard_not_raw, write_text_atomic
    from momsafe_cli.layout import FIT_NAME
    from momsafe_cli.rawdata import is_store, scan_subjects
    from momsafe_cli.tissue.fit import MODELS, fit_subject

    if model not in MODELS:
        raise InputError(f"unknown model {model!r} (known: {', '.join(MODELS)})")
    out_dir = Path(out_dir) if out_dir is not None else default_fits_dir(path)
    if write:
        guard_not_raw(out_dir)
    subjects, failures = scan_subjects(path)
    report = StageReport(failures=list(failures))
    texts = {}
    iterable = progress(subjects) if progress is not None else subjects
    for s in iterable:
        try:
            res = fit_subject(s, model, n_bootstrap=n_bootstrap, bootstrap_method=bootstrap_method,
                              seed=seed, max_nfev=max_nfev, decimate=decimate)
        except MomsafeError as exc:
            report.failures.append((s.subject_id, exc))
            continue
        report.subjects.append(s)
        report.results.append(res)
        if write:
            text = res.to_json()
            target = out_dir / s.subject_id / FIT_NAME
            write_text_atomic(target, text)
            report.written.append(target)
            texts[s.subject_id] = text
    if write and texts and is_store(path):
        from momsafe_cli.store import write_fits_to_store

        write_fits_to_store(path, texts)
        report.written.append(Path(path))
    report.status = "written" if write else "fitted"
    return report
