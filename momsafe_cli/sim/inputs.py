"""A run's configuration from plain inputs: a tissue name or fit file, a criterion record, a
case or strategy, a velocity, a sweep point (docs/model.md §4–6).

:func:`sim_config` is the one place where those inputs (of ``momsafe simulate``, the pipeline's
simulate and sweep stages, the robustness map's cells) become a :class:`SimConfig`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from momsafe_cli.control.controller import PAPER_GAINS, Gains
from momsafe_cli.criteria import l_index_at
from momsafe_cli.errors import ConfigError
from momsafe_cli.sim.closed_loop import case_config
from momsafe_cli.sim.config import NonIdeal, SimConfig
from momsafe_cli.sim.scenario import get_scenario
from momsafe_cli.tissue.fit import load_fit_json
from momsafe_cli.tissue.model import PARAM_NAMES, TABLE_I, TissueParams

#: Names that select the paper's Table I tissue instead of a fit file.
TABLE_I_NAMES = ("table1", "table-i", "paper")

#: Gain names in pipeline files and sweep points -> :class:`Gains` fields.
GAIN_NAMES = {"Kp": "kp", "Kd": "kd", "K1": "k1", "K2": "k2", "gc": "gc"}


def load_tissue(spec) -> tuple[TissueParams, str, dict | None]:
    """Tissue parameters, a source label and the fit document, from a name or a fit file.

    Parameters
    ----------
    spec : str, path-like or None
        ``None`` or ``"table1"`` (paper Table I), or a ``fit.json`` of the rate-form model.

    Returns
    -------
    params : TissueParams
    source : str
        ``"table1"`` or ``"fit:<subject>"``.
    doc : dict or None
        The fit document (for Monte Carlo draws), None for Table I.
    """
    if spec is None or str(spec).lower() in TABLE_I_NAMES:
        return TABLE_I, "table1", None
    params, doc = load_fit_json(spec, require_model="ode")
    return params, f"fit:{doc.get('subject', '?')}", doc


def gains_with(values: dict, base: Gains = PAPER_GAINS) -> Gains:
    """``base`` with the gains named in ``values`` (pipeline names ``Kp`` .. ``gc``) replaced;
    a per-axis gain given as one number applies to both axes."""
    changes: dict[str, Any] = {GAIN_NAMES[k]: (v if k == "gc" else (v, v))
               for k, v in values.items() if k in GAIN_NAMES}
    return dataclasses.replace(base, **changes) if changes else base


def draw_tissue(fit_doc: dict, seed: int) -> TissueParams:
    """Draw tissue parameters from a fit's uncertainty: a log-normal around the fitted values.

    In log space each parameter has σ_i = (ln hi − ln lo) / (2 · 1.96) from its 95 % CI and the
    draws are correlated with the fit's log-parameter correlation matrix (``fit.json``
    ``correlation``; γ2 and c2 are typically strongly correlated, so independent draws would
    exaggerate the spread of the force curve).  Without a usable correlation matrix the draws
    are independent; a parameter without a usable CI keeps its fitted value.

    Parameters
    ----------
    fit_doc : dict
        A ``fit.json`` document.
    seed : int
        Seed of the draw [-].
    """
    value = np.array([float(fit_doc["params"][n]["value"]) for n in PARAM_NAMES])
    sigma = np.zeros(len(PARAM_NAMES))
    for i, name in enumerate(PARAM_NAMES):
        lo, hi = fit_doc["params"][name].get("ci95") or (None, None)
        if lo and hi and 0 < lo < hi:
            sigma[i] = (math.log(hi) - math.log(lo)) / (2 * 1.96)
    z = np.random.default_rng(seed).standard_normal(len(PARAM_NAMES))
    corr = np.asarray(fit_doc.get("correlation") or np.eye(len(PARAM_NAMES)), dtype=float)
    try:
        z = np.linalg.cholesky(corr) @ z
    except np.linalg.LinAlgError:
        pass  # not positive definite (e.g. a degenerate fit): independent draws
    return TissueParams.from_array(value * np.exp(sigma * z))


def sim_config(*, criterion: dict, tissue=None, case: str | None = None,
               strategy: str = "adjust", compensator: bool = True,
               scenario: str = "paper-clamp", velocity: float | None = None,
               duration: float | None = None, dt: float | None = None,
               record_dt: float | None = None, point: dict | None = None,
               tissue_scale: float = 1.0, body_region: str | None = None,
               nonideal: NonIdeal | None = None) -> SimConfig:
    """The configuration of one run from the stage's plain inputs.

    Parameters
    ----------
    criterion : dict
        A criterion record (:func:`momsafe_cli.criteria.criterion_record`); L_index is taken at
        the run's contact velocity.
    tissue : str, path-like or None
        See :func:`load_tissue`.
    case : str, optional
        A comparison case (``adjust``, ``none``, ``no-compensator``, ``safe-stop``); overrides
        ``strategy`` and ``compensator``.
    strategy : str
        Safety strategy (without ``case``).
    compensator : bool
        External-momentum compensator on (without ``case``).
    scenario : str
        Scenario name.
    velocity : float, optional
        Contact velocity v_c [m/s] (the approach speed); default the criterion's.
    duration, dt, record_dt : float, optional
        Simulated time, control step and recording spacing [s] (defaults: the scenario's and
        :class:`SimConfig`'s; without ``dt`` the step is the one that resolves the contact,
        docs/model.md §5.2, a given ``dt`` is kept).
    point : dict, optional
        A sweep point: ``v_c_m_s`` [m/s], ``l_index_Ns`` [N*s], ``tissue_scale`` [-], tissue
        parameters by name, gains by pipeline name, ``mc``/``mc_seed`` (a Monte Carlo draw
        from the fit).
    tissue_scale : float
        Multiplies the environment's stiffness (γ1..γ3, or k) [-].
    body_region : str, optional
        ISO/TS 15066 region of the environment (spring k, free mass m_H, F_max); default the
        criterion's region, else the upper arm.
    nonideal : NonIdeal, optional
        Sensor, actuator and model non-idealities (default none).
    """
    point = point or {}
    params, source, doc = load_tissue(tissue)
    v_c = float(point.get("v_c_m_s", velocity if velocity is not None else criterion["v_c_m_s"]))
    l_index = l_index_at(criterion, v_c)
    if "l_index_Ns" in point:
        l_index = (point["l_index_Ns"], point["l_index_Ns"])
    if "mc" in point:
        if doc is None:
            raise ConfigError("a Monte Carlo sweep needs fitted tissue ([simulate] tissue = 'fit')")
        params = draw_tissue(doc, point["mc_seed"])
        source += f":mc{point['mc']}"
    values = {n: point[n] for n in PARAM_NAMES if n in point}
    if values:
        params = TissueParams(**{**params.to_dict(), **values})
    scenario_kw: dict[str, float] = {"approach_speed": v_c}
    if duration is not None:
        scenario_kw["duration"] = duration
    steps: dict[str, Any] = {k: v for k, v in (("dt", dt), ("record_dt", record_dt))
                             if v is not None}
    steps["auto_step"] = dt is None
    base = SimConfig(scenario=get_scenario(scenario, **scenario_kw), tissue=params,
                     tissue_source=source, strategy=strategy, compensator=compensator,
                     l_index=tuple(float(x) for x in l_index), gains=gains_with(point),
                     criteria=criterion,
                     tissue_scale=float(point.get("tissue_scale", tissue_scale)),
                     body_region=body_region,
                     nonideal=nonideal or NonIdeal(), **steps)
    return case_config(case, base) if case is not None else base
