"""Atomic output: write to a temporary file beside the target, then rename.

An interrupted run therefore leaves either the old file or the new one, never half a file.
Writing under the raw-data tree is refused (raw data is read-only for momsafe), and so is
replacing anything that is not a regular file (a device, a FIFO, a folder).

The temporary file is ``.<name>.<8 random characters><suffix>``, the suffix ending in ``.tmp``
(:func:`is_temp_name`); a process killed while writing leaves it behind, and
:func:`remove_temp_files` removes exactly those names.  A write that fails for lack of space is a
:class:`~momsafe_cli.errors.DiskFullError` naming the target, and the target is left as it was.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import os
import re
import stat
from pathlib import Path

from momsafe_cli.errors import DiskFullError, InputError, MomsafeError, OutputError

#: Directory names momsafe never writes into.
PROTECTED_DIRS = ("raw",)

#: errno values that mean the disk (or the user's quota) is full.
DISK_FULL_ERRNOS = frozenset(e for e in (errno.ENOSPC, getattr(errno, "EDQUOT", None)) if e)

#: Targets HDF5 writes (h5py opens the temporary path): built in memory first, see
#: :class:`_StagedHDF5`.
_HDF5_SUFFIXES = (".h5", ".hdf5", ".hdf", ".he5")

_RANDOM = r"[a-z0-9_]{8}"  # ours: 8 hex digits; earlier versions used tempfile's 8 characters
_TEMP_TAIL = rf"\.{_RANDOM}(?:\.[A-Za-z0-9]+)*\.tmp"


def guard_not_raw(path: os.PathLike | str) -> Path:
    """Refuse to write into a ``data/raw`` tree; return the resolved path."""
    p = Path(path).resolve()
    parts = p.parts
    for i in range(len(parts) - 1):
        if parts[i] == "data" and parts[i + 1] in PROTECTED_DIRS:
            raise InputError("refusing to write under data/raw (raw data is read-only)", path=path)
    return p


def is_disk_full(exc: BaseException) -> bool:
    """True if ``exc`` says the disk (or the quota) is full."""
    return isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS


def is_temp_name(name: str, target: str | None = None) -> bool:
    """True if ``name`` is a temporary file :func:`atomic_path` makes (for output ``target``, or
    for any output when ``target`` is None)."""
    head = re.escape(target) if target is not None else ".+"
    return re.fullmatch(rf"\.{head}{_TEMP_TAIL}", name) is not None


def remove_temp_files(folder: os.PathLike[str] | str, targets=None, *,
                      recursive: bool = False) -> int:
    """Remove the temporary files a killed process left in ``folder``; return how many.

    Only regular files named by :func:`is_temp_name` are removed: for the output names in
    ``targets``, or for any output when ``targets`` is None (a folder momsafe owns).
    ``recursive`` also searches the subfolders (symbolic links are not followed).
    """
    names = None if targets is None else set(targets)
    n = 0
    for top, _dirs, files in os.walk(os.fspath(folder)):
        for name in files:
            if not (names is None and is_temp_name(name)
                    or names is not None and any(is_temp_name(name, t) for t in names)):
                continue
            path = os.path.join(top, name)
            with contextlib.suppress(OSError):  # gone meanwhile, or not ours to remove
                if stat.S_ISREG(os.lstat(path).st_mode):
                    os.unlink(path)
                    n += 1
        if not recursive:
            break
    return n


_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a device"),
          (stat.S_ISBLK, "a device"), (stat.S_ISSOCK, "a socket"))


def _check_target(target: Path, path) -> None:
    """Refuse to replace anything but a regular file (``-o /dev/full`` would replace the device
    node; a FIFO would become a file)."""
    try:
        mode = os.stat(target).st_mode
    except FileNotFoundError:
        return
    except OSError as exc:
        raise InputError(f"cannot write output: {exc.strerror}", path=path) from None
    for test, kind in _KINDS:
        if test(mode):
            raise InputError(f"is {kind}, not a regular file; refusing to replace it (give a "
                             "file name)", path=path)


class _StagedHDF5(type(Path())):  # type: ignore[misc]
    """The temporary path of an HDF5 target, which is also an in-memory file.

    HDF5 crashes the process (a segmentation fault) when a write fails for lack of space
    (h5py issue 914).  h5py writes into a file-like object in preference to a path, so
    ``h5py.File(tmp, "w")`` builds the file here, in memory; :func:`atomic_path` then writes
    the bytes with plain writes, where a full disk is a clean ``OSError``.  Anything else that
    opens the path by name writes the temporary file as usual.
    """

    def _memory(self) -> io.BytesIO:
        buf = self.__dict__.get("_buffer")
        if buf is None:
            buf = self.__dict__["_buffer"] = io.BytesIO()
        return buf

    @property
    def staged(self) -> bytes | None:
        """What was written into the object (None: it was not used as a file)."""
        buf = self.__dict__.get("_buffer")
        return None if buf is None else buf.getvalue()

    def read(self, size=-1):
        return self._memory().read(size)

    def readinto(self, b):
        return self._memory().readinto(b)

    def write(self, b):
        return self._memory().write(b)

    def seek(self, offset, whence=io.SEEK_SET):
        return self._memory().seek(offset, whence)

    def tell(self):
        return self._memory().tell()

    def truncate(self, size=None):
        return self._memory().truncate(size)

    def flush(self):
        return None


def _create_temp(target: Path, suffix: str) -> Path:
    """A new empty file ``.<name>.<random><suffix>`` beside ``target`` (mode as ``open()``)."""
    while True:
        tmp = target.parent / f".{target.name}.{os.urandom(4).hex()}{suffix}"
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return tmp
        except FileExistsError:
            continue


@contextlib.contextmanager
def atomic_path(path: os.PathLike | str, suffix: str | None = None, *, allow_raw: bool = False):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On any exception the temporary file is removed and ``path`` is left untouched.  The file
    gets the permissions a plain ``open()`` would give it.  ``suffix`` ends the temporary name
    (``.tmp`` is appended if it does not end so).  ``allow_raw`` lifts the raw-data guard (only
    for ``momsafe synth``, the one producer of raw data).

    Raises
    ------
    InputError
        ``path`` is under data/raw, or exists and is not a regular file.
    DiskFullError
        No space left (or over quota) while writing; ``path`` is unchanged.
    OutputError
        The temporary file cannot be made or renamed (e.g. a read-only file system).
    """
    if not allow_raw:
        guard_not_raw(path)
    # A symbolic link at ``path`` is replaced, not the file it points to (which may lie
    # anywhere: a --force that takes over the link must not overwrite the user's file there).
    target = Path(path).parent.resolve() / Path(path).name
    _check_target(target, path)
    suffix = suffix or ".tmp"
    if not suffix.endswith(".tmp"):
        suffix += ".tmp"
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = _create_temp(target, suffix)
    except OSError as exc:
        if is_disk_full(exc):
            raise DiskFullError("no space left on device", path=path) from None
        raise InputError(f"cannot write output: {exc.strerror}", path=path) from None
    hdf5 = target.suffix.lower() in _HDF5_SUFFIXES or ".h5." in suffix
    yielded = _StagedHDF5(tmp) if hdf5 else tmp
    try:
        yield yielded
        staged = yielded.staged if isinstance(yielded, _StagedHDF5) else None
        if staged is not None:
            with open(tmp, "wb") as fh:
                fh.write(staged)
        os.replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, MomsafeError):
            raise  # e.g. a nested output that already said which file
        if is_disk_full(exc):
            raise DiskFullError("no space left on device", path=path) from None
        if isinstance(exc, OSError) and exc.errno == errno.EROFS:
            raise OutputError("read-only file system", path=path) from None
        raise


def check_writable(path: os.PathLike | str) -> Path:
    """Refuse early what :func:`atomic_path` would refuse at the end of a long computation: an
    output under data/raw, an existing non-regular file, a folder that cannot be made (a file
    in the way) or written.  Creates nothing; returns the resolved path.

    Raises
    ------
    InputError
        As :func:`atomic_path` would for ``path``.
    """
    target = guard_not_raw(path)
    _check_target(target, path)
    parent = target.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent          # the folder atomic_path would create its path from
    if not parent.is_dir():
        raise InputError(f"cannot write output: {os.strerror(errno.ENOTDIR)}", path=path)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"cannot write output: {os.strerror(errno.EACCES)}", path=path)
    return target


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
