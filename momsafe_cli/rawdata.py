"""Raw compression/force logs: the canonical on-disk format, validation and preprocessing.

Canonical layout (MODEL.md §0 units: mm, N, s)::

    <raw>/<subject>/subject.toml    subject_id, body_region, [protocol], optional [columns], [truth]
    <raw>/<subject>/<trial>.csv     header: time_s,position_mm,force_N

``position_mm`` is the impactor position along the compression axis, increasing into the tissue,
zero at skin contact unless ``[protocol] contact_position_mm`` says otherwise (negative before
contact: the approach).  ``force_N`` is the load cell's compressive force including its bias.

Preprocessing (docs/model.md §1.1): compression δ = position − contact_position [mm]; the sensor
bias is the mean force over the pre-contact samples (δ <= 0 before first contact) and is
subtracted.  Every problem raises :class:`~momsafe_cli.errors.IngestError` (a trial) or
:class:`~momsafe_cli.errors.ConfigError` (a subject.toml) naming the file, and the line and column
where there is one.  Nothing here writes files.
"""

from __future__ import annotations

import csv
import io
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from momsafe_cli.errors import ConfigError, IngestError, InputError

SUBJECT_FILE = "subject.toml"

#: Canonical column names.
CANONICAL_COLUMNS = {"time": "time_s", "position": "position_mm", "force": "force_N"}
#: Accepted units -> factor to the canonical unit (s, mm, N).
UNITS = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6},
    "position": {"mm": 1.0, "m": 1e3, "cm": 10.0, "um": 1e-3},
    "force": {"N": 1.0, "kN": 1e3, "mN": 1e-3},
}
DEFAULT_UNITS = {"time": "s", "position": "mm", "force": "N"}
#: Magnitudes no compression log can hold (a wrong unit or a corrupted cell): a day [s],
#: 10 m [mm], 100 kN [N].
PLAUSIBLE_LIMITS = {"time": 86_400.0, "position": 10_000.0, "force": 100_000.0}

#: Minimum number of pre-contact samples needed to estimate the sensor bias.
MIN_PRECONTACT_SAMPLES = 10
#: A trial whose peak compression exceeds the declared maximum by this factor is rejected.
MAX_COMPRESSION_TOLERANCE = 1.25
#: The hold ends (retraction starts) when δ first drops this fraction below its peak.
HOLD_DROP_FRACTION = 0.01

_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class ColumnMap:
    """Which CSV column holds each quantity, and its unit.

    Parameters
    ----------
    time, position, force : str
        Header names of the time, position and force columns.
    time_unit, position_unit, force_unit : str
        Units of those columns (see :data:`UNITS`).
    position_sign : float
        +1 if the position increases into the tissue, −1 if it decreases [-].
    """

    time: str = "time_s"
    position: str = "position_mm"
    force: str = "force_N"
    time_unit: str = "s"
    position_unit: str = "mm"
    force_unit: str = "N"
    position_sign: float = 1.0

    def factor(self, quantity: str) -> float:
        """Factor converting column ``quantity`` to the canonical unit (s, mm, N)."""
        return UNITS[quantity][getattr(self, f"{quantity}_unit")]


@dataclass
class Trial:
    """One compression trial after validation and bias removal.

    Attributes
    ----------
    name : str
        Trial name (CSV file stem).
    t : numpy.ndarray
        Sample times [s].
    delta : numpy.ndarray
        Compression δ = position − contact position [mm] (<= 0 out of contact).
    force : numpy.ndarray
        Compressive force with the sensor bias removed [N].
    sha256 : str
        sha256 of the source CSV's bytes.
    source : str
        Source file path as given.
    bias_N : float
        Removed sensor bias [N].
    noise_N : float
        Standard deviation of the pre-contact force (sensor noise estimate) [N].
    fit_start, fit_stop : int
        Slice of samples from the last pre-contact sample through the end of the hold.
    """

    name: str
    t: np.ndarray
    delta: np.ndarray
    force: np.ndarray
    sha256: str = ""
    source: str = ""
    bias_N: float = 0.0
    noise_N: float = float("nan")
    fit_start: int = 0
    fit_stop: int = 0

    @property
    def fit_window(self) -> slice:
        """Samples used by the fit: contact through the hold (retraction excluded)."""
        return slice(self.fit_start, self.fit_stop)

    @property
    def sample_rate_hz(self) -> float:
        """Median sampling rate [Hz]."""
        return float(1.0 / np.median(np.diff(self.t)))

    @property
    def max_compression_mm(self) -> float:
        """Peak compression [mm]."""
        return float(np.max(self.delta))


@dataclass
class Subject:
    """A subject: metadata from subject.toml and its validated trials.

    Attributes
    ----------
    subject_id : str
    body_region : str
    protocol : dict
        ``velocity_mm_s`` [mm/s], ``max_compression_mm`` [mm], ``contact_position_mm`` [mm], ...
    trials : list of Trial
    truth : dict or None
        True parameters (synthetic data only), ``{name: value}`` in PARAM_UNITS.
    synthetic : bool
    source : str
        Subject folder (raw) or store path.
    toml_sha256 : str
        sha256 of subject.toml (raw sources).
    """

    subject_id: str
    body_region: str
    protocol: dict
    trials: list = field(default_factory=list)
    truth: dict | None = None
    synthetic: bool = False
    source: str = ""
    toml_sha256: str = ""
    columns: ColumnMap = field(default_factory=ColumnMap)


# --------------------------------------------------------------------------- subject.toml

def _require(table: dict, key: str, kind, path, where: str = ""):
    if key not in table:
        raise ConfigError(f"missing key '{where}{key}'", path=path)
    value = table[key]
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"'{where}{key}' must be a number, got {value!r}", path=path)
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"'{where}{key}' must be finite, got {value!r}", path=path)
    elif not isinstance(value, kind):
        raise ConfigError(f"'{where}{key}' must be a {kind.__name__}, got {value!r}", path=path)
    return value


def parse_subject_toml(text: str, path="subject.toml") -> dict:
    """Parse and validate the text of a subject.toml.

    Parameters
    ----------
    text : str
        File contents.
    path : path-like
        Used in error messages only.

    Returns
    -------
    dict
        ``subject_id``, ``body_region``, ``protocol`` (dict), ``columns`` (:class:`ColumnMap`),
        ``truth`` (dict or None), ``synthetic`` (bool).

    Raises
    ------
    ConfigError
        Malformed TOML, missing or ill-typed keys, unknown units.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"malformed TOML: {exc}", path=path) from None
    # [sensor]: acquisition metadata (rate, noise, bias), recorded but not used by the fit
    top = {"subject_id", "body_region", "protocol", "columns", "truth", "synthetic", "sensor",
           "notes", "description"}
    unknown = sorted(set(doc) - top)
    if unknown:
        raise ConfigError(f"unknown key '{unknown[0]}' (known: {', '.join(sorted(top))})",
                          path=path)
    subject_id = _require(doc, "subject_id", str, path)
    if not _SAFE_NAME.match(subject_id):
        raise ConfigError(f"subject_id {subject_id!r} must be letters, digits, '_', '-', '.'",
                          path=path)
    body_region = _require(doc, "body_region", str, path)
    proto_in = _require(doc, "protocol", dict, path)
    protocol = {
        "velocity_mm_s": _require(proto_in, "velocity_mm_s", float, path, "protocol."),
        "max_compression_mm": _require(proto_in, "max_compression_mm", float, path, "protocol."),
        "contact_position_mm": 0.0,
    }
    if "contact_position_mm" in proto_in:
        protocol["contact_position_mm"] = _require(proto_in, "contact_position_mm", float, path,
                                                   "protocol.")
    for key in ("velocity_mm_s", "max_compression_mm"):
        if protocol[key] <= 0:
            raise ConfigError(f"'protocol.{key}' must be > 0, got {protocol[key]}", path=path)
    for key, value in proto_in.items():  # keep extra documented fields (hold_s, ...)
        if key not in protocol and isinstance(value, (int, float, str)) \
                and not isinstance(value, bool):
            protocol[key] = value

    cols_in = doc.get("columns", {})
    if not isinstance(cols_in, dict):
        raise ConfigError("'columns' must be a table", path=path)
    kwargs = {}
    known = {"time", "position", "force", "time_unit", "position_unit", "force_unit",
             "position_sign"}
    for key, value in cols_in.items():
        if key not in known:
            raise ConfigError(f"unknown key 'columns.{key}' (known: {', '.join(sorted(known))})",
                              path=path)
        if key == "position_sign":
            if value not in (1, -1) or isinstance(value, bool):
                raise ConfigError("'columns.position_sign' must be 1 or -1", path=path)
            kwargs[key] = float(value)
            continue
        if not isinstance(value, str) or not value:
            raise ConfigError(f"'columns.{key}' must be a non-empty string", path=path)
        if key.endswith("_unit"):
            quantity = key[:-5]
            if value not in UNITS[quantity]:
                raise ConfigError(f"unknown {quantity} unit {value!r} in 'columns.{key}' "
                                  f"(known: {', '.join(UNITS[quantity])})", path=path)
        kwargs[key] = value
    columns = ColumnMap(**kwargs)
    if len({columns.time, columns.position, columns.force}) < 3:
        raise ConfigError("time, position and force must be different columns", path=path)

    truth = doc.get("truth")
    if truth is not None:
        from momsafe_cli.tissue.model import PARAM_NAMES

        if not isinstance(truth, dict):
            raise ConfigError("'truth' must be a table", path=path)
        truth = {n: _require(truth, n, float, path, "truth.") for n in PARAM_NAMES}
    synthetic = doc.get("synthetic", False)
    if not isinstance(synthetic, bool):
        raise ConfigError("'synthetic' must be true or false", path=path)
    return {"subject_id": subject_id, "body_region": body_region, "protocol": protocol,
            "columns": columns, "truth": truth, "synthetic": synthetic}


# --------------------------------------------------------------------------- CSV

def parse_trial_csv(data: bytes, path="trial.csv", columns: ColumnMap | None = None,
                    with_lines: bool = False):
    """Parse and validate the bytes of a trial CSV.

    Parameters
    ----------
    data : bytes
        File contents (UTF-8; a byte-order mark is accepted).
    path : path-like
        Used in error messages only.
    columns : ColumnMap, optional
        Column names and units; the canonical ``time_s,position_mm,force_N`` by default.
    with_lines : bool
        Also return the file line number of each data row.

    Returns
    -------
    t, position, force : numpy.ndarray
        Time [s], position [mm] (sign applied) and raw force [N].
    lines : numpy.ndarray of int
        Only with ``with_lines``: 1-based file line of each sample.

    Raises
    ------
    IngestError
        Empty file, header only, missing columns, ragged rows, non-numeric or non-finite cells,
        non-increasing or duplicated time.  The message names line and column.
    """
    columns = columns or ColumnMap()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise IngestError(f"not UTF-8 text (byte {exc.start})", path=path) from None
    if not text.strip():
        raise IngestError("empty file", path=path)
    if "\x00" in text:
        raise IngestError("contains NUL bytes (not a text CSV)", path=path)
    try:
        rows = csv.reader(io.StringIO(text, newline=""))
        header = next(rows)
        header = [h.strip() for h in header]
        want = {"time": columns.time, "position": columns.position, "force": columns.force}
        index = {}
        for quantity, name in want.items():
            if name not in header:
                raise IngestError(f"missing column '{name}' (header: {','.join(header)})",
                                  path=path, line=1)
            if header.count(name) > 1:
                raise IngestError(f"duplicated column '{name}'", path=path, line=1)
            index[quantity] = header.index(name)
        ncol = len(header)
        values = {q: [] for q in want}
        linenos = []
        lineno = 1
        for row in rows:
            lineno = rows.line_num
            if not row or all(not c.strip() for c in row):
                continue  # blank lines are tolerated
            if len(row) != ncol:
                raise IngestError(f"expected {ncol} fields, got {len(row)}", path=path,
                                  line=lineno)
            for quantity, j in index.items():
                cell = row[j].strip()
                try:
                    x = float(cell)
                except ValueError:
                    raise IngestError(f"non-numeric value {cell[:40]!r}", path=path,
                                      line=lineno, column=want[quantity]) from None
                if not math.isfinite(x):
                    raise IngestError(f"non-finite value {cell[:40]!r}", path=path,
                                      line=lineno, column=want[quantity])
                values[quantity].append(x)
            linenos.append(lineno)
    except csv.Error as exc:
        raise IngestError(f"malformed CSV: {exc}", path=path) from None
    except StopIteration:
        raise IngestError("empty file", path=path) from None
    n = len(values["time"])
    if n == 0:
        raise IngestError("header only, no data rows", path=path)
    if n < 2 * MIN_PRECONTACT_SAMPLES:
        raise IngestError(f"only {n} data rows (need at least {2 * MIN_PRECONTACT_SAMPLES})",
                          path=path)
    t = np.asarray(values["time"]) * columns.factor("time")
    pos = np.asarray(values["position"]) * columns.factor("position") * columns.position_sign
    force = np.asarray(values["force"]) * columns.factor("force")
    for quantity, arr in (("time", t), ("position", pos), ("force", force)):
        if not np.all(np.isfinite(arr)):
            i = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise IngestError(f"value overflows after conversion to {DEFAULT_UNITS[quantity]}",
                              path=path, line=linenos[i], column=want[quantity])
        limit = PLAUSIBLE_LIMITS[quantity]
        if np.any(np.abs(arr) > limit):
            i = int(np.flatnonzero(np.abs(arr) > limit)[0])
            raise IngestError(f"implausible value {arr[i]:.6g} {DEFAULT_UNITS[quantity]} "
                              f"(|value| > {limit:g}; check the units in [columns])",
                              path=path, line=linenos[i], column=want[quantity])
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        what = "duplicated time" if dt[bad[0]] == 0 else "time goes backwards"
        raise IngestError(f"{what} ({values['time'][i]!r} after {values['time'][i - 1]!r})",
                          path=path, line=linenos[i], column=columns.time)
    if with_lines:
        return t, pos, force, np.asarray(linenos, dtype=np.int64)
    return t, pos, force


def preprocess_trial(name, t, position, force, protocol: dict, path="trial.csv",
                     sha256: str = "", lines=None) -> Trial:
    """Compression, bias removal and fit window of a parsed trial.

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
        ``contact_position_mm`` [mm] and ``max_compression_mm`` [mm].
    path : path-like
        Used in error messages only.
    sha256 : str
        Source file hash, stored on the trial.
    lines : array_like of int, optional
        File line of each sample (for error messages).

    Returns
    -------
    Trial

    Raises
    ------
    IngestError
        Never in contact, too few pre-contact samples, compression far beyond the declared maximum.
    """
    delta = position - float(protocol.get("contact_position_mm", 0.0))
    in_contact = np.flatnonzero(delta > 0)
    if in_contact.size == 0:
        raise IngestError(f"never makes contact (peak position {position.max():.3f} mm <= "
                          f"contact position {protocol.get('contact_position_mm', 0.0):g} mm)",
                          path=path)
    first = int(in_contact[0])
    if first < MIN_PRECONTACT_SAMPLES:
        raise IngestError(f"only {first} pre-contact samples before contact (need "
                          f"{MIN_PRECONTACT_SAMPLES} to estimate the sensor bias)", path=path)
    dmax = float(delta.max())
    limit = float(protocol["max_compression_mm"])
    if dmax > MAX_COMPRESSION_TOLERANCE * limit:
        i = int(np.argmax(delta))
        raise IngestError(f"compression {dmax:.2f} mm far beyond the declared maximum "
                          f"{limit:g} mm (t = {t[i]:.4f} s)", path=path,
                          line=None if lines is None else int(lines[i]))
    pre = force[:first]
    bias = float(np.mean(pre))
    noise = float(np.std(pre, ddof=1))
    ipk = int(np.argmax(delta))
    drop = np.flatnonzero(delta[ipk:] < dmax * (1.0 - HOLD_DROP_FRACTION))
    stop = ipk + int(drop[0]) if drop.size else delta.size
    return Trial(name=name, t=np.asarray(t, float), delta=np.asarray(delta, float),
                 force=np.asarray(force - bias, float), sha256=sha256, source=str(path),
                 bias_N=bias, noise_N=noise, fit_start=first - 1, fit_stop=stop)


# --------------------------------------------------------------------------- folders

def is_subject_dir(path) -> bool:
    """True if ``path`` is a folder holding a subject.toml."""
    p = Path(path)
    return p.is_dir() and (p / SUBJECT_FILE).is_file()


def read_subject_dir(path) -> Subject:
    """Read and validate one raw subject folder.

    Parameters
    ----------
    path : path-like
        Folder with subject.toml and one or more ``<trial>.csv``.

    Returns
    -------
    Subject

    Raises
    ------
    ConfigError, IngestError
        The first problem found, naming the file.
    """
    from momsafe_cli.atomic import sha256_file

    folder = Path(path)
    toml_path = folder / SUBJECT_FILE
    if not toml_path.is_file():
        raise IngestError(f"no {SUBJECT_FILE} in subject folder", path=folder)
    raw = toml_path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError("not UTF-8 text", path=toml_path) from None
    meta = parse_subject_toml(text, toml_path)
    csvs = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".csv" and p.is_file())
    if not csvs:
        raise IngestError("subject has no trials (no .csv files)", path=folder)
    trials = []
    for p in csvs:
        if not _SAFE_NAME.match(p.stem):
            raise IngestError("trial file name must be letters, digits, '_', '-', '.'", path=p)
        data = p.read_bytes()
        t, pos, force, lines = parse_trial_csv(data, p, meta["columns"], with_lines=True)
        trial = preprocess_trial(p.stem, t, pos, force, meta["protocol"], p, sha256_file(p),
                                 lines)
        trials.append(trial)
    import hashlib

    return Subject(subject_id=meta["subject_id"], body_region=meta["body_region"],
                   protocol=meta["protocol"], trials=trials, truth=meta["truth"],
                   synthetic=meta["synthetic"], source=str(folder),
                   toml_sha256=hashlib.sha256(raw).hexdigest(), columns=meta["columns"])


def subject_dirs(path) -> list[Path]:
    """Subject folders of a raw tree (or ``[path]`` if it is a subject folder itself).

    Raises
    ------
    InputError
        ``path`` does not exist or holds no subject folder.
    """
    p = Path(path)
    if not p.exists():
        raise InputError("no such file or directory", path=path)
    if is_subject_dir(p):
        return [p]
    if not p.is_dir():
        raise InputError("not a subject folder, raw tree or store", path=path)
    dirs = sorted(d for d in p.iterdir() if d.is_dir() and not d.name.startswith("."))
    if not dirs:
        raise InputError(f"no subject folders (each needs a {SUBJECT_FILE})", path=path)
    return dirs


def is_store(path) -> bool:
    """True if ``path`` is an HDF5 file."""
    p = Path(path)
    if not p.is_file():
        return False
    with open(p, "rb") as fh:
        return fh.read(8) == b"\x89HDF\r\n\x1a\n"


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
        from momsafe_cli.store import read_store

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
    from momsafe_cli.errors import MomsafeError

    subjects, failures = [], []
    for d in dirs:
        try:
            subjects.append(read_subject_dir(d))
        except MomsafeError as exc:
            failures.append((str(d), exc))
    seen = {}
    for s in subjects:
        if s.subject_id in seen:
            failures.append((s.source, ConfigError(
                f"duplicate subject_id {s.subject_id!r} (also in {seen[s.subject_id]})",
                path=Path(s.source) / SUBJECT_FILE)))
        seen.setdefault(s.subject_id, s.source)
    dup = {Path(f[0]) for f in failures}
    subjects = [s for s in subjects if Path(s.source) not in dup]
    return subjects, failures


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
