"""A map's files: ``map.csv`` (one row per cell and strategy) and ``map.h5`` (one table per
strategy, the axes as dimension scales with units), both written atomically."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pandas as pd

from momsafe_cli.atomic import atomic_path
from momsafe_cli.errors import InputError
from momsafe_cli.maps.grid import FIELDS, MapSpec

MAP_FORMAT = "momsafe-map/1"
#: Units of the per-cell figures (``map.h5`` attribute ``units``).
FIELD_UNITS = {"delivered_over_L_index": "-", "peak_contact_momentum_Ns": "N*s",
               "peak_contact_momentum_x_Ns": "N*s", "peak_contact_momentum_y_Ns": "N*s",
               "L_index_Ns": "N*s", "peak_estimated_momentum_Ns": "N*s", "peak_force_N": "N",
               "force_limit_N": "N", "force_over_limit": "-", "final_force_N": "N",
               "first_contact_s": "s", "engaged_s": "s", "max_retreat_mm": "mm", "end_s": "s",
               "free_motion_peak_estimated_momentum_Ns": "N*s", "observer_rms_error_Ns": "N*s"}
_TEXT = ("outcome", "outcome_reason", "error")
_FLAGS = ("safe", "criterion_met", "force_criterion_met")


def map_frame(spec: MapSpec, rows: list[dict]) -> pd.DataFrame:
    """The map's table: strategy, the axes, then :data:`FIELDS`, strategies in ``spec``'s order
    and cells in C order."""
    names = [a.name for a in spec.axes]
    frame = pd.DataFrame(rows, columns=["strategy", *names, *FIELDS])
    order = {s: i for i, s in enumerate(spec.strategies)}
    return frame.sort_values("strategy", key=lambda c: c.map(order), kind="stable") \
        .reset_index(drop=True)


def write_csv(frame: pd.DataFrame, path) -> None:
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False, float_format="%.6g")


def write_h5(spec: MapSpec, frame: pd.DataFrame, path) -> None:
    """``map.h5``: ``/axes/<name>`` (dimension scales, attribute ``units``) and
    ``/<strategy>/<field>`` arrays of the map's shape, attached to the axes."""
    shape = spec.shape
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as h5:
        h5.attrs["format"] = MAP_FORMAT
        h5.attrs["spec"] = json.dumps(spec.to_dict())
        scales = []
        for axis in spec.axes:
            data = (np.array(axis.values, dtype=h5py.string_dtype()) if axis.categorical
                    else np.asarray(axis.values, dtype=float))
            ds = h5.create_dataset(f"axes/{axis.name}", data=data)
            ds.attrs["units"] = axis.unit
            ds.make_scale(axis.name)
            scales.append(ds)
        for strategy in spec.strategies:
            part = frame[frame["strategy"] == strategy]
            group = h5.create_group(strategy)
            for name in FIELDS:
                col = part[name]
                if name in _TEXT:
                    data = np.array(col.fillna("").astype(str).tolist(),
                                    dtype=h5py.string_dtype()).reshape(shape)
                elif name in _FLAGS:
                    data = col.fillna(False).astype(bool).to_numpy().reshape(shape)
                else:
                    data = pd.to_numeric(col, errors="coerce").to_numpy(float).reshape(shape)
                ds = group.create_dataset(name, data=data)
                ds.attrs["units"] = FIELD_UNITS.get(name, "")
                for i, scale in enumerate(scales):
                    ds.dims[i].attach_scale(scale)


def read_h5(path) -> tuple[MapSpec, dict]:
    """``(spec, {strategy: {field: array}})`` of a ``map.h5``."""
    try:
        with h5py.File(path, "r") as h5:
            if h5.attrs.get("format") != MAP_FORMAT:
                raise InputError("not a momsafe map file", path=path)
            spec = MapSpec.from_dict(json.loads(h5.attrs["spec"]))
            data = {s: {name: h5[s][name][()] for name in h5[s]} for s in spec.strategies}
    except OSError as exc:
        raise InputError(f"cannot read the map file: {exc}", path=path) from None
    return spec, data
