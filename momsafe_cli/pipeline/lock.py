"""One ``momsafe run`` at a time per output folder: ``OUT/.momsafe/lock``.

Two runs on one folder would both plan before either stamps anything, so both would redo all
the work (and race on every output).  The run holds an exclusive lock on the file for its whole
duration and writes its PID, host and start time into it; a second run waits, saying who holds
it, or with ``wait=False`` stops at once (:class:`~momsafe_cli.errors.RunLockedError`).

The lock is ``flock`` on the open file, so it ends with the holder's process, however that
dies: a record left by a dead PID is simply taken over.  The file itself is never removed (a
waiting run may already have it open).  Where ``fcntl`` or ``flock`` is missing (Windows, some
network file systems) the file is created exclusively instead and removed at the end, and a
record naming a dead PID on this host is taken over.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import socket
import time
from datetime import UTC, datetime
from pathlib import Path

from momsafe_cli.atomic import is_disk_full
from momsafe_cli.errors import DiskFullError, OutputError, RunLockedError

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None  # type: ignore[assignment]

log = logging.getLogger(__name__)

#: errno of flock on a file system without it (some network file systems).
_NO_FLOCK = {errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOTSUP}

LOCK_FILE = Path(".momsafe") / "lock"


def _me() -> dict:
    return {"pid": os.getpid(), "host": socket.gethostname(),
            "started": datetime.now(UTC).isoformat(timespec="seconds")}


def describe(holder: dict | None) -> str:
    """``PID 123 on host, started 2026-01-01T10:00:00+00:00`` (or that nobody is named)."""
    if not holder:
        return "another momsafe run"
    return (f"momsafe run PID {holder.get('pid')} on {holder.get('host')}, started "
            f"{holder.get('started')}")


def read_holder(path) -> dict | None:
    """The record in a lock file (None when empty or unreadable)."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8") or "null")
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def _pid_alive(pid) -> bool:
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError, TypeError, OverflowError):
        return True  # someone else's process, or a record we cannot judge: assume alive
    return True


def _try_flock(fd: int) -> bool | None:
    """True: locked; False: held by another process; None: this file system has no flock."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    except OSError as exc:
        if exc.errno in _NO_FLOCK:
            return None
        raise
    return True


def _try_exclusive(path: Path) -> int | None:
    """Without flock: create the lock file exclusively (with our record at once), taking over
    a dead PID's record on this host."""
    for _ in range(2):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o666)
            _write_record(fd, _me())
            return fd
        except FileExistsError:
            holder = read_holder(path)
            if not (holder and holder.get("host") == socket.gethostname()
                    and not _pid_alive(holder.get("pid"))):
                return None
            log.info("taking over the lock of %s (no longer running)", describe(holder))
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
    return None


def _write_record(fd: int, record: dict | None) -> None:
    """Replace the lock file's record (informational: the lock holds without it, e.g. on a
    full disk)."""
    with contextlib.suppress(OSError):
        os.ftruncate(fd, 0)
        if record is not None:
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, json.dumps(record).encode())


@contextlib.contextmanager
def run_lock(out_dir, wait: bool = True, poll: float = 0.25):
    """Hold the lock of output folder ``out_dir`` for the ``with`` block.

    Parameters
    ----------
    out_dir : path-like
        The run's output folder (created if needed).
    wait : bool
        Wait for a run holding the lock (saying so once, as a warning); False raises
        :class:`RunLockedError` at once.
    poll : float
        Seconds between attempts while waiting [s].
    """
    path = Path(out_dir) / LOCK_FILE
    use_flock = fcntl is not None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666) if use_flock else None
    except OSError as exc:
        if is_disk_full(exc):
            raise DiskFullError("no space left on device", path=path) from None
        raise OutputError(f"cannot create the run's lock file: {exc.strerror}",
                          path=path) from None
    announced = False
    try:
        while True:
            if use_flock:
                assert fd is not None
                got = _try_flock(fd)
                if got:
                    break
                if got is None:  # fall back to the exclusive file (best effort)
                    use_flock = False
                    os.close(fd)
                    fd = None
                    if read_holder(path) is None:  # the empty file just opened
                        with contextlib.suppress(FileNotFoundError):
                            path.unlink()
            if not use_flock:
                fd = _try_exclusive(path)
                if fd is not None:
                    break
            holder = read_holder(path)
            if not wait:
                raise RunLockedError(f"in use by {describe(holder)}; wait for it to finish "
                                     "(or run without --no-wait to wait)", path=out_dir)
            if not announced:
                log.warning("%s: in use by %s; waiting for it to finish (--no-wait: stop "
                            "instead)", out_dir, describe(holder))
                announced = True
            time.sleep(poll)
        assert fd is not None  # the loop ends holding the lock
        previous = read_holder(path)
        if previous and use_flock:
            log.info("taking over the lock of %s (no longer running)", describe(previous))
        _write_record(fd, _me())
        try:
            yield
        finally:
            _write_record(fd, None)  # released: nobody named
            if not use_flock:
                with contextlib.suppress(OSError):
                    path.unlink()
    finally:
        if fd is not None:
            os.close(fd)  # releases the flock
