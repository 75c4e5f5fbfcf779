"""Validated subjects and trials, and the HDF5 store of ``momsafe ingest`` (docs/model.md §1.1).

:class:`Trial` and :class:`Subject` are the records every stage after ingest works on (t [s],
compression δ [mm], bias-free force [N]: the units of docs/model.md); :mod:`momsafe_cli.rawdata`
builds them from lab files, :func:`read_store` from a store.  They live here, below both, so that
neither module imports the other's internals.

Layout::

    /                                   attrs: format, format_version, fingerprint (JSON), source,
                                               sources (JSON)
    /subjects/<subject>                 attrs: subject_id, body_region, protocol (JSON),
                                               truth (JSON or "null"), synthetic, source,
                                               toml_sha256
    /subjects/<subject>/trials/<trial>  datasets t [s], delta [mm], force [N] (bias removed),
                                        each with a ``units`` attribute; attrs: source, sha256,
                                        bias_N, noise_N, fit_start, fit_stop, sample_rate_hz,
                                        protocol (JSON, only for a trial with its own protocol)
    /subjects/<subject>/fit             attrs: fit_json (the subject's fit.json), written by fit

The *fingerprint* lists every subject's subject.toml hash and every trial's source sha256: the
content of the raw data, wherever it lies (the report's input hash).  *sources* lists where
each subject came from: its folder's name, i.e. its path relative to the raw root.
Re-ingesting sources with the same fingerprint and sources leaves the file untouched (not even
rewritten); a renamed subject folder rewrites it.
Every write goes to a temporary file renamed onto the target
(:func:`momsafe_cli.atomic.atomic_path`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from momsafe_cli import __version__
from momsafe_cli.atomic import atomic_path, guard_not_raw
from momsafe_cli.errors import IngestError, quote

STORE_FORMAT = "momsafe-store"
STORE_FORMAT_VERSION = 1
#: The ``units`` attribute of each trial dataset (the units of docs/model.md).
_UNITS = {"t": "s", "delta": "mm", "force": "N"}
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


@dataclass
class Trial:
    """One compression trial after validation and bias removal.

    Attributes
    ----------
    name : str
        Trial name (source file stem).
    t : numpy.ndarray
        Sample times [s].
    delta : numpy.ndarray
        Compression δ = position − contact position [mm] (<= 0 out of contact).
    force : numpy.ndarray
        Compressive force with the sensor bias removed [N].
    sha256 : str
        sha256 of the source file's bytes.
    source : str
        Source file path as given.
    bias_N : float
        Removed sensor bias [N] (0 for a tared trial).
    noise_N : float
        Standard deviation of the pre-contact force (sensor noise estimate) [N]; NaN when there
        are too few pre-contact samples (a tared trial starting at contact).
    fit_start, fit_stop : int
        Slice of samples from the last pre-contact sample (or the first sample, when the trial
        starts in contact) through the end of the hold.
    protocol : dict
        This trial's own protocol (``velocity_mm_s`` [mm/s], ``max_compression_mm`` [mm], ...)
        when subject.toml overrides the subject's in ``[trials.<name>]``; empty otherwise.
    detected : dict
        What the reader found in the source file (encoding, delimiter, units, sampling rate,
        contact time, ramp velocity, depth); not stored.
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
    protocol: dict = field(default_factory=dict)
    detected: dict = field(default_factory=dict)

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
        A body region of the ISO/TS 15066 body model (:mod:`momsafe_cli.criteria`).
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

    def trial_protocol(self, trial: Trial) -> dict:
        """The protocol ``trial`` was recorded with: its own, else the subject's."""
        return trial.protocol or self.protocol


def is_store(path) -> bool:
    """True if ``path`` is an HDF5 file."""
    p = Path(path)
    if not p.is_file():
        return False
    with open(p, "rb") as fh:
        return fh.read(8) == _HDF5_MAGIC


def fingerprint(subjects) -> str:
    """JSON fingerprint of the sources of ``subjects`` (subject.toml and trial sha256)."""
    items = sorted(
        [s.subject_id, s.toml_sha256, sorted([tr.name, tr.sha256] for tr in s.trials)]
        for s in subjects)
    return json.dumps(items, separators=(",", ":"))


def source_names(subjects) -> str:
    """JSON list of [subject_id, subject folder name] (the folder's path relative to the raw
    root, one level below it): where each subject came from, kept beside the fingerprint."""
    return json.dumps(sorted([s.subject_id, Path(s.source).name] for s in subjects),
                      separators=(",", ":"))


def _store_format(path):
    """(format, version) of an HDF5 file's root attributes, or None if it is not HDF5."""
    try:
        with h5py.File(path, "r") as h5:
            version = h5.attrs.get("format_version")
            return h5.attrs.get("format"), None if version is None else int(version)
    except (OSError, ValueError, TypeError):
        return None


def stored_fingerprint(path) -> tuple[str, str] | None:
    """The fingerprint and the sources (:func:`source_names`) of an existing store of the
    current format, else None."""
    p = Path(path)
    if not p.is_file() or _store_format(p) != (STORE_FORMAT, STORE_FORMAT_VERSION):
        return None
    with h5py.File(p, "r") as h5:
        return str(h5.attrs.get("fingerprint", "")), str(h5.attrs.get("sources", ""))


def write_store(subjects, path, source: str = "", *, overwrite: bool = False) -> str:
    """Write validated subjects to an HDF5 store, atomically.

    Parameters
    ----------
    subjects : list of Subject
        Validated subjects (see :mod:`momsafe_cli.rawdata`).
    path : path-like
        Store file (must not be under data/raw).
    source : str
        Where the subjects came from (recorded as an attribute).
    overwrite : bool
        Replace ``path`` even when it is not a momsafe store: only for a file the caller knows
        momsafe wrote (a run folder's store, listed in its stamp) and that is now damaged.
        Otherwise an existing file that is not a momsafe store is refused, never replaced.

    Returns
    -------
    str
        ``"unchanged"`` if the store already holds exactly these sources, from the same
        folders (file not touched), else ``"written"``.
    """
    guard_not_raw(path)
    p = Path(path)
    if p.exists() and not overwrite and \
            (not p.is_file() or (_store_format(p) or (None,))[0] != STORE_FORMAT):
        raise IngestError("exists and is not a momsafe store; refusing to overwrite it "
                          "(choose another -o)", path=path)
    fp, names = fingerprint(subjects), source_names(subjects)
    if stored_fingerprint(path) == (fp, names):
        return "unchanged"
    with atomic_path(path, suffix=".h5.tmp") as tmp, h5py.File(tmp, "w") as h5:
        h5.attrs["format"] = STORE_FORMAT
        h5.attrs["format_version"] = STORE_FORMAT_VERSION
        h5.attrs["fingerprint"] = fp
        h5.attrs["source"] = str(source)
        h5.attrs["sources"] = names
        h5.attrs["created_by"] = f"momsafe {__version__}"
        root = h5.create_group("subjects")
        for s in subjects:
            g = root.create_group(s.subject_id)
            g.attrs["subject_id"] = s.subject_id
            g.attrs["body_region"] = s.body_region
            g.attrs["protocol"] = json.dumps(s.protocol)
            g.attrs["truth"] = json.dumps(s.truth)
            g.attrs["synthetic"] = bool(s.synthetic)
            g.attrs["source"] = str(s.source)
            g.attrs["toml_sha256"] = s.toml_sha256
            tg = g.create_group("trials")
            for tr in s.trials:
                d = tg.create_group(tr.name)
                for name, unit in _UNITS.items():
                    ds = d.create_dataset(name, data=np.asarray(getattr(tr, name), float),
                                          compression="gzip", compression_opts=4,
                                          shuffle=True)
                    ds.attrs["units"] = unit
                d.attrs["source"] = tr.source
                d.attrs["sha256"] = tr.sha256
                d.attrs["bias_N"] = float(tr.bias_N)
                d.attrs["noise_N"] = float(tr.noise_N)
                d.attrs["fit_start"] = int(tr.fit_start)
                d.attrs["fit_stop"] = int(tr.fit_stop)
                d.attrs["sample_rate_hz"] = tr.sample_rate_hz
                d.attrs["n_samples"] = int(tr.t.size)
                if tr.protocol:
                    d.attrs["protocol"] = json.dumps(tr.protocol)
    return "written"


def read_store(path, subject_ids=None):
    """Subjects from a store written by :func:`write_store`.

    Parameters
    ----------
    path : path-like
        Store file.
    subject_ids : iterable of str, optional
        Read only these subjects (default: all), e.g. one per worker in a batch.

    Returns
    -------
    list of Subject

    Raises
    ------
    IngestError
        Not a momsafe store, or a malformed one.
    """
    subjects = []
    try:
        with h5py.File(path, "r") as h5:
            if h5.attrs.get("format") != STORE_FORMAT:
                raise IngestError("not a momsafe store (missing format attribute)", path=path)
            version = h5.attrs.get("format_version")
            if version is None or int(version) != STORE_FORMAT_VERSION:
                raise IngestError(f"store from an older or unknown format version "
                                  f"({None if version is None else int(version)}; this momsafe "
                                  f"reads version {STORE_FORMAT_VERSION}); re-run momsafe ingest "
                                  "to rewrite it", path=path)
            if "subjects" not in h5:
                raise IngestError("store has no /subjects group", path=path)
            wanted = None if subject_ids is None else set(subject_ids)
            for sid, g in h5["subjects"].items():
                if wanted is not None and sid not in wanted:
                    continue
                trials = []
                for name, d in g["trials"].items():
                    for ds, unit in _UNITS.items():
                        if d[ds].attrs.get("units") != unit:
                            raise IngestError(f"trial {sid}/{name}: dataset {ds} has units "
                                              f"{quote(d[ds].attrs.get('units'))}, expected "
                                              f"{quote(unit)}", path=path)
                    trials.append(Trial(
                        name=name, t=d["t"][()], delta=d["delta"][()], force=d["force"][()],
                        sha256=str(d.attrs["sha256"]), source=str(d.attrs["source"]),
                        bias_N=float(d.attrs["bias_N"]), noise_N=float(d.attrs["noise_N"]),
                        fit_start=int(d.attrs["fit_start"]), fit_stop=int(d.attrs["fit_stop"]),
                        protocol=json.loads(d.attrs.get("protocol", "{}"))))
                if not trials:
                    raise IngestError(f"subject {sid} has no trials", path=path)
                subjects.append(Subject(
                    subject_id=str(g.attrs["subject_id"]), body_region=str(g.attrs["body_region"]),
                    protocol=json.loads(g.attrs["protocol"]), trials=trials,
                    truth=json.loads(g.attrs["truth"]), synthetic=bool(g.attrs["synthetic"]),
                    source=str(path), toml_sha256=str(g.attrs["toml_sha256"])))
    except IngestError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise IngestError(f"malformed store: {exc}", path=path) from None
    if not subjects:
        raise IngestError("store holds no subjects", path=path)
    return subjects
