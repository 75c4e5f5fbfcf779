"""The result of a closed-loop run, and its HDF5 run file (written atomically)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from momsafe_cli.atomic import atomic_path, write_text_atomic
from momsafe_cli.errors import InputError, quote
from momsafe_cli.jsonsafe import json_ready  # noqa: F401  (re-exported: sim.result.json_ready)
from momsafe_cli.sim.slots import SIGNALS

#: Version of the run-file layout.
RUN_FORMAT = "momsafe-run/1"

#: Keys of the JSON summary, in order.
SUMMARY_KEYS = ("scenario", "strategy", "compensator", "L_index_Ns",
                "free_motion_rms_error_mm", "free_motion_max_error_mm",
                "peak_contact_momentum_Ns", "peak_estimated_momentum_Ns", "adjust_engaged_s",
                "peak_force_N", "final_force_N", "final_force_range_N", "contact_end",
                "contact_share", "chatter_frequency_Hz", "oscillation_frequency_Hz",
                "final_position_mm",
                "observer_rms_error_Ns",
                "free_motion_peak_estimated_momentum_Ns", "steady_contact_error_mm",
                "outcome", "outcome_reason", "end_s", "first_contact_s", "engaged_s",
                "peak_contact_momentum_per_axis_Ns", "criterion_met", "force_limit_N",
                "force_criterion_met", "max_retreat_mm", "environment", "tissue_scale",
                "body_region", "dt_s")


@dataclass
class SimResult:
    """A closed-loop run.

    Attributes
    ----------
    t : numpy.ndarray
        Sample times [s] (every ``record_dt``).
    signals : dict of str -> numpy.ndarray
        Named signals, shape (n,) or (n, 2); see :attr:`units` (``slots.SIGNALS``).
    units : dict of str -> str
        Unit of every signal.
    summary : dict
        The figures of merit (the ``momsafe simulate --json`` record, keys
        :data:`SUMMARY_KEYS`).
    diagnostics : dict
        Further figures: first contact, safe-stop time, observer peak error, false-alarm
        margin, final speed, steps, wall time.
    config : dict
        The run's configuration (``SimConfig.to_dict()``).
    success : bool
        False if the state diverged (then ``message`` says when).
    message : str
        Human-readable status.
    """

    t: np.ndarray
    signals: dict
    units: dict
    summary: dict
    diagnostics: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    success: bool = True
    message: str = "ok"

    def __getitem__(self, name):
        return self.signals[name]

    def to_dataframe(self):
        """Signals as a pandas DataFrame indexed by t [s]; 2-vectors split into ``name_x``/``_y``
        (joint signals ``name_1``/``_2``); units in ``df.attrs["units"]``."""
        import pandas as pd  # heavy (~0.25 s): imported only when asked for

        cols = {}
        units = {}
        for name, arr in self.signals.items():
            if name == "t":
                continue
            if arr.ndim == 1:
                cols[name] = arr
                units[name] = self.units[name]
            else:
                sfx = ("1", "2") if name in ("theta", "dtheta", "tau") else ("x", "y")
                for j, s in enumerate(sfx):
                    cols[f"{name}_{s}"] = arr[:, j]
                    units[f"{name}_{s}"] = self.units[name]
        df = pd.DataFrame(cols, index=pd.Index(self.t, name="t"))
        df.attrs["units"] = units
        return df

    def save_h5(self, path) -> Path:
        """Write the run file atomically (temporary file, then rename).

        Layout: dataset ``/t`` and ``/signals/<name>`` (attribute ``units``,
        ``description``); root attributes ``format``, ``summary``, ``diagnostics``,
        ``config`` (JSON) and ``success``, ``message``.
        """
        import h5py  # heavy (~0.1 s): imported only to read or write a run file

        desc = {name: d for name, _w, _u, d in SIGNALS}
        with atomic_path(path, suffix=".h5.tmp") as tmp, h5py.File(tmp, "w") as f:
            f.attrs["format"] = RUN_FORMAT
            f.attrs["summary"] = json.dumps(json_ready(self.summary))
            f.attrs["diagnostics"] = json.dumps(json_ready(self.diagnostics))
            f.attrs["config"] = json.dumps(json_ready(self.config))
            f.attrs["success"] = bool(self.success)
            f.attrs["message"] = self.message
            d = f.create_dataset("t", data=self.t)
            d.attrs["units"] = "s"
            grp = f.create_group("signals")
            for name, arr in self.signals.items():
                ds = grp.create_dataset(name, data=arr, compression="gzip",
                                        compression_opts=4, shuffle=True)
                ds.attrs["units"] = self.units[name]
                ds.attrs["description"] = desc.get(name, "")
        return Path(path)

    def record(self) -> dict:
        """The summary with diagnostics, success and message (JSON-ready): what a pipeline
        stores beside each run file."""
        return json_ready(dict(self.summary, diagnostics=self.diagnostics,
                               success=self.success, message=self.message))

    def save_summary_json(self, path) -> Path:
        """Write the JSON summary (the ``--json`` record) atomically."""
        return write_text_atomic(path, json.dumps(json_ready(self.summary), indent=2) + "\n")

    @classmethod
    def load(cls, path) -> SimResult:
        """Read a run file written by :meth:`save_h5`."""
        return load_run(path)


def load_run(path) -> SimResult:
    """Read a run file (signals, units, summary, diagnostics, configuration).

    Raises
    ------
    InputError
        If the file is missing or not a momsafe run file.
    """
    import h5py  # heavy (~0.1 s): imported only to read or write a run file

    p = Path(path)
    if not p.is_file():
        raise InputError("run file not found", path=path)
    try:
        with h5py.File(p, "r") as f:
            if f.attrs.get("format") != RUN_FORMAT:
                raise InputError(f"not a momsafe run file (format {quote(f.attrs.get('format'))})",
                                 path=path)
            signals = {name: ds[()] for name, ds in f["signals"].items()}
            # ``units`` as in the store; run files written before spelt it ``unit``
            units = {name: str(ds.attrs.get("units", ds.attrs.get("unit")))
                     for name, ds in f["signals"].items()}
            return SimResult(t=f["t"][()], signals=signals, units=units,
                             summary=json.loads(f.attrs["summary"]),
                             diagnostics=json.loads(f.attrs["diagnostics"]),
                             config=json.loads(f.attrs["config"]),
                             success=bool(f.attrs["success"]), message=str(f.attrs["message"]))
    except OSError as exc:
        raise InputError(f"cannot read run file: {exc}", path=path) from None
    except (KeyError, ValueError) as exc:   # a damaged file: missing group, attribute, JSON
        raise InputError(f"damaged run file ({type(exc).__name__}: {exc})", path=path) from None
