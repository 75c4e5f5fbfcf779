"""What a stage that works over subjects reports back (shared by ingest and fit)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from momsafe_cli.errors import FitError, IngestError, InputError
from momsafe_cli.rawdata import SUBJECT_FILE, read_subject_dirs, trial_files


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

    def failures_by_folder(self) -> dict:
        """Failed subject folder name -> error message."""
        return {Path(name).name: str(exc) for name, exc in self.failures}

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


def read_subjects(dirs) -> tuple[list, list]:
    """:func:`momsafe_cli.rawdata.read_subject_dirs`, with a folder that cannot be listed or a
    file that cannot be opened (permissions) rejecting its subject, not stopping them all."""
    readable, failures = [], []
    for d in map(Path, dirs):
        try:
            for p in [d / SUBJECT_FILE, *trial_files(d)]:
                with open(p, "rb"):
                    pass
        except FileNotFoundError:
            readable.append(d)  # the reader says what is missing
        except OSError as exc:
            why = (exc.strerror or str(exc)).lower()
            failures.append((str(d), IngestError(f"cannot read: {why}", path=exc.filename or d)))
        else:
            readable.append(d)
    subjects, more = read_subject_dirs(readable)
    return subjects, failures + more
