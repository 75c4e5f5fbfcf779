"""Raw compression/force logs: lab exports in, validated trials out (docs/data.md).

Layout of a raw subject (the units of docs/model.md: mm, N, s once read)::

    <raw>/<subject>/subject.toml    subject_id, body_region, [protocol], optional [columns],
                                    [trials.<name>], [sensor], [truth]
    <raw>/<subject>/<trial>.csv     canonical header: time_s,position_mm,force_N
    <raw>/<subject>/<trial>.xlsx    first sheet, read the same way (needs openpyxl)

``[columns]`` describes a lab's own export instead: header names in any language or 0-based
indices, units (from ``*_unit``, a units row under the header such as ``(s),(mm),(N)``, or units in
the header names such as ``Force (N)``), the text encoding, the delimiter, a decimal comma and the
sign conventions.  ``position`` is the impactor position along the compression axis, increasing
into the tissue, zero at skin contact unless ``[protocol] contact_position_mm`` says otherwise.

Preprocessing (docs/model.md §1.1): compression δ = position − contact_position [mm]; the sensor
bias is the mean force over the pre-contact samples (δ <= 0 before first contact) and is
subtracted, unless ``[protocol] tared = true`` (the force channel was zeroed before the test, and
the trial may start in contact).  Each trial is then checked against what subject.toml declares
(sampling rate, ramp velocity, depth, compressive force), so that a unit or sign mistake is an
error naming both values rather than a fit of nonsense.

Every problem raises :class:`~momsafe_cli.errors.IngestError` (a trial) or
:class:`~momsafe_cli.errors.ConfigError` (a subject.toml) naming the file, and the line and column
where there is one.  Nothing here writes files.
"""

from __future__ import annotations

import codecs
import csv
import difflib
import hashlib
import io
import math
import re
import tomllib
import unicodedata
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from momsafe_cli.criteria import ISO_TS_15066_BODY_MODEL
from momsafe_cli.errors import ConfigError, IngestError, InputError, MomsafeError
from momsafe_cli.store import Subject, Trial, is_store, read_store
from momsafe_cli.tissue.model import PARAM_NAMES

SUBJECT_FILE = "subject.toml"
#: Trial file suffixes (lower case) and the reader of each.
TRIAL_SUFFIXES = (".csv", ".xlsx")

QUANTITIES = ("time", "position", "force")
#: Canonical column names.
CANONICAL_COLUMNS = {"time": "time_s", "position": "position_mm", "force": "force_N"}
#: Accepted units -> factor to the canonical unit (s, mm, N).
UNITS = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "min": 60.0},
    "position": {"mm": 1.0, "m": 1e3, "cm": 10.0, "um": 1e-3},
    "force": {"N": 1.0, "kN": 1e3, "mN": 1e-3},
}
#: Other spellings of those units met in exports (micro sign, Greek mu, "sec").
UNIT_ALIASES = {"µs": "us", "μs": "us", "sec": "s", "msec": "ms", "µm": "um", "μm": "um"}
DEFAULT_UNITS = {"time": "s", "position": "mm", "force": "N"}
#: Magnitudes no compression log can hold (a wrong unit or a corrupted cell): a day [s],
#: 10 m [mm], 100 kN [N].
PLAUSIBLE_LIMITS = {"time": 86_400.0, "position": 10_000.0, "force": 100_000.0}

#: Minimum number of pre-contact samples needed to estimate the sensor bias.
MIN_PRECONTACT_SAMPLES = 10
#: Minimum number of samples in a trial.
MIN_SAMPLES = 2 * MIN_PRECONTACT_SAMPLES
#: Relative mismatch between a measured sampling rate, ramp velocity or depth and the declared
#: one beyond which a trial is rejected (a wrong unit is a factor of 10 or more).
PLAUSIBILITY_TOLERANCE = 0.2
#: A sampling interval this many times the median one is a gap (missing data, joined files);
#: a machine that logs the hold more slowly than the ramp stays well below it.
MAX_GAP_FACTOR = 100.0
#: The ramp velocity is measured between these fractions of the peak compression.
RAMP_LEVELS = (0.2, 0.8)
#: The hold ends (retraction starts) when δ drops this fraction below the hold's level for good.
HOLD_DROP_FRACTION = 0.01
#: A drop of δ by more than this fraction of its peak is a retraction, never the settling of an
#: overshoot or creep: the hold is searched among the samples above it (:func:`find_hold`).
RETRACT_FRACTION = 0.1
#: Share of the time above the retraction level δ must spend within HOLD_DROP_FRACTION of its
#: median there for the trial to count as having a hold (a load-unload test spends about 20 %).
HOLD_SHARE = 0.5
#: A measured hold shorter than this fraction of a declared ``[protocol] hold_s`` is an error.
HOLD_SHORT_FRACTION = 1.0 - PLAUSIBILITY_TOLERANCE
#: Samples either side of the running median against which glitches are measured (a run of up
#: to this many bad samples is still found).
GLITCH_HALF_WINDOW = 3
#: A position sample departing from the running median by more than this many ramp steps
#: (velocity_mm_s times the sampling interval), and by more than GLITCH_DEPTH_FRACTION of the
#: depth, is a jump the machine cannot make within one sample.  A monotone motion, however
#: fast, departs by nothing; a turning point by about one step.
GLITCH_STEPS = 5.0
GLITCH_DEPTH_FRACTION = 0.02
#: A force sample departing from the running median by more than this multiple of the trial's
#: force range (that of the running median) is a spike, not a measurement (clean traces depart
#: by at most 0.05 of it, the peak of a ramp included).
FORCE_SPIKE_FACTOR = 3.0

#: Keys of [protocol] (and of each [trials.<name>] table): type and whether they must be > 0.
PROTOCOL_KEYS = {
    "velocity_mm_s": (float, True),
    "max_compression_mm": (float, True),
    "contact_position_mm": (float, False),
    "hold_s": (float, True),
    "tared": (bool, False),
}
REQUIRED_PROTOCOL_KEYS = ("velocity_mm_s", "max_compression_mm")
#: Keys of a [trials.<name>] table besides the protocol's: file lines (spreadsheet rows) of
#: samples the user has decided to drop (a glitch found by the checks).
TRIAL_ONLY_KEYS = ("drop_rows",)
#: Keys of [sensor] (acquisition metadata; rate_hz is checked against the data).
SENSOR_KEYS = {"rate_hz": True, "noise_N": True, "noise_ar1": False, "bias_N": False}
TOP_KEYS = ("subject_id", "body_region", "protocol", "columns", "trials", "truth", "synthetic",
            "sensor", "notes", "description")
COLUMN_KEYS = ("time", "position", "force", "time_unit", "position_unit", "force_unit",
               "position_sign", "force_sign", "encoding", "delimiter", "decimal", "units_row")
#: Delimiters tried by ``delimiter = "auto"``.
SNIFF_DELIMITERS = (",", ";", "\t")

_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_LINE_BREAK = re.compile(r"\r\n|\r|\n")
# "Force (N)", "Zeit [ms]": a name followed by a bracketed unit
_NAME_UNIT = re.compile(r"^(.*?)\s*[(\[]\s*([^()\[\]]*?)\s*[)\]]$")
_UTF8_BOM = b"\xef\xbb\xbf"


def _delimiter_name(d: str) -> str:
    return "tab" if d == "\t" else repr(d)


def normalise_unit(token: str) -> str:
    """A unit as written in an export (``µm``, ``sec``, ...) in :data:`UNITS` spelling."""
    return UNIT_ALIASES.get(token, token)


@dataclass(frozen=True)
class ColumnMap:
    """How to read a subject's trial files: the ``[columns]`` table of subject.toml.

    Parameters
    ----------
    time, position, force : str or int
        Header name (any language; a unit in brackets after it is allowed) or 0-based index of
        the time, position and force columns.
    time_unit, position_unit, force_unit : str or None
        Units of those columns (see :data:`UNITS`); None: the unit the file states (units row or
        header), else s, mm, N.  A unit given here that contradicts the file is an error.
    position_sign : float
        +1 if the position increases into the tissue, −1 if it decreases [-].
    force_sign : float
        +1 if the load cell reads compression as positive, −1 if as negative [-].
    encoding : str
        ``"auto"`` (UTF-8, with or without a byte-order mark) or a Python codec name.
    delimiter : str
        ``"auto"`` (sniffed among ``,`` ``;`` and tab) or the delimiter character.
    decimal : str
        ``"."`` or ``","`` (a decimal comma; the delimiter cannot then be ``,``).
    units_row : bool or "auto"
        Whether a row of units follows the header (``"auto"``: detected).
    """

    time: str | int = CANONICAL_COLUMNS["time"]
    position: str | int = CANONICAL_COLUMNS["position"]
    force: str | int = CANONICAL_COLUMNS["force"]
    time_unit: str | None = None
    position_unit: str | None = None
    force_unit: str | None = None
    position_sign: float = 1.0
    force_sign: float = 1.0
    encoding: str = "auto"
    delimiter: str = "auto"
    decimal: str = "."
    units_row: bool | str = "auto"

    def factor(self, quantity: str, unit: str | None = None) -> float:
        """Factor converting column ``quantity`` in ``unit`` (default: the declared unit, else
        the canonical one) to the canonical unit (s, mm, N)."""
        return UNITS[quantity][unit or self.declared_unit(quantity) or DEFAULT_UNITS[quantity]]

    def declared_unit(self, quantity: str) -> str | None:
        """The unit given in ``[columns]`` for ``quantity``, or None."""
        return getattr(self, f"{quantity}_unit")


@dataclass
class ParsedTrial:
    """A trial file read into canonical units, before preprocessing.

    Attributes
    ----------
    t : numpy.ndarray
        Time [s], strictly increasing.
    position : numpy.ndarray
        Impactor position, sign applied (increasing into the tissue) [mm].
    force : numpy.ndarray
        Raw force, sign applied (compression positive), bias included [N].
    lines : numpy.ndarray of int
        1-based file line (spreadsheet row) of each sample.
    detected : dict
        ``encoding``, ``delimiter``, ``decimal``, ``units_row`` (line or None), ``columns``
        (header name per quantity) and ``units`` (unit and where it came from, per quantity).
    """

    t: np.ndarray
    position: np.ndarray
    force: np.ndarray
    lines: np.ndarray
    detected: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- subject.toml

def _typed(value, kind, path, name: str, positive: bool = False):
    """``value`` checked as a ``kind`` (float: finite number; > 0 if ``positive``)."""
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"'{name}' must be a number, got {value!r}", path=path)
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"'{name}' must be finite, got {value!r}", path=path)
        if positive and value <= 0:
            raise ConfigError(f"'{name}' must be > 0, got {value:g}", path=path)
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"'{name}' must be true or false, got {value!r}", path=path)
        return value
    if not isinstance(value, kind):
        raise ConfigError(f"'{name}' must be a {kind.__name__}, got {value!r}", path=path)
    return value


def _require(table: dict, key: str, kind, path, where: str = "", positive: bool = False):
    if key not in table:
        raise ConfigError(f"missing key '{where}{key}'", path=path)
    return _typed(table[key], kind, path, where + key, positive)


def _reject_unknown(table: dict, known, path, where: str = "") -> None:
    """ConfigError for the first key of ``table`` not in ``known`` (with a close match)."""
    for key in table:
        if key not in known:
            close = difflib.get_close_matches(str(key), list(known), n=1)
            hint = f"did you mean '{close[0]}'? " if close else ""
            raise ConfigError(f"unknown key '{where}{key}' ({hint}known: "
                              f"{', '.join(sorted(known))})", path=path)


def _protocol_table(table, path, where: str, required) -> dict:
    """Validated protocol keys of ``table`` (``[protocol]`` or a ``[trials.<name>]``)."""
    if not isinstance(table, dict):
        raise ConfigError(f"'{where.rstrip('.')}' must be a table", path=path)
    unknown = [k for k in table if k not in PROTOCOL_KEYS]
    missing = [k for k in required if k not in table]
    if missing:
        also = f" (and unknown key '{where}{unknown[0]}': misspelt?)" if unknown else ""
        raise ConfigError(f"missing key '{where}{missing[0]}'{also}", path=path)
    if "drop_rows" in table:  # reached only from [protocol]: a [trials.<name>] pops it first
        raise ConfigError(f"'{where}drop_rows': drop_rows belongs in the table of the trial "
                          "whose rows it names, [trials.<name>]", path=path)
    known = list(PROTOCOL_KEYS) + (list(TRIAL_ONLY_KEYS) if where.startswith("trials.") else [])
    _reject_unknown(table, known, path, where)
    out = {}
    for key in required:
        kind, positive = PROTOCOL_KEYS[key]
        out[key] = _require(table, key, kind, path, where, positive)
    for key, value in table.items():
        if key not in out:
            kind, positive = PROTOCOL_KEYS[key]
            out[key] = _typed(value, kind, path, where + key, positive)
    return out


def _column_map(cols_in, path) -> ColumnMap:
    if not isinstance(cols_in, dict):
        raise ConfigError("'columns' must be a table", path=path)
    _reject_unknown(cols_in, COLUMN_KEYS, path, "columns.")
    kwargs: dict = {}
    for key, value in cols_in.items():
        name = f"columns.{key}"
        if key in QUANTITIES:
            if isinstance(value, bool) or not isinstance(value, (str, int)) or value == "" \
                    or (isinstance(value, int) and value < 0):
                raise ConfigError(f"'{name}' must be a header name or a 0-based column index, "
                                  f"got {value!r}", path=path)
            kwargs[key] = value.strip() if isinstance(value, str) else value
        elif key.endswith("_unit"):
            quantity = key[:-5]
            unit = normalise_unit(value) if isinstance(value, str) else value
            if unit not in UNITS[quantity]:
                raise ConfigError(f"unknown {quantity} unit {value!r} in '{name}' "
                                  f"(known: {', '.join(UNITS[quantity])})", path=path)
            kwargs[key] = unit
        elif key.endswith("_sign"):
            if isinstance(value, bool) or value not in (1, -1):
                raise ConfigError(f"'{name}' must be 1 or -1", path=path)
            kwargs[key] = float(value)
        elif key == "encoding":
            if not isinstance(value, str) or not value:
                raise ConfigError(f"'{name}' must be \"auto\" or a text encoding", path=path)
            if value != "auto":
                try:
                    codecs.lookup(value)
                except LookupError:
                    raise ConfigError(f"unknown encoding {value!r} in '{name}' (e.g. \"gbk\", "
                                      "\"latin-1\", \"cp1252\", \"utf-16\")", path=path) from None
            kwargs[key] = value
        elif key == "delimiter":
            value = "\t" if value == "tab" else value
            if not isinstance(value, str) or not (value == "auto" or (
                    len(value) == 1 and not value.isalnum() and value not in "\"\r\n. ")):
                raise ConfigError(f"'{name}' must be \"auto\" or one character such as \",\", "
                                  f"\";\" or \"\\t\", got {value!r}", path=path)
            kwargs[key] = value
        elif key == "decimal":
            if value not in (".", ","):
                raise ConfigError(f"'{name}' must be \".\" or \",\", got {value!r}", path=path)
            kwargs[key] = value
        else:  # units_row
            if value not in (True, False, "auto"):
                raise ConfigError(f"'{name}' must be true, false or \"auto\", got {value!r}",
                                  path=path)
            kwargs[key] = value
    columns = ColumnMap(**kwargs)
    if columns.decimal == "," and columns.delimiter == ",":
        raise ConfigError("'columns.decimal' is \",\": the delimiter cannot be \",\" too",
                          path=path)
    picked = [getattr(columns, q) for q in QUANTITIES]
    if len(set(picked)) < 3:
        raise ConfigError("time, position and force must be different columns", path=path)
    return columns


def parse_subject_toml(text: str, path="subject.toml") -> dict:
    """Parse and validate the text of a subject.toml.

    Parameters
    ----------
    text : str
        File contents (a leading byte-order mark is ignored).
    path : path-like
        Used in error messages only.

    Returns
    -------
    dict
        ``subject_id``, ``body_region``, ``protocol`` (dict: ``velocity_mm_s`` [mm/s],
        ``max_compression_mm`` [mm], ``contact_position_mm`` [mm], optional ``hold_s`` [s] and
        ``tared``), ``columns`` (:class:`ColumnMap`), ``trials`` (trial name -> protocol
        overrides), ``sensor`` (dict, ``rate_hz`` [Hz] ...), ``truth`` (dict or None),
        ``synthetic`` (bool).

    Raises
    ------
    ConfigError
        Malformed TOML, missing, unknown or ill-typed keys, unknown units or body region.
    """
    try:
        doc = tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"malformed TOML: {exc}", path=path) from None
    _reject_unknown(doc, TOP_KEYS, path)
    subject_id = _require(doc, "subject_id", str, path)
    if not _SAFE_NAME.match(subject_id):
        raise ConfigError(f"subject_id {subject_id!r} must be letters, digits, '_', '-', '.'",
                          path=path)
    body_region = _require(doc, "body_region", str, path)
    if body_region not in ISO_TS_15066_BODY_MODEL:
        raise ConfigError(f"unknown body_region {body_region!r} (known: "
                          f"{', '.join(ISO_TS_15066_BODY_MODEL)})", path=path)
    protocol = {"velocity_mm_s": None, "max_compression_mm": None, "contact_position_mm": 0.0}
    protocol.update(_protocol_table(_require(doc, "protocol", dict, path), path, "protocol.",
                                    REQUIRED_PROTOCOL_KEYS))

    trials_in = doc.get("trials", {})
    if not isinstance(trials_in, dict):
        raise ConfigError("'trials' must be a table of [trials.<name>] tables", path=path)
    drop_rows = {}  # the TRIAL_ONLY_KEYS, kept apart from the trial's protocol
    for name, table in list(trials_in.items()):
        if isinstance(table, dict) and "drop_rows" in table:
            table = dict(table)
            drop_rows[name] = _drop_rows(table.pop("drop_rows"), path, f"trials.{name}.drop_rows")
            trials_in[name] = table
    trials = {name: _protocol_table(table, path, f"trials.{name}.", ())
              for name, table in trials_in.items()}

    sensor_in = doc.get("sensor", {})
    if not isinstance(sensor_in, dict):
        raise ConfigError("'sensor' must be a table", path=path)
    _reject_unknown(sensor_in, SENSOR_KEYS, path, "sensor.")
    sensor = {key: _typed(value, float, path, f"sensor.{key}", SENSOR_KEYS[key])
              for key, value in sensor_in.items()}

    columns = _column_map(doc.get("columns", {}), path)

    truth = doc.get("truth")
    if truth is not None:
        if not isinstance(truth, dict):
            raise ConfigError("'truth' must be a table", path=path)
        _reject_unknown(truth, PARAM_NAMES, path, "truth.")
        truth = {n: _require(truth, n, float, path, "truth.", positive=True)
                 for n in PARAM_NAMES}
    synthetic = doc.get("synthetic", False)
    if not isinstance(synthetic, bool):
        raise ConfigError("'synthetic' must be true or false", path=path)
    for key in ("notes", "description"):
        if key in doc and not isinstance(doc[key], str):
            raise ConfigError(f"'{key}' must be a string", path=path)
    return {"subject_id": subject_id, "body_region": body_region, "protocol": protocol,
            "columns": columns, "trials": {k: v for k, v in trials.items() if v},
            "trial_names": sorted(trials), "drop_rows": drop_rows, "sensor": sensor,
            "truth": truth, "synthetic": synthetic}


def _drop_rows(value, path, name: str) -> tuple[int, ...]:
    """``[trials.<name>] drop_rows``: file lines (spreadsheet rows) of samples to drop."""
    if not isinstance(value, list) or not value or any(
            isinstance(v, bool) or not isinstance(v, int) or v < 1 for v in value):
        raise ConfigError(f"'{name}' must be a list of file line numbers (>= 1), as the "
                          f"ingest errors name them, got {str(value)[:60]}", path=path)
    return tuple(sorted(set(value)))


def apply_drop_rows(parsed: ParsedTrial, rows, path) -> ParsedTrial:
    """``parsed`` without the samples on file lines ``rows`` (the user's ``drop_rows``).

    Raises
    ------
    ConfigError
        A line that holds no data row of the file (a misprint would otherwise drop nothing).
    """
    rows = np.asarray(rows, dtype=np.int64)
    hit = np.isin(parsed.lines, rows)
    missing = sorted(set(rows.tolist()) - set(parsed.lines[hit].tolist()))
    if missing:
        raise ConfigError(f"drop_rows: line {missing[0]} is not a data row of "
                          f"{Path(path).name}", path=path)
    keep = ~hit
    detected = {**parsed.detected, "dropped_rows": rows.tolist()}
    return ParsedTrial(parsed.t[keep], parsed.position[keep], parsed.force[keep],
                       parsed.lines[keep], detected)


# --------------------------------------------------------------------------- text and cells

def _line_of(text, index: int) -> int:
    """1-based line of character (or byte) ``index`` of ``text`` (``\\r``, ``\\n``, ``\\r\\n``)."""
    head = text[:index]
    if isinstance(head, bytes):
        return head.count(b"\n") + head.count(b"\r") - head.count(b"\r\n") + 1
    return head.count("\n") + head.count("\r") - head.count("\r\n") + 1


def guess_encoding(data: bytes) -> str:
    """The likelier legacy encoding of non-UTF-8 bytes: ``"gbk"`` or ``"latin-1"``.

    GBK text is pairs of high bytes (both in the GB2312 range 0xA1–0xFE for common characters);
    Latin-1 text has isolated high bytes between ASCII letters.
    """
    try:
        data.decode("gbk")
    except UnicodeDecodeError:
        return "latin-1"
    i, n = 0, len(data)
    while i < n:
        if data[i] < 0x80:
            i += 1
            continue
        if not (0xA1 <= data[i] <= 0xFE and i + 1 < n and 0xA1 <= data[i + 1] <= 0xFE):
            return "latin-1"
        i += 2
    return "gbk"


def _decode(data: bytes, encoding: str, path) -> tuple[str, str]:
    """(text, encoding used) of a text trial file."""
    if encoding == "auto":
        used = "utf-8-sig" if data.startswith(_UTF8_BOM) else "utf-8"
    else:
        used = encoding
    try:
        text = data.decode(used)
    except UnicodeDecodeError as exc:
        line = _line_of(data, exc.start)
        if encoding == "auto":
            guess = guess_encoding(data)
            raise IngestError(f"not UTF-8 text (byte {exc.start}); if the file is in a legacy "
                              f"encoding, set it in subject.toml [columns], e.g. encoding = "
                              f"\"{guess}\"", path=path, line=line) from None
        raise IngestError(f"not valid {encoding} text (byte {exc.start}); check [columns] "
                          f"encoding", path=path, line=line) from None
    except UnicodeError as exc:  # e.g. a UTF-16 file without its byte-order mark
        raise IngestError(f"cannot decode as {used}: {exc}", path=path) from None
    text = text.removeprefix("\ufeff")
    nul = text.find("\x00")
    if nul >= 0:
        raise IngestError("contains NUL bytes (not a text CSV, or a UTF-16 file: set [columns] "
                          "encoding = \"utf-16\")", path=path, line=_line_of(text, nul))
    return text, "utf-8" if used == "utf-8-sig" else used


#: Whitespace stripped around a cell: ASCII only, so that a non-breaking space or any other
#: Unicode space next to a number is refused (numbers are plain ASCII), not silently removed.
_CELL_SPACE = " \t\f\v"


def _split(line: str, delimiter: str, path=None, lineno: int = 0) -> list[str]:
    """Fields of one CSV line, ASCII-whitespace stripped; quotes are honoured (a field must end
    on its line)."""
    if '"' not in line:
        return [c.strip(_CELL_SPACE) for c in line.split(delimiter)]
    try:
        row = next(csv.reader([line], delimiter=delimiter, strict=True))
    except csv.Error as exc:
        if line.count('"') % 2:
            raise IngestError("unterminated quote (a quoted field must end on its line)",
                              path=path, line=lineno) from None
        raise IngestError(f"malformed CSV: {exc}", path=path, line=lineno) from None
    return [c.strip(_CELL_SPACE) for c in row]


def _sniff_delimiter(lines: list[str], decimal: str) -> str | None:
    """The delimiter among :data:`SNIFF_DELIMITERS` that splits the header and the first data
    lines into the same number (>= 2) of fields; the one giving most fields wins."""
    best, best_n = None, 1
    for d in SNIFF_DELIMITERS:
        if d == decimal:
            continue
        try:
            counts = [len(_split(line, d)) for line in lines]
        except IngestError:
            continue
        n = counts[0]
        if n > best_n and sum(c == n for c in counts) >= 0.8 * len(counts):
            best, best_n = d, n
    return best


def _number(cell, decimal: str) -> float | None:
    """``cell`` as a number, or None.  Plain ASCII decimal notation only: ``1_0``, full-width or
    Arabic-Indic digits, which Python's float() accepts, are not numbers in a lab export."""
    if isinstance(cell, float):
        return cell
    if decimal == ",":
        if "." in cell or cell.count(",") > 1:
            return None
        cell = cell.replace(",", ".")
    if not cell.isascii() or "_" in cell:
        return None
    try:
        return float(cell)
    except ValueError:
        return None


def _unit_like(token: str) -> bool:
    """Whether a bracketed header suffix reads as a unit (short, no digits or spaces), so that
    ``Force (lbf)`` is refused rather than read as newtons while ``Kraft (Kanal 1)`` is a name."""
    return 0 < len(token) <= 6 and not any(ch.isdigit() or ch.isspace() for ch in token)


def _unit_token(cell) -> str | None:
    """The unit a units-row cell states (``(s)``, ``[mm]``, ``N``), or None if it is not one."""
    if not isinstance(cell, str):
        return None
    s = cell.strip()
    bracketed = len(s) >= 2 and s[0] in "([" and s[-1] in ")]"
    if bracketed:
        s = s[1:-1].strip()
    if not s or len(s) > 12 or any(ch.isdigit() for ch in s):
        return None
    if bracketed or any(normalise_unit(s) in UNITS[q] for q in QUANTITIES):
        return s
    return None


# --------------------------------------------------------------------------- trial files

def _read_text_table(data: bytes, path, columns: ColumnMap):
    """(header line, header cells, data rows [(line, cells)], detected) of a CSV trial file."""
    text, encoding = _decode(data, columns.encoding, path)
    lines = _LINE_BREAK.split(text)
    if lines and lines[-1] == "":
        lines.pop()
    body = [i for i, line in enumerate(lines) if line.strip()]
    if not body:
        raise IngestError("empty file", path=path)
    delimiter = columns.delimiter
    first = lines[body[0]].strip()
    if first.lower().startswith("sep=") and len(first) == 5:  # Excel's delimiter line
        delimiter = first[4] if delimiter == "auto" else delimiter
        body = body[1:]
        if not body:
            raise IngestError("header only, no data rows", path=path)
    if delimiter == "auto":
        delimiter = _sniff_delimiter([lines[i] for i in body[:21]], columns.decimal) or ","
    h = body[0]
    header = [c.strip() for c in _split(lines[h], delimiter, path, h + 1)]
    rows = ((i + 1, _split(lines[i], delimiter, path, i + 1)) for i in body[1:])
    return h + 1, header, rows, {"encoding": encoding, "delimiter": delimiter}


def _read_xlsx_table(data: bytes, path):
    """(header line, header cells, data rows [(row, cells)], detected) of a workbook's first
    sheet; numeric cells stay numbers."""
    try:  # optional dependency: only .xlsx trials need it
        import openpyxl
        from openpyxl.utils.exceptions import InvalidFileException
    except ImportError:
        raise IngestError("reading .xlsx files needs the optional package openpyxl "
                          "(pip install openpyxl), or export the sheet as CSV",
                          path=path) from None
    try:
        book = openpyxl.load_workbook(io.BytesIO(data), read_only=True, data_only=True)
    except (InvalidFileException, zipfile.BadZipFile, KeyError, ValueError, TypeError, OSError,
            SyntaxError) as exc:  # SyntaxError: the XML parser's
        raise IngestError(f"not a readable .xlsx workbook ({type(exc).__name__}: {exc})",
                          path=path) from None
    try:
        sheet = book.worksheets[0]
        table = []
        for r, values in enumerate(sheet.iter_rows(min_row=1, values_only=True), start=1):
            cells = [_xlsx_cell(v) for v in values]
            if any(c != "" for c in cells):
                table.append((r, cells))
        title = sheet.title
    finally:
        book.close()
    if not table:
        raise IngestError("empty file (the first sheet has no cells)", path=path)
    (h, header), rows = table[0], table[1:]
    header = [c.strip() if isinstance(c, str) else f"{c:g}" for c in header]
    width = len(header)
    while width and header[width - 1] == "":  # a sheet's trailing empty columns
        width -= 1
    padded = ((r, cells[:width] + [""] * (width - len(cells))) for r, cells in rows)
    return h, header[:width], padded, {"encoding": f"xlsx, sheet {title!r}", "delimiter": None}


def _xlsx_cell(value):
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(value).upper()
    if isinstance(value, (int, float)):
        return float(value)
    return str(value).strip(_CELL_SPACE)


def _find_column(header, names, want, quantity: str, path, line: int, delimiter) -> int:
    """Index of the ``[columns]`` entry ``want`` (a header name or a 0-based index)."""
    if isinstance(want, int):
        if want >= len(header):
            raise IngestError(f"[columns] {quantity} = {want}: no such column (the header has "
                              f"{len(header)}, counted from 0)", path=path, line=line)
        return want
    hits = [j for j, h in enumerate(header) if h == want] or \
        [j for j, n in enumerate(names) if n == want]
    if not hits:
        shown = (delimiter or ",").join(header)
        raise IngestError(f"missing column '{want}' (header: {shown[:120]}); name this file's "
                          f"columns in subject.toml [columns], e.g. {quantity} = \"...\" or a "
                          "0-based index", path=path, line=line)
    if len(hits) > 1:
        raise IngestError(f"duplicated column '{want}'", path=path, line=line)
    return hits[0]


def _file_unit(token: str, quantity: str, column: str, where: str, declared, path, line):
    """The unit ``token`` states for ``quantity``, or None if it is not a unit at all and the
    unit is declared in [columns] (then the bracket is part of the name)."""
    unit = normalise_unit(token)
    if unit in UNITS[quantity]:
        return unit
    other = any(unit in UNITS[q] for q in QUANTITIES)
    if declared is not None and not other:
        return None
    raise IngestError(f"column '{column}': {where} says '{token}', not a {quantity} unit "
                      f"(known: {', '.join(UNITS[quantity])}); convert the column, or if "
                      f"'{token}' is no unit set [columns] {quantity}_unit", path=path, line=line)


def read_trial(data: bytes, path="trial.csv", columns: ColumnMap | None = None,
               kind: str | None = None) -> ParsedTrial:
    """Read a trial file (CSV text or an .xlsx workbook) into canonical units.

    Parameters
    ----------
    data : bytes
        File contents.
    path : path-like
        Used in error messages, and for the file type when ``kind`` is not given.
    columns : ColumnMap, optional
        How to read it; the canonical ``time_s,position_mm,force_N`` in UTF-8 by default.
    kind : {"csv", "xlsx"}, optional
        File type (default: from the suffix of ``path``; CSV unless ``.xlsx``).

    Returns
    -------
    ParsedTrial
        Time [s], position [mm] and raw force [N] with the signs applied, the line of each
        sample and what was detected.

    Raises
    ------
    IngestError
        Undecodable or empty file, missing columns, ragged rows, non-numeric or non-finite
        cells, contradictory units, implausible magnitudes, non-increasing time or a gap in
        it.  The message names line and column.
    """
    columns = columns or ColumnMap()
    kind = kind or ("xlsx" if str(path).lower().endswith(".xlsx") else "csv")
    if kind == "xlsx":
        hline, header, rows, detected = _read_xlsx_table(data, path)
    else:
        hline, header, rows, detected = _read_text_table(data, path, columns)
    delimiter = detected["delimiter"]
    split = [_NAME_UNIT.match(h) for h in header]
    names = [m.group(1) if m else h for m, h in zip(split, header)]
    index = {q: _find_column(header, names, getattr(columns, q), q, path, hline, delimiter)
             for q in QUANTITIES}
    colname = {q: header[j] if header[j] else f"#{j}" for q, j in index.items()}
    ncol = len(header)

    # a row of units under the header (explicit, or "auto": no number and a unit-like cell)
    rows = iter(rows)
    first = next(rows, None)
    units_line, row_units = None, {}
    if first is not None and columns.units_row is not False:
        lineno, cells = first
        used = [cells[j] if j < len(cells) else "" for j in index.values()]
        tokens = [_unit_token(c) for c in used]
        numeric = any(_number(c, columns.decimal) is not None for c in used)
        if not numeric and any(tokens):
            units_line = lineno
            row_units = {q: tok for q, tok in zip(QUANTITIES, tokens) if tok}
        elif columns.units_row is True:
            raise IngestError("[columns] units_row = true but this line holds no units such as "
                              "(s),(mm),(N)", path=path, line=lineno)
    units, where_from = {}, {}
    for q in QUANTITIES:
        declared = columns.declared_unit(q)
        found = []
        m = split[index[q]]
        if m and _unit_like(m.group(2)):
            u = _file_unit(m.group(2), q, colname[q], "its header", declared, path, hline)
            if u:
                found.append((u, "header"))
        if q in row_units:
            u = _file_unit(row_units[q], q, colname[q], "the units row", declared, path,
                           units_line)
            if u:
                found.append((u, "units row"))
        for u, where in found:
            if u != found[0][0]:
                raise IngestError(f"column '{colname[q]}': the header says {found[0][0]}, the "
                                  f"units row {u}", path=path, line=units_line)
            if declared is not None and u != declared:
                raise IngestError(f"column '{colname[q]}' is in {u} ({where}) but [columns] "
                                  f"{q}_unit = \"{declared}\"", path=path,
                                  line=hline if where == "header" else units_line)
        units[q] = declared or (found[0][0] if found else DEFAULT_UNITS[q])
        where_from[q] = "[columns]" if declared else (found[0][1] if found else "default")

    values: dict[str, list[float]] = {q: [] for q in QUANTITIES}
    linenos: list[int] = []
    data_rows = rows if units_line is not None or first is None else _chain(first, rows)
    for lineno, cells in data_rows:
        if all(c == "" for c in cells):
            continue  # blank lines (or rows of empty cells) are tolerated
        if len(cells) != ncol:
            raise IngestError(f"expected {ncol} fields, got {len(cells)}", path=path,
                              line=lineno)
        for q, j in index.items():
            cell = cells[j]
            x = _number(cell, columns.decimal)
            if x is None:
                raise IngestError(f"non-numeric value {str(cell)[:40]!r}"
                                  f"{_number_hint(cell, columns.decimal)}", path=path,
                                  line=lineno, column=colname[q])
            if not math.isfinite(x):
                raise IngestError(f"non-finite value {str(cell)[:40]!r}", path=path,
                                  line=lineno, column=colname[q])
            values[q].append(x)
        linenos.append(lineno)
    n = len(linenos)
    if n == 0:
        raise IngestError("header only, no data rows", path=path)
    if n < MIN_SAMPLES:
        raise IngestError(f"only {n} data rows (need at least {MIN_SAMPLES})", path=path)
    signs = {"time": 1.0, "position": columns.position_sign, "force": columns.force_sign}
    arrays = {}
    for q in QUANTITIES:
        arr = np.asarray(values[q]) * UNITS[q][units[q]] * signs[q]
        if not np.all(np.isfinite(arr)):
            i = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise IngestError(f"value overflows after conversion to {DEFAULT_UNITS[q]}",
                              path=path, line=linenos[i], column=colname[q])
        limit = PLAUSIBLE_LIMITS[q]
        if np.any(np.abs(arr) > limit):
            i = int(np.flatnonzero(np.abs(arr) > limit)[0])
            raise IngestError(f"implausible value {arr[i]:.6g} {DEFAULT_UNITS[q]} "
                              f"(|value| > {limit:g}; check the units in [columns])",
                              path=path, line=linenos[i], column=colname[q])
        arrays[q] = arr
    t = arrays["time"]
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        what = "duplicated time" if dt[bad[0]] == 0 else "time goes backwards"
        raise IngestError(f"{what} ({values['time'][i]!r} after {values['time'][i - 1]!r})",
                          path=path, line=linenos[i], column=colname["time"])
    typical = float(np.median(dt))
    gaps = np.flatnonzero(dt > MAX_GAP_FACTOR * typical)
    if gaps.size:
        i = int(gaps[0]) + 1
        raise IngestError(f"gap of {dt[i - 1]:.6g} s between samples (the median interval is "
                          f"{typical:.6g} s): missing data or files joined together", path=path,
                          line=linenos[i], column=colname["time"])
    detected.update({
        "decimal": columns.decimal, "units_row": units_line, "columns": colname,
        "units": {q: f"{units[q]} ({where_from[q]})" for q in QUANTITIES},
        "unit": dict(units)})
    return ParsedTrial(t, arrays["position"], arrays["force"],
                       np.asarray(linenos, dtype=np.int64), detected)


def _chain(first, rest):
    yield first
    yield from rest


def _number_hint(cell, decimal: str) -> str:
    if not isinstance(cell, str):
        return ""
    odd = next((ch for ch in cell if not ch.isascii()), None)
    if odd is not None:
        return (f" (character U+{ord(odd):04X} {unicodedata.name(odd, '')}: numbers are plain "
                "ASCII, docs/data.md; fix the file)")
    if decimal == "." and re.fullmatch(r"[+-]?\d*,\d+", cell):
        return " (a decimal comma? set [columns] decimal = \",\")"
    if decimal == "," and re.fullmatch(r"[+-]?\d*\.\d+", cell):
        return " ([columns] decimal is \",\")"
    if _unit_token(cell):
        return " (a units row? it must come right after the header)"
    return ""


def parse_trial_csv(data: bytes, path="trial.csv", columns: ColumnMap | None = None,
                    with_lines: bool = False):
    """Parse and validate the bytes of a trial CSV (see :func:`read_trial`).

    Parameters
    ----------
    data : bytes
        File contents.
    path : path-like
        Used in error messages only.
    columns : ColumnMap, optional
        How to read it; the canonical ``time_s,position_mm,force_N`` by default.
    with_lines : bool
        Also return the file line number of each data row.

    Returns
    -------
    t, position, force : numpy.ndarray
        Time [s], position [mm] (sign applied) and raw force [N] (sign applied).
    lines : numpy.ndarray of int
        Only with ``with_lines``: 1-based file line of each sample.

    Raises
    ------
    IngestError
        As :func:`read_trial`.
    """
    p = read_trial(data, path, columns, kind="csv")
    if with_lines:
        return p.t, p.position, p.force, p.lines
    return p.t, p.position, p.force


# --------------------------------------------------------------------------- preprocessing

def _crossing(t, delta, level: float) -> float:
    """Time [s] at which ``delta`` [mm] first reaches ``level`` (linear interpolation)."""
    i = int(np.argmax(delta >= level))
    if i == 0 or delta[i - 1] == delta[i]:
        return float(t[i])
    return float(t[i - 1] + (level - delta[i - 1]) / (delta[i] - delta[i - 1])
                 * (t[i] - t[i - 1]))


def ramp_velocity(t, delta) -> float:
    """Measured ramp velocity [mm/s]: the slope of the compression δ [mm] between
    :data:`RAMP_LEVELS` of its peak, t [s]; NaN if the ramp is a single sample."""
    ipk = int(np.argmax(delta))
    dmax = float(delta[ipk])
    lo, hi = (f * dmax for f in RAMP_LEVELS)
    t_lo = _crossing(t[:ipk + 1], delta[:ipk + 1], lo)
    t_hi = _crossing(t[:ipk + 1], delta[:ipk + 1], hi)
    return (hi - lo) / (t_hi - t_lo) if t_hi > t_lo else float("nan")


@dataclass(frozen=True)
class Hold:
    """The hold of a trial as the machine produced it (:func:`find_hold`).

    Attributes
    ----------
    start : int
        First sample at the hold level (the ramp's arrival within HOLD_DROP_FRACTION of it).
    last : int
        Last sample of the hold; the fit window ends after it.
    level_mm : float
        The hold's level: the median compression over the plateau [mm] (the peak if none).
    duration_s : float
        ``t[last] - t[start]`` [s]; 0 without a hold.
    has_hold : bool
        False for a load-unload test (the compression never dwells near one level).
    ends : str
        Why the fit window ends there: ``"retraction"``, ``"end of file"`` or ``"no hold"``.
    """

    start: int
    last: int
    level_mm: float
    duration_s: float
    has_hold: bool
    ends: str


def find_hold(t, delta) -> Hold:
    """The hold of a ramp-and-hold trial, however the machine reached and kept it.

    A displacement-controlled machine overshoots the target and settles back (40.71 -> 40.00 mm
    is −1.7 %), and its held position creeps a little as the force relaxes: the hold is not
    "until δ first drops 1 % below its peak".  Among the samples from the ramp's last
    RETRACT_FRACTION to the first drop below it after the peak (a retraction: settling and
    creep never go that far), the hold's level is their median compression; the trial has a
    hold when it spends HOLD_SHARE of that time within HOLD_DROP_FRACTION of the level, and the
    hold ends at the last sample not below the level by more than HOLD_DROP_FRACTION.  Without a
    hold (a load-unload test) the window ends at the 1 % drop from the peak.

    Parameters
    ----------
    t : numpy.ndarray
        Sample times, strictly increasing [s].
    delta : numpy.ndarray
        Compression δ [mm] (> 0 in contact).

    Returns
    -------
    Hold
    """
    t = np.asarray(t, float)
    delta = np.asarray(delta, float)
    n = delta.size
    ipk = int(np.argmax(delta))
    dmax = float(delta[ipk])
    high = (1.0 - RETRACT_FRACTION) * dmax
    below = np.flatnonzero(delta[ipk:] < high)
    i_ret = ipk + int(below[0]) if below.size else n
    i_arr = int(np.argmax(delta[:ipk + 1] >= high))
    band = delta[i_arr:i_ret]
    level = float(np.median(band))
    weight = t[np.minimum(np.arange(i_arr, i_ret) + 1, n - 1)] - t[i_arr:i_ret]
    near = np.abs(band - level) <= HOLD_DROP_FRACTION * level
    total = float(weight.sum())
    if not (total > 0 and float(weight[near].sum()) >= HOLD_SHARE * total):
        drop = np.flatnonzero(delta[ipk:] < dmax * (1.0 - HOLD_DROP_FRACTION))
        last = ipk + int(drop[0]) - 1 if drop.size else n - 1
        return Hold(ipk, last, dmax, 0.0, False, "no hold")
    floor = (1.0 - HOLD_DROP_FRACTION) * level
    start = i_arr + int(np.argmax(band >= floor))
    last = i_arr + int(np.flatnonzero(band >= floor)[-1])
    return Hold(start, last, level, float(t[last] - t[start]), True,
                "end of file" if last == n - 1 else "retraction")


@dataclass(frozen=True)
class Glitch:
    """A sample that breaks the physics of the protocol (:func:`find_glitches`).

    Attributes
    ----------
    index : int
        Sample index.
    quantity : str
        ``"position"`` or ``"force"``.
    value : float
        The sample [mm or N].
    departure : float
        |value − running median of its neighbours| [mm or N].
    limit : float
        The departure above which a sample is a glitch [mm or N].
    """

    index: int
    quantity: str
    value: float
    departure: float
    limit: float


def _running_median(x: np.ndarray, half: int) -> np.ndarray:
    """Median of each sample's window of ``half`` neighbours either side (``x`` longer than
    ``2 half + 1``)."""
    width = 2 * half + 1
    inner = np.median(np.lib.stride_tricks.sliding_window_view(x, width), axis=1)
    # the ends: the nearest whole window's median carried along its median slope, so that a
    # file ending in motion is not a glitch
    head = np.median(np.diff(x[:width])) * (np.arange(half) - half) + inner[0]
    tail = np.median(np.diff(x[-width:])) * np.arange(1, half + 1) + inner[-1]
    return np.concatenate([head, inner, tail])


def find_glitches(t, position, force, velocity_mm_s: float, depth_mm: float) -> list[Glitch]:
    """Samples that no testing machine and load cell can have produced.

    Each sample is compared with the running median of its GLITCH_HALF_WINDOW neighbours either
    side.  A position sample departing from it by more than GLITCH_STEPS ramp steps (and more
    than GLITCH_DEPTH_FRACTION of the depth) is a jump the machine cannot make within one
    sample: a monotone motion at any speed departs by nothing.  A force sample departing by more
    than FORCE_SPIKE_FACTOR times the trial's force range is a spike.

    Parameters
    ----------
    t : numpy.ndarray
        Sample times [s].
    position : numpy.ndarray
        Position, increasing into the tissue [mm].
    force : numpy.ndarray
        Force [N].
    velocity_mm_s : float
        Declared ramp velocity [mm/s].
    depth_mm : float
        Declared depth [mm].

    Returns
    -------
    list of Glitch
        In sample order.
    """
    found: list[Glitch] = []
    if position.size <= 2 * GLITCH_HALF_WINDOW:
        return found
    step = velocity_mm_s * float(np.median(np.diff(t)))
    x_med = _running_median(np.asarray(position, float), GLITCH_HALF_WINDOW)
    f_med = _running_median(np.asarray(force, float), GLITCH_HALF_WINDOW)
    limits = {"position": max(GLITCH_STEPS * step, GLITCH_DEPTH_FRACTION * depth_mm),
              "force": FORCE_SPIKE_FACTOR * float(np.ptp(f_med))}
    for quantity, x, med in (("position", position, x_med), ("force", force, f_med)):
        dev = np.abs(x - med)
        for i in np.flatnonzero(dev > limits[quantity]):
            found.append(Glitch(int(i), quantity, float(x[i]), float(dev[i]), limits[quantity]))
    return sorted(found, key=lambda g: (g.index, g.quantity))


def _refuse_glitches(name, t, position, force, protocol: dict, path, lines, columns) -> None:
    """IngestError naming the first glitch's line and column, and the drop_rows that would
    drop every one (the user decides: nothing is dropped silently)."""
    found = find_glitches(t, position, force, float(protocol["velocity_mm_s"]),
                          float(protocol["max_compression_mm"]))
    if not found:
        return
    g = found[0]
    unit = DEFAULT_UNITS[g.quantity]
    if g.quantity == "position":
        what = ("a jump the machine cannot make within one sample (more than "
                f"{g.limit:.3g} mm at {protocol['velocity_mm_s']:g} mm/s)")
    else:
        what = (f"a spike of more than {FORCE_SPIKE_FACTOR:g} times the trial's force range "
                f"({g.limit:.4g} N)")
    rows = sorted({int(lines[x.index]) if lines is not None else x.index for x in found})
    shown = ", ".join(str(r) for r in rows[:20]) + (", ..." if len(rows) > 20 else "")
    more = f" ({len(found)} such samples)" if len(found) > 1 else ""
    raise IngestError(f"{g.quantity} {g.value:.6g} {unit} at t = {t[g.index]:.6g} s departs from "
                      f"its neighbours by {g.departure:.4g} {unit}: {what}{more}; if the "
                      f"sample is bad, drop it in subject.toml: [trials.{name}] drop_rows = "
                      f"[{shown}]", path=path,
                      line=None if lines is None else int(lines[g.index]),
                      column=(columns or {}).get(g.quantity))


def _unit_hints(ratio: float, quantities, units: dict) -> str:
    """Which unit mistakes explain a measured/declared ``ratio`` (within the tolerance).

    A time column in unit w declared as u scales measured rates and velocities by f(w)/f(u);
    a position column scales depths and velocities by f(u)/f(w).
    """
    hints = []
    for q in quantities:
        u = units[q]
        for w, fw in UNITS[q].items():
            if w == u:
                continue
            predicted = fw / UNITS[q][u] if q == "time" else UNITS[q][u] / fw
            if abs(math.log(ratio / predicted)) < math.log(1.0 + PLAUSIBILITY_TOLERANCE):
                hints.append(f"the {q} column looks like {w}, read as {u} (set [columns] "
                             f"{q}_unit = \"{w}\")")
    return ("; " + " or ".join(hints)) if hints else ""


def _mismatch(measured: float, declared: float) -> bool:
    return not (abs(measured / declared - 1.0) <= PLAUSIBILITY_TOLERANCE)


def preprocess_trial(name, t, position, force, protocol: dict, path="trial.csv",
                     sha256: str = "", lines=None, *, rate_hz: float | None = None,
                     detected: dict | None = None) -> Trial:
    """Compression, bias removal, plausibility checks and fit window of a parsed trial.

    Parameters
    ----------
    name : str
        Trial name.
    t : numpy.ndarray
        Time [s], strictly increasing.
    position : numpy.ndarray
        Impactor position, increasing into the tissue [mm].
    force : numpy.ndarray
        Raw compressive force including the sensor bias [N].
    protocol : dict
        ``velocity_mm_s`` [mm/s], ``max_compression_mm`` [mm], optional ``contact_position_mm``
        [mm] and ``tared`` (no bias estimation; the trial may start in contact).
    path : path-like
        Used in error messages only.
    sha256 : str
        Source file hash, stored on the trial.
    lines : array_like of int, optional
        File line of each sample (for error messages).
    rate_hz : float, optional
        Declared sampling rate ``[sensor] rate_hz`` [Hz], checked against the data.
    detected : dict, optional
        What the reader detected (:attr:`ParsedTrial.detected`); completed and stored on the
        trial.

    Returns
    -------
    Trial

    Raises
    ------
    IngestError
        Never in contact, too few pre-contact samples, a sampling rate, ramp velocity or depth
        more than 20 % off the declared one, no compressive force during compression.
    """
    detected = dict(detected or {})
    units = detected.get("unit", DEFAULT_UNITS)
    tared = bool(protocol.get("tared", False))
    contact = float(protocol.get("contact_position_mm", 0.0))
    _refuse_glitches(name, t, position, force, protocol, path, lines, detected.get("columns"))
    delta = position - contact
    in_contact = np.flatnonzero(delta > 0)
    if in_contact.size == 0:
        raise IngestError(f"never makes contact (peak position {position.max():.3f} mm <= "
                          f"contact position {contact:g} mm; if the position decreases into the "
                          "tissue set [columns] position_sign = -1)", path=path)
    first = int(in_contact[0])
    if first < MIN_PRECONTACT_SAMPLES and not tared:
        raise IngestError(f"only {first} pre-contact samples before contact (need "
                          f"{MIN_PRECONTACT_SAMPLES} to estimate the sensor bias; if the force "
                          "was tared before the test set [protocol] tared = true)", path=path)

    def line_at(i):
        return None if lines is None else int(lines[i])

    measured_rate = float(1.0 / np.median(np.diff(t)))
    if rate_hz is not None and _mismatch(measured_rate, rate_hz):
        raise IngestError(f"sampling rate {measured_rate:.6g} Hz in the file but [sensor] "
                          f"rate_hz = {rate_hz:g}"
                          f"{_unit_hints(measured_rate / rate_hz, ('time',), units)}", path=path)
    ipk = int(np.argmax(delta))
    dmax = float(delta[ipk])
    limit = float(protocol["max_compression_mm"])
    depth_ok = not _mismatch(dmax, limit)
    if not depth_ok:
        hint = _unit_hints(dmax / limit, ("position",), units)
        if dmax > limit:
            raise IngestError(f"compression {dmax:.2f} mm far beyond the declared maximum "
                              f"(max_compression_mm = {limit:g}) at t = {t[ipk]:.4f} s{hint}",
                              path=path, line=line_at(ipk))
        raise IngestError(f"peak compression {dmax:.4g} mm well short of the declared "
                          f"max_compression_mm = {limit:g}{hint}", path=path,
                          line=line_at(ipk))
    velocity = ramp_velocity(t, delta)
    declared_v = float(protocol["velocity_mm_s"])
    if math.isfinite(velocity) and _mismatch(velocity, declared_v):
        hint = _unit_hints(velocity / declared_v, ("time",), units)
        raise IngestError(f"ramp velocity {velocity:.4g} mm/s in the file but velocity_mm_s = "
                          f"{declared_v:g}{hint}", path=path)

    if first >= MIN_PRECONTACT_SAMPLES or (first >= 2 and tared):
        pre = force[:first]
        noise = float(np.std(pre, ddof=1))
    else:
        noise = float("nan")
    bias = 0.0 if tared else float(np.mean(force[:first]))
    fit_start = max(first - 1, 0)
    hold = find_hold(t, delta)
    stop = hold.last + 1
    _check_declared_hold(hold, protocol.get("hold_s"), path, line_at(hold.last))
    clean = np.asarray(force - bias, float)
    deep = slice(fit_start, stop)
    loaded = clean[deep][delta[deep] >= 0.5 * dmax]
    mean_load = float(np.mean(loaded))
    if not mean_load > 0:
        what = ("negative" if mean_load < 0 else "zero")
        raise IngestError(f"compressive force is {what} during compression (mean "
                          f"{mean_load:.4g} N where δ >= {0.5 * dmax:.3g} mm): "
                          + ("if the load cell reads compression as negative set [columns] "
                             "force_sign = -1" if mean_load < 0 else
                             "is [columns] force the load channel?"), path=path)
    tc = (t[0] if delta[fit_start] > 0 else
          _crossing(t[fit_start:fit_start + 2], delta[fit_start:fit_start + 2], 0.0))
    detected.pop("unit", None)
    detected.update({"rate_hz": measured_rate, "contact_s": float(tc),
                     "velocity_mm_s": float(velocity), "depth_mm": dmax,
                     "n_samples": int(t.size), "bias_N": bias, "tared": tared,
                     "fit_window_s": [float(t[fit_start]), float(t[stop - 1])],
                     "hold": {"has_hold": hold.has_hold, "level_mm": hold.level_mm,
                              "duration_s": hold.duration_s, "ends": hold.ends,
                              "ends_at_s": float(t[stop - 1])}})
    return Trial(name=name, t=np.asarray(t, float), delta=np.asarray(delta, float),
                 force=clean, sha256=sha256, source=str(path), bias_N=bias, noise_N=noise,
                 fit_start=fit_start, fit_stop=stop, detected=detected)


def _check_declared_hold(hold: Hold, declared, path, line) -> None:
    """IngestError when ``[protocol] hold_s`` says the hold is longer than the one found."""
    if declared is None or hold.duration_s >= HOLD_SHORT_FRACTION * float(declared):
        return
    found = (f"the hold found in the file lasts {hold.duration_s:.4g} s" if hold.has_hold else
             "the file has no hold (the unloading starts at the peak)")
    raise IngestError(f"{found} but [protocol] hold_s = {declared:g}: the compression leaves "
                      f"the hold level {hold.level_mm:.4g} mm by more than "
                      f"{HOLD_DROP_FRACTION:.0%} here; check the file (a cut or joined export?)"
                      ", or hold_s", path=path, line=line)


def fit_window_text(trial: Trial) -> str:
    """Where a trial's fit window starts and ends, its length and why it ends there."""
    d = trial.detected
    t0, t1 = d.get("fit_window_s") or (float(trial.t[trial.fit_start]),
                                       float(trial.t[trial.fit_stop - 1]))
    hold = d.get("hold", {})
    window = f"fit window {t0:.4g}–{t1:.4g} s ({t1 - t0:.4g} s)"
    ends = hold.get("ends")
    if ends == "no hold":
        return (f"{window}, ending where the unloading starts: NO HOLD (a load-unload test): "
                "the slow branch (gamma2, c2; tau2 ~ 3.7 s) is not identified by this trial, "
                "give it a hold of at least 5 s")
    if ends is None:
        return window
    why = ("the file ends during the hold" if ends == "end of file" else
           f"the retraction starts (δ {HOLD_DROP_FRACTION:.0%} below the hold level "
           f"{hold['level_mm']:.4g} mm)")
    return f"{window}, hold {hold['duration_s']:.4g} s, ending where {why}"


def describe_trial(trial: Trial) -> str:
    """One line saying what was detected in a trial's file (``momsafe ingest --check``)."""
    d = trial.detected
    parts = [d.get("encoding", "?")]
    if d.get("delimiter"):
        parts.append(f"delimiter {_delimiter_name(d['delimiter'])}")
    if d.get("decimal", ".") != ".":
        parts.append(f"decimal {d['decimal']!r}")
    if d.get("units_row"):
        parts.append(f"units row on line {d['units_row']}")
    units = d.get("units", {})
    if units:
        parts.append("columns " + ", ".join(f"{q} '{d['columns'][q]}' {units[q]}"
                                            for q in QUANTITIES))
    head = ", ".join(parts)
    bias = "tared" if d.get("tared") else f"bias {trial.bias_N:+.4g} N"
    rows = d.get("dropped_rows")
    dropped = f", rows dropped (drop_rows): {', '.join(map(str, rows))}" if rows else ""
    return (f"{trial.source}: {head}; {d.get('rate_hz', trial.sample_rate_hz):.6g} Hz, "
            f"{trial.t.size} samples; contact at {d.get('contact_s', float('nan')):.4g} s, "
            f"ramp {d.get('velocity_mm_s', float('nan')):.4g} mm/s, depth "
            f"{trial.max_compression_mm:.4g} mm, {bias}{dropped}; {fit_window_text(trial)}")


# --------------------------------------------------------------------------- folders

def is_subject_dir(path) -> bool:
    """True if ``path`` is a folder holding a subject.toml."""
    p = Path(path)
    return p.is_dir() and (p / SUBJECT_FILE).is_file()


def trial_files(folder) -> list[Path]:
    """The trial files of a subject folder (``*.csv``, ``*.xlsx``), sorted.

    Hidden files (``.name``, such as macOS ``._T1.csv``) and Office lock files (``~$T1.xlsx``)
    are skipped.
    """
    return sorted(p for p in Path(folder).iterdir()
                  if p.suffix.lower() in TRIAL_SUFFIXES and not p.name.startswith((".", "~$"))
                  and p.is_file())


def _read_toml(folder: Path):
    toml_path = folder / SUBJECT_FILE
    if not toml_path.is_file():
        raise IngestError(f"no {SUBJECT_FILE} in subject folder; `momsafe ingest {folder} "
                          f"--template` prints one to fill in and save there (docs/data.md)",
                          path=folder)
    raw = toml_path.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not UTF-8 text (byte {exc.start}); save subject.toml as UTF-8",
                          path=toml_path, line=_line_of(raw, exc.start)) from None
    return raw, parse_subject_toml(text, toml_path)


def read_subject_dir(path) -> Subject:
    """Read and validate one raw subject folder.

    Parameters
    ----------
    path : path-like
        Folder with subject.toml and one or more ``<trial>.csv`` / ``<trial>.xlsx``.

    Returns
    -------
    Subject
        Each trial carries what its reader detected (:attr:`Trial.detected`) and, when
        ``[trials.<name>]`` overrides the protocol, its own protocol.

    Raises
    ------
    ConfigError, IngestError
        The first problem found, naming the file.
    """
    folder = Path(path)
    raw, meta = _read_toml(folder)
    files = trial_files(folder)
    if not files:
        raise IngestError("subject has no trials (no .csv or .xlsx files)", path=folder)
    stems: dict[str, Path] = {}
    for p in files:
        if not _SAFE_NAME.match(p.stem):
            raise IngestError("trial file name must be letters, digits, '_', '-', '.'", path=p)
        if p.stem in stems:
            raise IngestError(f"two files for trial {p.stem!r} ({stems[p.stem].name})", path=p)
        stems[p.stem] = p
    unknown = sorted(set(meta["trial_names"]) - set(stems))
    if unknown:
        raise ConfigError(f"[trials.{unknown[0]}] names no trial file (trials: "
                          f"{', '.join(stems)})", path=folder / SUBJECT_FILE)
    trials = []
    for stem, p in stems.items():
        override = meta["trials"].get(stem)
        protocol = {**meta["protocol"], **override} if override else meta["protocol"]
        data = p.read_bytes()
        parsed = read_trial(data, p, meta["columns"])
        if stem in meta["drop_rows"]:
            parsed = apply_drop_rows(parsed, meta["drop_rows"][stem], p)
        trial = preprocess_trial(stem, parsed.t, parsed.position, parsed.force, protocol, p,
                                 hashlib.sha256(data).hexdigest(), parsed.lines,
                                 rate_hz=meta["sensor"].get("rate_hz"),
                                 detected=parsed.detected)
        if override:
            trial.protocol = protocol
        trials.append(trial)
    return Subject(subject_id=meta["subject_id"], body_region=meta["body_region"],
                   protocol=meta["protocol"], trials=trials, truth=meta["truth"],
                   synthetic=meta["synthetic"], source=str(folder),
                   toml_sha256=hashlib.sha256(raw).hexdigest())


def subject_dirs(path) -> list[Path]:
    """Subject folders of a raw tree (or ``[path]`` if it is a subject folder itself).

    Raises
    ------
    InputError
        ``path`` does not exist or holds no subject folder (not one of its folders has a
        subject.toml: ``/etc`` is not a raw tree of 400 bad subjects).
    """
    p = Path(path)
    if not p.exists():
        raise InputError("no such file or directory", path=path)
    if is_subject_dir(p):
        return [p]
    if not p.is_dir():
        raise InputError("not a subject folder, raw tree or store", path=path)
    if trial_files(p):  # trial files but no subject.toml: a subject folder to describe
        _read_toml(p)
    dirs = sorted(d for d in p.iterdir() if d.is_dir() and not d.name.startswith("."))
    if not any(is_subject_dir(d) for d in dirs):
        none = f"; none of its {len(dirs)} folders has one" if dirs else ""
        raise InputError(f"no subject folders (each needs a {SUBJECT_FILE}{none})", path=path)
    return dirs


def scan_subjects(path):
    """Load every subject under ``path``, collecting per-subject failures.

    Parameters
    ----------
    path : path-like
        A subject folder, a raw tree (folder of subject folders) or an HDF5 store.

    Returns
    -------
    subjects : list of Subject
    failures : list of (str, MomsafeError)
        Subject folder (or name) and the error that rejected it.
    """
    if is_store(path):
        return read_store(path), []
    return read_subject_dirs(subject_dirs(path))


def read_subject_dirs(dirs):
    """Read subject folders, collecting per-subject failures (duplicate ids included).

    Parameters
    ----------
    dirs : iterable of path-like
        Subject folders.

    Returns
    -------
    subjects : list of Subject
    failures : list of (str, MomsafeError)
        Subject folder and the error that rejected it.
    """
    subjects, failures = [], []
    for d in dirs:
        try:
            subjects.append(read_subject_dir(d))
        except MomsafeError as exc:
            failures.append((str(d), exc))
    # Neither of two folders declaring one subject_id is the subject: both are rejected.
    folders = duplicate_subject_ids((Path(s.source), s.subject_id) for s in subjects)
    for s in subjects:
        if s.subject_id in folders:
            failures.append((s.source, ConfigError(
                duplicate_message(s.subject_id, folders[s.subject_id]),
                path=Path(s.source) / SUBJECT_FILE)))
    subjects = [s for s in subjects if s.subject_id not in folders]
    return subjects, failures


def declared_subject_id(folder) -> str | None:
    """The ``subject_id`` a subject folder's subject.toml declares, or None when it cannot be
    read or is not valid (the ingest then rejects the subject and says why)."""
    try:
        return _read_toml(Path(folder))[1]["subject_id"]
    except (MomsafeError, OSError):
        return None


def duplicate_subject_ids(found) -> dict[str, list[Path]]:
    """subject_id -> its folders, for the ids more than one folder declares.

    Parameters
    ----------
    found : iterable of (path-like, str)
        Subject folder and the subject_id it declares.
    """
    by_id: dict[str, list[Path]] = {}
    for folder, sid in found:
        by_id.setdefault(sid, []).append(Path(folder))
    return {sid: folders for sid, folders in by_id.items() if len(folders) > 1}


def duplicate_message(sid: str, folders) -> str:
    """The one-line error for a subject_id declared by several folders (names them all)."""
    names = [str(f) for f in folders]
    listed = ", ".join(names[:-1]) + f" and {names[-1]}"
    return (f"subject_id {sid!r} is declared by {len(names)} subject folders: {listed}; "
            "each subject needs its own subject_id")


def load_subjects(path) -> list[Subject]:
    """Every subject under ``path`` (subject folder, raw tree or store); raise on the first bad one.

    Parameters
    ----------
    path : path-like
        A subject folder, a raw tree or an HDF5 store written by ``momsafe ingest``.

    Returns
    -------
    list of Subject
        Trials with t [s], delta [mm] and bias-free force [N].

    Raises
    ------
    InputError
        (IngestError / ConfigError) for the first invalid subject.
    """
    subjects, failures = scan_subjects(path)
    if failures:
        raise failures[0][1]
    return subjects


# --------------------------------------------------------------------------- suggestions

#: Words that name each quantity in export headers (lower case; single letters match whole).
COLUMN_WORDS = {
    "time": ("time", "zeit", "temps", "tiempo", "tempo", "czas", "时间", "時間", "t"),
    "position": ("position", "displacement", "extension", "elongation", "deformation",
                 "stroke", "travel", "crosshead", "indentation", "compression", "depth", "weg",
                 "verlängerung", "dehnung", "stauchung", "verformung", "traverse",
                 "déplacement", "deplacement", "desplazamiento", "posición",
                 "位移", "变形", "變形", "行程", "x", "s", "d"),
    "force": ("force", "load", "kraft", "last", "charge", "fuerza", "carga", "forza", "力",
              "载荷", "荷重", "负荷", "負荷", "f", "n"),
}


def _guess_column(names: list[str], quantity: str, taken: set) -> int | None:
    for word in COLUMN_WORDS[quantity]:
        for j, name in enumerate(names):
            low = name.lower()
            if j not in taken and (low == word or (len(word) > 1 and word in low)):
                return j
    return None


def _probe(data: bytes, path, columns: ColumnMap):
    """(header, reading settings) of a trial file: ``columns``' own encoding, delimiter and
    decimal where they work, else the detected ones; None if it cannot be decoded at all."""
    if path.suffix.lower() == ".xlsx":
        try:
            return _read_xlsx_table(data, path)[1], columns
        except IngestError:
            return None
    cols = columns
    if columns.encoding == "auto":
        try:
            _decode(data, "auto", path)
        except IngestError:
            cols = replace(cols, encoding=guess_encoding(data))
    try:
        text, _ = _decode(data, cols.encoding, path)
        lines = [x for x in _LINE_BREAK.split(text) if x.strip()][:21]
        if not lines:
            return None
        d = columns.delimiter
        if d == "auto":  # sniffed again when read: only a decimal comma needs saying
            d = _sniff_delimiter(lines, cols.decimal) or _sniff_delimiter(lines, ".") or ","
            if d != "," and cols.decimal == "." and any(
                    re.fullmatch(r"[+-]?\d+,\d+", c) for c in _split(lines[-1], d)):
                cols = replace(cols, decimal=",")
        return _split(lines[0], d), cols
    except IngestError:
        return None


def _column_found(header, want) -> bool:
    if isinstance(want, int):
        return want < len(header)
    names = [m.group(1) if m else h for h, m in ((h, _NAME_UNIT.match(h)) for h in header)]
    return want in header or want in names


def suggest_columns(folder) -> str | None:
    """A ``[columns]`` block that would read the subject's first trial file whose columns (or
    encoding, delimiter, decimal) do not match subject.toml; None if they all match or the
    folder cannot be read at all.

    Columns are recognised by header words in several languages (:data:`COLUMN_WORDS`); one no
    word names is guessed by position and marked so.  Other keys of the subject's
    ``[columns]`` are kept.
    """
    folder = Path(folder)
    try:
        _, meta = _read_toml(folder)
        files = trial_files(folder)
    except (MomsafeError, OSError):
        return None
    columns: ColumnMap = meta["columns"]
    for p in files:
        block = _columns_block(p, columns)
        if block is not None:
            return block
    return None


def _columns_block(p: Path, columns: ColumnMap) -> str | None:
    """The ``[columns]`` block that reads trial file ``p``, or None if ``columns`` already
    does (or the file cannot be read at all)."""
    probe = _probe(p.read_bytes(), p, columns)
    if probe is None:
        return None
    header, cols = probe
    if cols == columns and all(_column_found(header, getattr(columns, q))
                               for q in QUANTITIES):
        return None
    names = [m.group(1) if m else h for h, m in ((h, _NAME_UNIT.match(h)) for h in header)]
    picked: dict[str, str | int] = {}
    notes: dict[str, str] = {}
    taken: set[int] = set()
    for q in QUANTITIES:
        j = _guess_column(names, q, taken)
        if j is None:
            j = next((k for k in range(len(header)) if k not in taken), None)
            notes[q] = "  # guessed by position: check"
        if j is None:
            return None
        taken.add(j)
        picked[q] = f'"{header[j]}"' if header[j] and header.count(header[j]) == 1 else j
    block = ["[columns]"] + [f"{q} = {picked[q]}{notes.get(q, '')}" for q in QUANTITIES]
    for key in COLUMN_KEYS[3:]:
        value = getattr(cols, key)
        if value == getattr(ColumnMap, key):
            continue
        if isinstance(value, bool):
            shown = str(value).lower()
        elif isinstance(value, float):
            shown = f"{value:g}"
        else:
            shown = '"' + value.replace("\t", "\\t") + '"'
        block.append(f"{key} = {shown}")
    return "\n".join(block)


def subject_toml_template(folder) -> str:
    """A subject.toml to fill in for ``folder`` (``momsafe ingest FOLDER --template``).

    The ``[columns]`` table is guessed from the first trial file as ``--check`` guesses it, and
    the protocol is measured in that file where it can be read (marked "check"); every value a
    file cannot tell (the body region, whether the force was tared) is a commented choice.
    """
    folder = Path(folder)
    sid = folder.name if _SAFE_NAME.match(folder.name) else "S01"
    files = trial_files(folder) if folder.is_dir() else []
    block, measured = None, {}
    hold: Hold | None = None
    if files:
        first = files[0]
        block = _columns_block(first, ColumnMap())
        try:
            columns = (_column_map(tomllib.loads(block)["columns"], first) if block
                       else ColumnMap())
            p = read_trial(first.read_bytes(), first, columns)
            hold = find_hold(p.t, p.position)
            measured = {"velocity_mm_s": ramp_velocity(p.t, p.position),
                        "max_compression_mm": hold.level_mm,
                        "rate_hz": float(1.0 / np.median(np.diff(p.t))),
                        "tared": int(np.sum(p.position <= 0)) < MIN_PRECONTACT_SAMPLES}
        except (MomsafeError, tomllib.TOMLDecodeError, ValueError):
            measured, hold = {}, None
    src = f"  # measured in {files[0].name}: check" if measured else "  # fill in"

    def num(key, default):
        v = measured.get(key)
        return f"{v:.4g}" if isinstance(v, float) and math.isfinite(v) and v > 0 else default

    lines = [
        f"# subject.toml for {folder.name} (docs/data.md lists every key)",
        f'subject_id = "{sid}"',
        'body_region = "upper_arm_elbow"  # one of: ' + ", ".join(ISO_TS_15066_BODY_MODEL),
        "", "[protocol]",
        f"velocity_mm_s = {num('velocity_mm_s', '10.0')}{src}",
        f"max_compression_mm = {num('max_compression_mm', '32.0')}{src}",
    ]
    if hold is not None and hold.has_hold:
        lines.append(f"hold_s = {hold.duration_s:.4g}{src}")
    lines.append(f"tared = {str(measured.get('tared', False)).lower()}  # true: the force was "
                 "zeroed before the test (no pre-contact samples needed)")
    lines += ["", "[sensor]", f"rate_hz = {num('rate_hz', '1000.0')}{src}"]
    if block:
        lines += ["", block]
    lines += ["", "# [trials.<file stem>] overrides any [protocol] key for one trial, e.g.",
              "# [trials.T2]", "# max_compression_mm = 40.0"]
    return "\n".join(lines) + "\n"
