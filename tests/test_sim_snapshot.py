"""The kernel's state snapshot: a run paused at step k and resumed from its snapshot is bitwise
the run from the start (every recorded signal, every summary slot), and the snapshot's slots
are exactly the loop state (momsafe_cli/sim/kernel.py, run_steps)."""

import ast
import inspect

import numpy as np
import pytest

from momsafe_cli.sim import SimConfig, get_scenario
from momsafe_cli.sim import kernel as K
from momsafe_cli.sim.config import NonIdeal

#: Scenarios that between them reach every branch of the loop state: each strategy, the
#: residual observer, a link contact, a free limb, the torque delay buffer, noise, friction,
#: quantisation and a model error, a run that diverges.
CASES = {
    "adjust": SimConfig(),
    "bounded": SimConfig(strategy="bounded"),
    "safe-stop": SimConfig(strategy="safe-stop"),
    "none-residual": SimConfig(strategy="none", observer="residual"),
    "link-clamp": SimConfig(scenario=get_scenario("link-clamp"), strategy="bounded"),
    "free-bump": SimConfig(scenario=get_scenario("free-bump"), strategy="none"),
    "nonideal": SimConfig(nonideal=NonIdeal(encoder_resolution=1e-5, encoder_noise=1e-5,
                                            torque_noise=0.01, friction=(0.05, 0.01),
                                            model_error=0.1, delay=3, seed=4)),
    "diverges": SimConfig(tissue_scale=4.0),
}


def _arrays(cfg):
    n = cfg.n_steps
    en, tn = cfg.nonideal.noise(n)
    return cfg.packed(), cfg.scenario.segment_array(), n, en, tn


def _run(cfg, k_stop, state, rec=None):
    P, seg, n, en, tn = _arrays(cfg)
    stride = 400                  # every 40 ms: every signal, at a small cost
    rec = np.zeros((K.N_SIG, n // stride + 1)) if rec is None else rec
    summ = np.full(K.N_S, np.nan)
    status, step = K.run_steps(P, seg, n, cfg.dt, stride, rec, summ, en, tn, k_stop, state)
    return (status, step), rec, summ


@pytest.fixture(scope="module")
def full_runs():
    return {name: _run(cfg, cfg.n_steps + 1, np.empty(0)) for name, cfg in CASES.items()}


@pytest.mark.parametrize("name", CASES)
def test_resume_equals_the_run_from_the_start(name, full_runs):
    cfg = CASES[name]
    (status, step), rec, summ = full_runs[name]
    first_contact = summ[K.S_FIRST_CONTACT_T]
    ks = [1, 12_345, 150_000, K.STOP_AT_CONTACT]
    if np.isfinite(first_contact):
        ks.append(int(round(first_contact / cfg.dt)) + 1)   # in contact, past the first force
    for k in ks:
        state = np.zeros(K.state_size(cfg.packed()))
        (s1, k1), rec1, summ1 = _run(cfg, k, state)
        if s1 != K.PAUSED:        # the run ended before step k: as the full run
            assert (s1, k1) == (status, step) and k > step
            assert np.array_equal(summ1, summ, equal_nan=True)
            continue
        assert k1 == state[K.X_STEP] and (k1 == k or k == K.STOP_AT_CONTACT)
        assert np.isnan(summ1).all()                      # a pause writes no summary
        (s2, k2), rec2, summ2 = _run(cfg, cfg.n_steps + 1, state, rec=rec1.copy())
        assert (s2, k2) == (status, step), k
        assert np.array_equal(rec2, rec, equal_nan=True), k
        assert np.array_equal(summ2, summ, equal_nan=True), k


def test_pause_at_contact_comes_before_any_force(full_runs):
    for name in ("adjust", "link-clamp", "free-bump"):
        cfg = CASES[name]
        state = np.zeros(K.state_size(cfg.packed()))
        (status, step), _rec, _summ = _run(cfg, K.STOP_AT_CONTACT, state)
        assert status == K.PAUSED and step > 0
        assert state[K.X_INDEX["F"]] == 0.0 and state[K.X_INDEX["pen"]] <= 0.0
        assert state[K.X_INDEX["Lcx"]] == 0.0 and state[K.X_INDEX["Lcy"]] == 0.0
        assert not state[K.X_INDEX["in_contact_seen"]]
        # the first force acts at step `step` or later (the tissue law is read only then)
        first = full_runs[name][2][K.S_FIRST_CONTACT_T]
        assert first >= step * cfg.dt - 1e-12


def test_a_start_in_contact_pauses_at_step_zero():
    cfg = SimConfig(scenario=get_scenario("paper-clamp"))
    P, seg, n, en, tn = _arrays(cfg)
    P[K.P_SURFACE_X] = -1.0                  # the whole workspace is inside the tissue
    state = np.zeros(K.state_size(P))
    status, step = K.run_steps(P, seg, n, cfg.dt, n + 1, np.zeros((K.N_SIG, 1)),
                               np.full(K.N_S, np.nan), en, tn, K.STOP_AT_CONTACT, state)
    assert (status, step) == (K.PAUSED, 0)


def test_bad_state_arrays_are_refused():
    cfg = SimConfig()
    with pytest.raises(ValueError, match="needs a state"):
        _run(cfg, 10, np.empty(0))
    with pytest.raises(ValueError, match="not a snapshot"):
        _run(cfg, cfg.n_steps + 1, np.zeros(K.state_size(cfg.packed()) + 1))


def _assigned(nodes) -> list[str]:
    out: list[str] = []
    for node in nodes:
        for n in ast.walk(node):
            if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store) and n.id not in out:
                out.append(n.id)
    return out


def test_the_snapshot_slots_are_exactly_the_loop_state():
    """The loop carries its state only in the record ``st`` of the declared slots: no local
    variable set before the step loop is changed in it (but the pause's own bookkeeping), every
    field of ``st`` the kernel uses is a slot and every slot is used, and the record is the
    snapshot's layout (so no state can be left out of a snapshot or read from a wrong slot)."""
    fn = ast.parse(inspect.getsource(K.run_steps.py_func)).body[0]
    loop = next(s for s in fn.body if isinstance(s, ast.For))
    before = fn.body[:fn.body.index(loop)]
    carried = set(_assigned(before)) & set(_assigned([loop]))
    assert carried == {"paused", "pause_k"}
    # the loop's own fields and those of the kernel's blocks over ``st`` (merit, record, summary)
    used = {n.attr for n in ast.walk(ast.parse(inspect.getsource(K)))
            if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
            and n.value.id == "st"}
    assert used == set(K.STATE_NAMES)
    assert K.STATE_DTYPE.names == K.STATE_NAMES and K.STATE_DTYPE.itemsize == 8 * K.N_STATE
    assert len(set(K.STATE_NAMES)) == K.N_STATE


def test_prefix_holds_follows_the_l_index_decisions():
    """The paper start pose's phantom |L̂_y| (about 5.7 N*s) engages the adjustment for a
    smaller L_index: the prefix run with L_index = ∞ is then not that run's prefix."""
    cfg = SimConfig()
    P, seg, n, en, tn = _arrays(cfg)
    P[list(K.L_INDEX_SLOTS)] = np.inf
    state = np.zeros(K.state_size(P))
    K.run_steps(P, seg, n, cfg.dt, n + 1, np.zeros((K.N_SIG, 1)), np.full(K.N_S, np.nan),
                en, tn, K.STOP_AT_CONTACT, state)
    phantom = state[K.X_PEAK_ABS_LHY]
    assert 4.0 < phantom < 8.0
    for li, holds in ((phantom * 1.01, True), (phantom * 0.99, False)):
        low = cfg.replace(l_index=(li, li))
        assert K.prefix_holds(state, low.packed()) is holds
        (s_full, _), _r, full = _run(low, low.n_steps + 1, np.empty(0))
        (s_res, _), _r, resumed = _run(low, low.n_steps + 1, state.copy())
        assert np.array_equal(full, resumed, equal_nan=True) is holds
    bounded = cfg.replace(strategy="bounded").packed()
    state[K.X_PEAK_DETECTED_BOUND] = 3.0
    assert K.prefix_holds(state, bounded) and not K.prefix_holds(
        state, cfg.replace(strategy="bounded", l_index=(3.0, 20.0)).packed())
    assert K.prefix_holds(state, cfg.replace(strategy="none", l_index=(0.1, 0.1)).packed())
