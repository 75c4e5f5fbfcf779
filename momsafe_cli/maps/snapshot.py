"""The pre-contact motion a map's cells share, run once (a kernel state snapshot).

The cells of a map that differ only in what acts in contact (the environment's law:
``tissue_scale``, a region's spring; a free limb's mass; L_index) move identically until the
first penetration of the environment: no environment force acts before it, and L_index enters
only decisions that :func:`~momsafe_cli.sim.kernel.prefix_holds` checks.  Such a group's
motion up to the step before the first force (the *prefix*, about 10.4 of the 20 s of
``paper-clamp``: M-I, M-II and the approach) is run once per process (:func:`shared_prefix`)
and every cell of the group resumes from its snapshot: the same result bitwise as the cell's
run from the start (tests/test_map.py, tests/test_sim_snapshot.py).

A group is everything of the run but those parameters: the packed vector with the
:data:`~momsafe_cli.sim.kernel.CONTACT_PHASE_SLOTS` and L_index blanked, the path, the
number and size of the steps and the non-idealities (the noise is a function of them).  The
prefix is run with L_index = ∞ (no adjustment, no bounded trigger), so it does not depend on
which cell of the group asked first; a cell whose L_index the prefix's decisions would have
crossed (a small L_index against the phantom momentum of the start pose, MODEL.md §4) runs
from the start.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict

import numpy as np

from momsafe_cli.sim.closed_loop import summary_of
from momsafe_cli.sim.config import SimConfig
from momsafe_cli.sim.kernel import (
    CONTACT_PHASE_SLOTS,
    L_INDEX_SLOTS,
    N_S,
    N_SIG,
    PAUSED,
    STOP_AT_CONTACT,
    prefix_holds,
    run_steps,
    state_size,
)

#: Prefixes kept per process (a snapshot is ~130 floats; a map has one per group).
CACHE_SIZE = 256

_cache: OrderedDict = OrderedDict()
_lock = threading.Lock()


def group_key(config: SimConfig, P: np.ndarray | None = None) -> bytes:
    """What the pre-contact motion of ``config`` (packed: ``P``) depends on, as a digest: runs
    of one key share their prefix."""
    P = config.packed() if P is None else P.copy()
    P[list(CONTACT_PHASE_SLOTS)] = 0.0
    P[list(L_INDEX_SLOTS)] = 0.0
    h = hashlib.sha256(P.tobytes())
    h.update(config.scenario.segment_array().tobytes())
    h.update(repr((config.n_steps, config.dt, config.nonideal)).encode())
    return h.digest()


def run_prefix(config: SimConfig) -> np.ndarray | None:
    """Run ``config`` with L_index = ∞ up to the step before the first environment force and
    return the snapshot there (read-only), or None when there is nothing to share: the start
    pose already penetrates, or the run ends (diverges) before any contact."""
    n = config.n_steps
    P = config.packed()
    P[list(L_INDEX_SLOTS)] = np.inf
    state = np.zeros(state_size(P))
    encoder_noise, torque_noise = config.nonideal.noise(n)
    status, step = run_steps(P, config.scenario.segment_array(), n, config.dt, n + 1,
                             np.zeros((N_SIG, 1)), np.full(N_S, np.nan), encoder_noise,
                             torque_noise, STOP_AT_CONTACT, state)
    if status != PAUSED or step == 0:
        return None
    state.flags.writeable = False
    return state


def shared_prefix(config: SimConfig, P: np.ndarray | None = None) -> np.ndarray | None:
    """:func:`run_prefix` of the group of ``config`` (packed: ``P``), run once per process
    (kept for the :data:`CACHE_SIZE` groups used last)."""
    key = group_key(config, P)
    with _lock:
        if key in _cache:
            _cache.move_to_end(key)
            return _cache[key]
    state = run_prefix(config)   # outside the lock: a thread pool's cells run in parallel
    with _lock:
        _cache[key] = state
        while len(_cache) > CACHE_SIZE:
            _cache.popitem(last=False)
    return state


def cell_summary(config: SimConfig, snapshot: bool = True) -> tuple[dict, bool]:
    """The run summary of one cell (:func:`~momsafe_cli.sim.closed_loop.summary_of`) and
    whether it resumed from its group's prefix; ``snapshot=False`` runs it from the start."""
    if snapshot:
        P = config.packed()
        state = shared_prefix(config, P)
        if state is not None and prefix_holds(state, P):
            # a writable copy: the compiled loop takes one array type (the kept one is
            # read-only, and resuming never writes it)
            return summary_of(config, state.copy()), True
    return summary_of(config), False
