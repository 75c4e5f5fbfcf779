"""Atomic output: write to a temporary file beside the target, then rename.

An interrupted run therefore leaves either the old file or the new one, never half a file.
Writing under the raw-data tree is refused (raw data is read-only for momsafe).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from pathlib import Path

from momsafe_cli.errors import InputError

_UMASK = os.umask(0)
os.umask(_UMASK)

#: Directory names momsafe never writes into.
PROTECTED_DIRS = ("raw",)


def guard_not_raw(path: os.PathLike | str) -> Path:
    """Refuse to write into a ``data/raw`` tree; return the resolved path."""
    p = Path(path).resolve()
    parts = p.parts
    for i in range(len(parts) - 1):
        if parts[i] == "data" and parts[i + 1] in PROTECTED_DIRS:
            raise InputError("refusing to write under data/raw (raw data is read-only)", path=path)
    return p


@contextlib.contextmanager
def atomic_path(path: os.PathLike | str, suffix: str | None = None, *, allow_raw: bool = False):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On any exception the temporary file is removed and ``path`` is left untouched.  The file
    gets the permissions a plain ``open()`` would give it.  ``allow_raw`` lifts the raw-data
    guard (only for ``momsafe synth``, the one producer of raw data).
    """
    target = Path(path).resolve() if allow_raw else guard_not_raw(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix or ".tmp",
                                   dir=target.parent)
    except OSError as exc:
        raise InputError(f"cannot write output: {exc.strerror}", path=path) from None
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp creates 0600; give the output the permissions a plain open() would.
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_text_atomic(path: os.PathLike | str, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8); return the final path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes_atomic(path: os.PathLike | str, data: bytes, *, allow_raw: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically; return the final path (see :func:`atomic_path`)."""
    with atomic_path(path, allow_raw=allow_raw) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def sha256_file(path: os.PathLike | str, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()
