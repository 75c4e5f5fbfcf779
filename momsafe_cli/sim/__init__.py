"""Closed-loop clamping simulation (MODEL.md §4–6).

Public API::

    from momsafe_cli.sim import SimConfig, simulate, simulate_batch, sweep, load_run
    res = simulate(SimConfig(strategy="adjust"))
    res.summary, res.signals["L_hat"], res.to_dataframe(), res.save_h5("run.h5")
"""

from momsafe_cli.sim.closed_loop import case_config, simulate, simulate_batch, sweep  # noqa: F401
from momsafe_cli.sim.config import STRATEGIES, SimConfig  # noqa: F401
from momsafe_cli.sim.result import SUMMARY_KEYS, SimResult, load_run  # noqa: F401
from momsafe_cli.sim.scenario import ScenarioConfig, Segment, get_scenario, paper_clamp  # noqa: F401
