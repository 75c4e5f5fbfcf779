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

#: Most characters of a user's value an error message quotes (:func:`quote`).
QUOTE_LIMIT = 60
#: Most characters of an error's message (:meth:`MomsafeError.__str__`): what a value quoted
#: without :func:`quote` (or an error of another library inside it) cannot take beyond.
MESSAGE_LIMIT = 600


def shorten(text: str, limit: int = MESSAGE_LIMIT) -> str:
    """``text`` if at most ``limit`` characters, else its start and end around
    ``... [N characters left out] ...`` (the end says what to do, the start what went wrong)."""
    if len(text) <= limit:
        return text
    tail = limit // 4
    head = limit - tail
    return f"{text[:head]} ... [{len(text) - head - tail} characters left out] ... {text[-tail:]}"


def quote(value, limit: int = QUOTE_LIMIT) -> str:
    """A user's value as an error message quotes it: ``repr(value)``, or, when longer than
    ``limit`` characters, the repr of its first ones and its length (``'xxxx...' (1048576
    characters)``): a 1 MB value must not make a 1 MB "one-line" error."""
    text = repr(value)
    if len(text) <= limit:
        return text
    size = f"{len(value)} characters" if isinstance(value, str) else f"{len(text)} characters " \
        "as written"
    if isinstance(value, str):
        return f"{value[:limit]!r}... ({size})"
    return f"{text[:limit]}... ({size})"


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
        message = shorten(self.message)
        return f"{prefix}: {message}" if prefix else message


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
        raise ParameterError(f"{what} must be finite and > 0 [{unit}], got {quote(value)}")
    return float(value)
