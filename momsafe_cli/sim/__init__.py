"""Closed-loop clamping simulation (docs/model.md §4–6).

Public API::

    from momsafe_cli.sim import SimConfig, simulate, simulate_batch, sweep, load_run
    res = simulate(SimConfig(strategy="adjust"))
    res.summary, res.signals["L_hat"], res.to_dataframe(), res.save_h5("run.h5")

The names are imported from their modules on first use, so describing a run
(:class:`SimConfig`, the scenarios, a run file's summary) does not import the compiled loop.
"""

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # for the type checker and the import graph of pipeline/sources.py
    from momsafe_cli.sim.closed_loop import case_config, simulate, simulate_batch, sweep  # noqa: F401
    from momsafe_cli.sim.config import STRATEGIES, SimConfig  # noqa: F401
    from momsafe_cli.sim.result import SUMMARY_KEYS, SimResult, load_run  # noqa: F401
    from momsafe_cli.sim.scenario import (  # noqa: F401
        ScenarioConfig,
        Segment,
        get_scenario,
        paper_clamp,
    )

#: Public name -> its module in this package.
_HOMES = {
    **dict.fromkeys(("case_config", "simulate", "simulate_batch", "sweep"), "closed_loop"),
    **dict.fromkeys(("STRATEGIES", "SimConfig"), "config"),
    **dict.fromkeys(("SUMMARY_KEYS", "SimResult", "load_run"), "result"),
    **dict.fromkeys(("ScenarioConfig", "Segment", "get_scenario", "paper_clamp"), "scenario"),
}
__all__ = sorted(_HOMES)


def __getattr__(name: str):
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_HOMES[name]}"), name)
