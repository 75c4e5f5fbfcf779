"""The project's exception hierarchy.

Every error a user can cause derives from :class:`MomsafeError`; the CLI turns it into one
line on stderr and the exit code in :attr:`MomsafeError.exit_code`, never a traceback.
Each class also subclasses the matching built-in so library callers can catch either
(``except ValueError`` keeps working), as python-control does.
"""

from __future__ import annotations

import errno
import math
import numbers


class MomsafeError(Exception):
    """Base class of all momsafe errors."""

    exit_code = 1

    def __init__(self, message: str, *, path=None, line: int | None = None,
                 column: str | int | None = None):
        self.message = message
        self.path = None if path is None else str(path)
        self.line = line
        self.column = column
        super().__init__(self.__str__())

    def __str__(self) -> str:
        where = []
        if self.path is not None:
            loc = self.path
            if self.line is not None:
                loc += f":{self.line}"
            where.append(loc)
        if self.column is not None:
            where.append(f"column {self.column}")
        prefix = ", ".join(where)
        return f"{prefix}: {self.message}" if prefix else self.message


class InputError(MomsafeError, ValueError):
    """Bad input data or options (a file, a value, a parameter). Exit code 2."""

    exit_code = 2


class IngestError(InputError):
    """A raw log or subject description that cannot be read or fails validation."""


class ConfigError(InputError):
    """A malformed configuration: subject.toml, fit.json, pipeline file, CLI option."""


class ParameterError(InputError):
    """A non-physical model parameter (negative mass, zero gain, L_index <= 0, ...)."""


class URDFError(ParameterError):
    """A robot description (URDF) that cannot be read or is not a supported serial chain:
    names the file, the line and the element (``joint 'elbow'``) and says why."""


class FitError(MomsafeError, RuntimeError):
    """The optimiser failed or did not converge; carries the optimiser's message."""

    exit_code = 3


class SimulationError(MomsafeError, RuntimeError):
    """The closed-loop simulation diverged or could not be run; names the time."""

    exit_code = 3


class StageMissingError(InputError):
    """A directory lacks the output of a stage that must run first (names the stage)."""


class OutputError(MomsafeError, OSError):
    """An output that cannot be written where it was asked to go. Exit code 1."""

    exit_code = 1


class DiskFullError(OutputError):
    """No space left on the device (or over quota) while writing an output.

    A run stops at once (every later item would fail the same way) and keeps everything it
    finished; the same command resumes once space is freed.  ``errno`` is ``ENOSPC``.
    """

    def __init__(self, message: str, **where):
        super().__init__(message, **where)
        self.errno = errno.ENOSPC


class RunLockedError(MomsafeError):
    """Another ``momsafe run`` holds the output folder's lock (``--no-wait``). Exit code 1."""

    exit_code = 1


class PipelineFailed(MomsafeError):
    """A batch finished but some subjects or sweep points failed (listed in the message)."""

    exit_code = 1


def positive(value, what: str, unit: str) -> float:
    """``float(value)`` of a parameter that must be a finite number > 0, else a
    :class:`ParameterError` naming ``what`` and its ``unit``."""
    if not (isinstance(value, numbers.Real) and math.isfinite(value) and float(value) > 0):
        raise ParameterError(f"{what} must be finite and > 0 [{unit}], got {value!r}")
    return float(value)
