"""The criteria stage: the momentum limit L_index and its provenance (``momsafe criteria``)."""

from __future__ import annotations

import json
import logging

from momsafe_cli.atomic import write_text_atomic
from momsafe_cli.criteria import criterion_record

log = logging.getLogger(__name__)


def criteria(inputs: dict, out=None) -> dict:
    """The criterion record of ``inputs`` (:func:`momsafe_cli.criteria.criterion_inputs`' form),
    with those inputs under ``"inputs"``; written atomically to ``out`` as JSON when given.

    Parameters
    ----------
    inputs : dict
        ``velocity_m_s`` [m/s], ``contact`` and one of ``l_index_Ns`` [N*s], ``energy_J`` [J],
        ``body_region``.
    out : path-like, optional
        JSON file to write (``criteria.json`` of a run directory).
    """
    record = criterion_record(inputs)
    record["inputs"] = dict(inputs)
    energy = record.get("E_index_J")
    log.info("%sv_c %.6g m/s -> L_index %s N*s (%s)",
             "" if energy is None else f"E_index {energy:.6g} J at ", record["v_c_m_s"],
             record["L_index_Ns"], record["source"])
    if out is not None:
        write_text_atomic(out, json.dumps(record, indent=1, sort_keys=True))
        log.info("wrote %s", out)
    return record


def read_criteria(path) -> tuple[dict, dict]:
    """A criterion record written by :func:`criteria`, and its ``inputs`` (removed from it)."""
    with open(path, encoding="utf-8") as fh:
        record = json.load(fh)
    return record, record.pop("inputs", None) or {}
