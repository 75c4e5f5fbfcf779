"""Run the closed loop over a robot read from its URDF (docs/model.md §12): the Python side of
:func:`momsafe_cli.sim.chain_kernel.run_chain_steps` (the layouts at the robot's dimensions,
the start values, the call).

``SimConfig(robot=...)`` takes this path in :func:`momsafe_cli.sim.closed_loop.simulate`;
without a robot the closed-form 2R kernel runs (the fast path and the regression reference).
The summaries and outcomes are the 2R's (``closed_loop._summaries``).
"""

from __future__ import annotations

import time
from functools import lru_cache

import numpy as np

from momsafe_cli.control.task import make_task_workspace
from momsafe_cli.errors import ParameterError
from momsafe_cli.robot.chain import ChainParams
from momsafe_cli.robot.registry import load_robot
from momsafe_cli.sim import slots


@lru_cache(maxsize=8)
def robot_chain(name: str) -> ChainParams:
    """The chain of ``name`` (a shipped robot or a URDF path), read once per process."""
    return load_robot(name)


def check_supported(config, chain: ChainParams) -> None:
    """Raise :class:`ParameterError` (one line) for what the generic loop does not model yet:
    the non-idealities, a free human, the 2R's limb (circle) geometry, a scenario whose task
    the robot does not have."""
    sc = config.scenario
    dims = dims_of(chain, config)
    if dims != slots.PLANAR_2R:
        raise ParameterError(f"--robot {config.robot}: scenario {sc.name} is the planar 2R's "
                             f"(2 joints, a 2-axis task); {chain.name} has {chain.n} joints")
    what = []
    if config.nonideal.active:
        what.append("non-idealities (encoder, delay, noise, friction, model error)")
    if sc.human != "clamped":
        what.append("a free human")
    if sc.geometry != "plane":
        what.append(f"the {sc.geometry} contact geometry")
    if what:
        raise ParameterError(f"--robot {config.robot}: the loop over a URDF chain does not "
                             f"model {', '.join(what)} yet; run without --robot for the "
                             f"closed-form 2R")


def dims_of(chain: ChainParams, config) -> slots.Dims:
    """The slot dimensions of a run of ``config`` on ``chain``: its joints, and the task of
    the scenario (its plane for the 2R scenarios)."""
    return slots.Dims(n_joints=chain.n, task_dim=len(config.scenario.normal))


def packed(config, chain: ChainParams, dims: slots.Dims) -> np.ndarray:
    """``P`` at ``dims``: the 2R's packed parameters (the same layout at two joints and a
    planar task), the reach the chain's."""
    P = config.packed()
    P[slots.P_INDEX["reach"]] = chain.reach
    return P


def run_chain_arrays(config, stride: int):
    """Run ``config`` over its robot's chain, recording every ``stride``-th step.

    Returns
    -------
    status, step : int
        As :func:`momsafe_cli.sim.kernel.run_steps` (OK, DIVERGED, SINGULAR).
    rec : numpy.ndarray
        The record, rows of :data:`~momsafe_cli.sim.slots.SIGNAL_SLOTS` at the robot's
        dimensions (cut at a divergence).
    summ : numpy.ndarray
        The summary slots.
    wall : float
        Wall time of the compiled loop [s].
    """
    from momsafe_cli.sim.chain_kernel import run_chain_steps, state_initial

    chain = robot_chain(str(config.robot))
    check_supported(config, chain)
    dims = dims_of(chain, config)
    P = packed(config, chain, dims)
    n = config.n_steps
    rec = np.zeros((slots.size(slots.SIGNAL_SLOTS, dims), n // stride + 1))
    summ = np.full(slots.size(slots.SUMMARY_SLOTS, dims), np.nan)
    st = state_initial(dims)
    t0 = time.perf_counter()
    status, step = run_chain_steps(
        chain.arrays, chain.workspace(), make_task_workspace(chain.n, dims.task_dim),
        chain.tool_body, chain.tool_point, dims.task_dim, P,
        slots.offsets(slots.PARAM_SLOTS, dims), config.scenario.segment_array(), n, config.dt,
        stride, rec, slots.offsets(slots.SIGNAL_SLOTS, dims), summ,
        slots.offsets(slots.SUMMARY_SLOTS, dims), st, slots.offsets(slots.STATE_SLOTS, dims))
    wall = time.perf_counter() - t0
    if status != 0:
        rec = rec[:, : (int(step) - 1) // stride + 1]
    return int(status), int(step), rec, summ, wall
