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
crossed (a small L_index against the phantom momentum of the start pose, docs/model.md §4)
resumes from the prefix run with its own L_index instead, shared with the cells of that
L_index.  A cell runs from the start when there is no prefix: its start pose penetrates the
environment, or its motion diverges before any contact.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict

import numpy as np

from momsafe_cli.sim.closed_loop import announce_compile, summary_of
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


def group_key(config: SimConfig, P: np.ndarray | None = None,
              own_l_index: bool = False) -> bytes:
    """What the pre-contact motion of ``config`` (packed: ``P``) depends on, as a digest: runs
    of one key share their prefix (``own_l_index``: the prefix run with their L_index)."""
    P = config.packed() if P is None else P.copy()
    P[list(CONTACT_PHASE_SLOTS)] = 0.0
    if not own_l_index:
        P[list(L_INDEX_SLOTS)] = 0.0
    h = hashlib.sha256(P.tobytes())
    h.update(config.scenario.segment_array().tobytes())
    h.update(repr((config.n_steps, config.dt, config.nonideal)).encode())
    return h.digest()


def run_prefix(config: SimConfig, own_l_index: bool = False) -> np.ndarray | None:
    """Run ``config`` with L_index = ∞ (``own_l_index``: with its own) up to the step before
    the first environment force and return the snapshot there (read-only), or None when there
    is nothing to share: the start pose already penetrates, or the run ends (diverges) before
    any contact."""
    announce_compile()
    n = config.n_steps
    P = config.packed()
    if not own_l_index:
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


def shared_prefix(config: SimConfig, P: np.ndarray | None = None,
                  own_l_index: bool = False) -> np.ndarray | None:
    """:func:`run_prefix` of the group of ``config`` (packed: ``P``), run once per process
    (kept for the :data:`CACHE_SIZE` groups used last)."""
    key = group_key(config, P, own_l_index)
    with _lock:
        if key in _cache:
            _cache.move_to_end(key)
            return _cache[key]
    state = run_prefix(config, own_l_index)   # outside the lock: threads run in parallel
    with _lock:
        _cache[key] = state
        while len(_cache) > CACHE_SIZE:
            _cache.popitem(last=False)
    return state


#: How a cell was run (:func:`cell_summary`): from its group's prefix, from the prefix of the
#: cells of its group and its L_index, from the start.
SHARED, OWN_L_INDEX, FROM_START = "shared", "own L_index", "from the start"


def cell_summary(config: SimConfig, snapshot: bool = True) -> tuple[dict, str]:
    """The run summary of one cell (:func:`~momsafe_cli.sim.closed_loop.summary_of`) and how
    it was run (:data:`SHARED`, :data:`OWN_L_INDEX`, :data:`FROM_START`); ``snapshot=False``
    runs it from the start.

    A cell whose L_index a decision of the shared prefix depends on resumes from the prefix
    run with its L_index, shared with the cells that differ from it only in the contact
    phase (the other tissue scales, say).
    """
    if snapshot:
        P = config.packed()
        state, how = shared_prefix(config, P), SHARED
        if state is not None and not prefix_holds(state, P):
            state, how = shared_prefix(config, P, own_l_index=True), OWN_L_INDEX
        if state is not None:
            # a writable copy: the compiled loop takes one array type (the kept one is
            # read-only, and resuming never writes it)
            return summary_of(config, state.copy()), how
    return summary_of(config), FROM_START
