"""The simulate stage: one closed-loop run of a scenario, a strategy and a tissue
(``momsafe simulate``; docs/model.md §4–6).

:func:`~momsafe_cli.sim.inputs.sim_config` turns the stage's plain inputs into a
:class:`~momsafe_cli.sim.SimConfig`; :func:`simulate` runs it and writes the run file and its
JSON summary.
"""

from __future__ import annotations

import json
import logging
import time

from momsafe_cli.atomic import write_text_atomic
from momsafe_cli.sim import SimConfig, SimResult
from momsafe_cli.sim import simulate as run_closed_loop
from momsafe_cli.sim.inputs import sim_config
from momsafe_cli.stages.criteria import read_criteria

log = logging.getLogger(__name__)


def simulate(config: SimConfig, *, check_step: bool = False, out=None,
             summary_out=None) -> SimResult:
    """Run ``config``; write the run file (``out``, HDF5) and its JSON summary (``summary_out``)
    atomically when given.

    Parameters
    ----------
    config : SimConfig
        The run (:func:`~momsafe_cli.sim.inputs.sim_config`).
    check_step : bool
        Also run at dt/2 and record the change of the peak contact momentum (docs/model.md §6).
    out, summary_out : path-like, optional
        Run file and summary JSON to write.
    """
    started = time.perf_counter()
    if config.step_warning:
        log.warning("%s", config.step_warning)
    res = run_closed_loop(config, check_step=check_step)
    s = res.summary
    log.info("ran %s, strategy %s, compensator %s, tissue %s, L_index %s N*s, %.4g s at "
             "dt %.3g s%s: peak |L_c| %s N*s, final force %s N in %.2f s", config.scenario.name,
             config.strategy, "on" if config.compensator else "off", config.tissue_source,
             list(config.l_index), config.scenario.duration, config.dt,
             " (and dt/2)" if check_step else "", _g(s.get("peak_contact_momentum_Ns")),
             _g(s.get("final_force_N")), time.perf_counter() - started)
    written = []
    if out is not None:
        res.save_h5(out)
        written.append(str(out))
    if summary_out is not None:
        write_text_atomic(summary_out, json.dumps(res.record(), indent=1, sort_keys=True))
        written.append(str(summary_out))
    if written:
        log.info("wrote %s", " and ".join(written))
    return res


def _g(value) -> str:
    return "n/a" if value is None else f"{value:.4g}"


def simulate_task(tissue, criteria_file: str, case: str, scenario: str, dt, out_h5: str,
                  out_json: str, tissue_scale: float = 1.0) -> dict:
    """One pipeline simulate item: a case with step halving, its run file and summary."""
    criterion, inputs = read_criteria(criteria_file)
    config = sim_config(criterion=criterion, tissue=tissue, case=case, scenario=scenario, dt=dt,
                        body_region=inputs.get("body_region"), tissue_scale=tissue_scale)
    res = simulate(config, check_step=True, out=out_h5, summary_out=out_json)
    return {k: res.summary[k] for k in ("peak_force_N", "final_force_N")}
