"""Whether a file at an output path is momsafe's: no command replaces a file it did not write.

The pipeline runner knows its files by its stamps and claims
(:meth:`momsafe_cli.pipeline.cache.Cache.owned`).  A command that writes files of its own
(``simulate -o`` and ``--plot``, ``fit --out-dir``, ``map --out-dir``, ``report``) knows them
by the mark each carries (:func:`has_mark`); a file without it is refused in one line naming
it, unless ``--force`` takes it over.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from momsafe_cli.errors import InputError

_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
#: What the CSV files momsafe writes begin with: the report's summary (its first data row)
#: and a map's table (its header).
_CSV_MARKS = ("section,subject,case,quantity,value,unit,bound,passed\ncover,,,momsafe_version,",
              "strategy,")
_MAP_COLUMNS = ",outcome,safe,delivered_over_L_index,"


def has_mark(path) -> bool:
    """True if the file at ``path`` is one momsafe writes: an HDF5 file or a JSON object whose
    ``format`` is momsafe's (``momsafe-run/1``, ``momsafe-store``, ``momsafe-tissue-fit``,
    ``momsafe-map/1``, ``momsafe-report/1``), a PDF made by momsafe (``/Creator (momsafe``),
    a CSV with the header of a report's summary or a map's table, or a figure of ``simulate
    --plot`` (a PNG whose ``Software`` text is momsafe's, an SVG whose creator is)."""
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(8)
            if head == _HDF5_MAGIC:
                return _hdf5_format(p).startswith("momsafe")
            data = head + fh.read()
    except OSError:
        return False
    suffix = p.suffix.lower()
    if suffix == ".pdf":
        return data.startswith(b"%PDF") and b"/Creator (momsafe" in data
    if suffix == ".png":
        return data.startswith(b"\x89PNG") and b"tEXtSoftware\x00momsafe" in data[:4096]
    text = data.decode("utf-8", errors="replace")
    if suffix == ".svg":
        return "<dc:title>momsafe " in text[:4096]
    if suffix == ".json":
        try:
            doc = json.loads(text)
        except ValueError:
            return False
        return isinstance(doc, dict) and str(doc.get("format", "")).startswith("momsafe")
    if suffix == ".csv":
        first = text.split("\n", 1)[0]
        return text.startswith(_CSV_MARKS[0]) or (first.startswith(_CSV_MARKS[1])
                                                    and _MAP_COLUMNS in first + ",")
    return False


def _hdf5_format(path: Path) -> str:
    import h5py  # heavy: only for an HDF5 file already there

    try:
        with h5py.File(path, "r") as h5:
            return str(h5.attrs.get("format", ""))
    except (OSError, ValueError, TypeError):
        return ""


def refuse_foreign(paths, force: bool = False) -> None:
    """Refuse to replace a file at one of ``paths`` that momsafe did not write (no mark of its
    own, :func:`has_mark`), unless ``force``: one line naming the first, and ``--force``."""
    if force:
        return
    found = [Path(p) for p in paths if os.path.lexists(p) and not has_mark(p)]
    if found:
        more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
        raise InputError(f"exists and momsafe did not write it{more}; refusing to replace it: "
                         "move it away, choose another output, or --force to take it over",
                         path=found[0])
