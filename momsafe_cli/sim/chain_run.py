"""Describe a run of the closed loop over a robot read from its URDF (docs/model.md §12):
the chain, what its loop supports, the slot dimensions and the packed parameters (plain
Python: describing a run needs no compiled code; :func:`momsafe_cli.sim.chain_kernel.
run_chain_arrays` runs it).

``SimConfig(robot=...)`` takes this path in :func:`momsafe_cli.sim.closed_loop.simulate`;
without a robot the closed-form 2R kernel runs (the fast path and the regression reference).
The summaries and outcomes are the 2R's (``closed_loop._summaries``).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from momsafe_cli.control.task import posture_gains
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
    or start pose the robot does not have."""
    sc = config.scenario
    if len(sc.theta0) != chain.n:
        raise ParameterError(f"--robot {config.robot}: scenario {sc.name} starts from "
                             f"{len(sc.theta0)} joint angles; {chain.name} has {chain.n} "
                             f"joints")
    if sc.task_dim == 2 and chain.n != 2:
        raise ParameterError(f"--robot {config.robot}: scenario {sc.name} is planar")
    what = []
    if config.nonideal.active:
        what.append("non-idealities (encoder, delay, noise, friction, model error)")
    if sc.human != "clamped":
        what.append("a free human")
    if sc.geometry == "circle":
        what.append(f"the {sc.geometry} contact geometry")
    if what:
        raise ParameterError(f"--robot {config.robot}: the loop over a URDF chain does not "
                             f"model {', '.join(what)} yet; run without --robot for the "
                             f"closed-form 2R")


def dims_of(chain: ChainParams, config) -> slots.Dims:
    """The slot dimensions of a run of ``config`` on ``chain``: its joints, and the task of
    the scenario (the plane of the 2R scenarios, 3-D for the spatial ones)."""
    return slots.Dims(n_joints=chain.n, task_dim=config.scenario.task_dim)


def packed(config, chain: ChainParams, dims: slots.Dims) -> np.ndarray:
    """``P`` of :data:`~momsafe_cli.sim.slots.CHAIN_PARAM_SLOTS` at ``dims``: the 2R's packed
    parameters by name (the same layout at two joints and a planar task), a third task axis
    with the x axis's gains and the smaller L_index, every joint with the first joint's K_O,
    the chain's reach (from the base origin), the limb capsule and the posture."""
    base = dict(zip(slots.P_NAMES, config.packed()))
    sc = config.scenario
    values = {}
    for slot in slots.CHAIN_PARAM_SLOTS:
        comps = slot.components(dims)
        if slot.width == slots.TASK:
            for i, c in enumerate(comps):
                values[c] = base.get(c, np.nan) if i < 2 else np.nan
            if dims.task_dim == 3:
                z = comps[2]
                values[z] = base.get(comps[0], 0.0)
        else:
            for c in comps:
                values[c] = base.get(c, np.nan)
    if dims.task_dim == 3:
        values["L_index_z"] = min(config.l_index)
    for i, c in enumerate(slots.Slot("normal_{}", slots.TASK, "", "").components(dims)):
        values[c] = sc.normal[i]
    for i, c in enumerate(slots.Slot("limb_c{}", slots.TASK, "", "").components(dims)):
        values[c] = sc.limb_center[i] if i < len(sc.limb_center) else 0.0
    ends = sc.limb_axis or ((0.0,) * dims.task_dim,) * 2
    for end, name in zip(ends, ("limb_a{}", "limb_b{}")):
        for i, c in enumerate(slots.Slot(name, slots.TASK, "", "").components(dims)):
            values[c] = end[i]
    ko = config.residual.gain[0]
    q0 = np.asarray(sc.theta0, dtype=float)
    for i in range(chain.n):
        values[f"theta{i + 1}_0"] = q0[i]
        values[f"ko_{i + 1}"] = config.residual.gain[i] if i < 2 else ko
    kq, dq = posture_gains(chain.mass_matrix(q0))
    redundant = chain.n > dims.task_dim
    values["control"] = 1.0
    values["posture"] = 1.0 if redundant else 0.0
    for i in range(chain.n):
        values[f"kq_{i + 1}"] = kq[i] if redundant else 0.0
        values[f"dq_{i + 1}"] = dq[i] if redundant else 0.0
    values["reach"] = chain.reach + float(np.linalg.norm(chain.translation[0]))
    if dims == slots.PLANAR_2R:
        values["reach"] = chain.reach          # the 2R's base is its first joint
    P = np.array([values[n] for n in slots.names(slots.CHAIN_PARAM_SLOTS, dims)], dtype=float)
    return P
