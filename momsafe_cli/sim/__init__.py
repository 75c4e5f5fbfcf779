"""Closed-loop clamping simulation (MODEL.md §4–6).

Public API::

    from momsafe_cli.sim import SimConfig, simulate, simulate_batch, sweep, load_run
    res = simulate(SimConfig(strategy="adjust"))
    res.summary, res.signals["L_hat"], res.to_dataframe(), res.save_h5("run.h5")

Describing a run (:class:`SimConfig`, the scenarios, a run file's summary) does not import
the compiled loop: the functions that run it are imported on first use.
"""

from typing import TYPE_CHECKING

from momsafe_cli.sim.config import STRATEGIES, SimConfig  # noqa: F401
from momsafe_cli.sim.result import SUMMARY_KEYS, SimResult, load_run  # noqa: F401
from momsafe_cli.sim.scenario import ScenarioConfig, Segment, get_scenario, paper_clamp  # noqa: F401

if TYPE_CHECKING:
    from momsafe_cli.sim.closed_loop import case_config, simulate, simulate_batch, sweep  # noqa: F401

#: The names that run the compiled loop (momsafe_cli/sim/closed_loop.py).
_RUNNERS = ("case_config", "simulate", "simulate_batch", "sweep")


def __getattr__(name: str):
    if name in _RUNNERS:
        from momsafe_cli.sim import closed_loop

        return getattr(closed_loop, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
