"""Closed loop: compiled core vs the reference implementation, the paper's claims as numbers,
step halving, check values, divergence and bad input (docs/model.md §4–6)."""

import math

import numpy as np
import pytest

from momsafe_cli.control.controller import Gains
from momsafe_cli.errors import ParameterError, SimulationError
from momsafe_cli.sim import (
    SUMMARY_KEYS,
    ScenarioConfig,
    Segment,
    SimConfig,
    simulate,
    simulate_batch,
    sweep,
)
from momsafe_cli.sim.kernel import N_S as _N_S
from momsafe_cli.sim.kernel import N_SIG as _N_SIG
from momsafe_cli.sim.reference import reference_simulate
from momsafe_cli.tissue.model import TABLE_I


def _short(strategy="adjust", compensator=True, **kw):
    """0.9 s: leave the singular start, touch tissue at x_s = 40 mm at 0.25 m/s and push on."""
    segs = (Segment(0.0, 0.4, (0.0, -0.37), (0.03, -0.298), "quintic", "M-I"),
            Segment(0.45, 0.65, (0.03, -0.298), (0.08, -0.298), "linear", "M-III"))
    sc = ScenarioConfig("short", segs, surface_x=0.04, duration=0.9, free_motion_end=0.49,
                        safe_stop_armed_from=0.45, approach_speed=0.25)
    return SimConfig(scenario=sc, strategy=strategy, compensator=compensator,
                     gains=Gains(safe_stop_force=3.0), record_dt=1e-4, **kw)


@pytest.mark.parametrize("strategy,comp,li", [("adjust", True, (0.3, 0.3)),
                                              ("none", False, (10.0, 10.0)),
                                              ("safe-stop", True, (10.0, 10.0))])
def test_compiled_core_matches_reference(strategy, comp, li):
    cfg = _short(strategy, comp, l_index=li)
    res = simulate(cfg)
    ref = reference_simulate(cfg)
    if res.summary["outcome"] == "diverged":
        # adjust at L_index = 0.3 N*s backs the setpoint out of the workspace (0.86 s): the
        # kernel stops there (docs/model.md §5.6), the reference goes on; compare what both ran
        assert "workspace" in res.summary["outcome_reason"] and res.t.size > 0.9 * ref["t"].size
        ref = {k: v[:res.t.size] for k, v in ref.items()}
    assert res.t.shape == ref["t"].shape
    assert np.abs(ref["F_ext"]).max() > 1.0                    # the run reaches contact
    if strategy == "adjust":
        assert np.abs(ref["x_adj"]).max() > 1e-4               # ... and the adjustment acts
    if strategy == "safe-stop":
        assert res.diagnostics["safe_stop_s"] is not None
    # the same discrete model: only rounding differs (measured ~1e-13 of each signal's range)
    for name in ref:
        scale = np.abs(ref[name]).max()
        np.testing.assert_allclose(res.signals[name], ref[name], rtol=0, atol=1e-11 * scale,
                                   err_msg=name)


@pytest.fixture(scope="module")
def paper():
    """The four cases on the paper scenario (default accuracy)."""
    cases = {"adjust": ("adjust", True), "none": ("none", True),
             "no-compensator": ("none", False), "safe-stop": ("safe-stop", True)}
    return {c: simulate(strategy=s, compensator=k) for c, (s, k) in cases.items()}


def test_summary_keys(paper):
    for r in paper.values():
        assert tuple(r.summary) == SUMMARY_KEYS
        assert r.success and r.message == "ok"


def test_check_value_theta_at_1s(paper):
    r = paper["adjust"]
    i = int(np.argmin(np.abs(r.t - 1.0)))
    th = np.degrees(r.signals["theta"][i])
    assert th[0] == pytest.approx(-126.3, abs=0.05)
    assert th[1] == pytest.approx(72.7, abs=0.05)


def test_free_motion_tracking_below_1mm(paper):
    for r in paper.values():
        assert r.summary["free_motion_rms_error_mm"] < 1.0


def test_phantom_momentum_is_reported(paper):
    """The singular start produces a phantom |L̂| of several N*s before contact."""
    s = paper["adjust"].summary
    assert 1.0 < s["free_motion_peak_estimated_momentum_Ns"] < 10.0
    assert s["adjust_engaged_s"] > 10.4                        # no false alarm in free motion


def test_compensator_removes_steady_contact_error(paper):
    off = paper["no-compensator"].summary["steady_contact_error_mm"]
    on = paper["none"].summary["steady_contact_error_mm"]
    assert off is not None and abs(off) > 1.0
    assert on is not None and abs(on) < 0.1


def test_adjust_bounds_momentum_and_releases(paper):
    r = paper["adjust"]
    s = r.summary
    assert s["peak_estimated_momentum_Ns"] <= 1.02 * 10.0
    assert r.diagnostics["peak_estimated_over_L_index"] <= 1.02
    F = -r.signals["F_ext"][:, 0]
    t = r.t
    i_release = np.argmax((F < 0.5) & (t > 10.5))
    assert t[i_release] > 10.5 and np.all(F[i_release:] < 0.5)   # falls below 0.5 N and stays
    assert s["final_force_N"] < 0.5
    speed = np.linalg.norm(r.signals["dx"], axis=1)
    assert np.all(speed[t > 18.0] < 1e-3)                        # the arm comes to rest


@pytest.mark.parametrize("case", ["none", "no-compensator", "safe-stop"])
def test_baselines_keep_clamping(paper, case):
    r = paper[case]
    F = -r.signals["F_ext"][:, 0]
    assert np.all(F[r.t > 11.0] > 5.0)                           # the clamp persists
    assert r.summary["final_force_N"] > 5.0
    assert r.summary["adjust_engaged_s"] is None


def test_safe_stop_triggers_after_contact(paper):
    d = paper["safe-stop"].diagnostics
    assert 10.4 < d["safe_stop_s"] < 11.0


@pytest.mark.parametrize("case", ["adjust", "none", "no-compensator", "safe-stop"])
def test_step_halving_changes_peak_momentum_below_1pct(paper, case):
    from momsafe_cli.sim import case_config
    fine = simulate(case_config(case, dt=5e-5)).summary["peak_contact_momentum_Ns"]
    base = paper[case].summary["peak_contact_momentum_Ns"]
    assert abs(fine / base - 1.0) < 0.01


def test_fit_tissue_changes_the_run():
    soft = TABLE_I.__class__(gamma1=2e-4, gamma2=3e-6, gamma3=1e-5, c2=0.4, c3=0.04)
    a = simulate(strategy="none", tissue=soft).summary["final_force_N"]
    b = simulate(strategy="none").summary["final_force_N"]
    assert a < b


def test_divergence_is_an_outcome_with_time_and_reason():
    """A fast observer (K2 = 9000/s) at the edge of the step bound goes unstable late in the
    clamp: the run stops there and says so (outcome, time, reason) instead of returning
    garbage; raise_on_failure turns it into an error naming the time."""
    cfg = SimConfig(gains=Gains(k2=(9000.0, 9000.0)), dt=2.2e-5)
    res = simulate(cfg)
    assert not res.success and res.t[-1] < cfg.scenario.duration
    assert res.summary["outcome"] == "diverged" and res.summary["outcome_reason"]
    assert res.summary["end_s"] == pytest.approx(res.t[-1], abs=cfg.record_dt)
    assert "smaller --dt" not in res.message       # the step was not checked
    with pytest.raises(SimulationError, match=r"diverged at t = \d+\.\d+ s"):
        simulate(cfg, raise_on_failure=True)


def test_divergence_reported_not_hidden(monkeypatch):
    import momsafe_cli.sim.closed_loop as cl
    from momsafe_cli.sim.kernel import REASON_JOINT_SPEED, S_DIVERGE_REASON, S_END_T

    def fake(config, record=True):
        rec = np.zeros((_N_SIG, config.n_steps // config.stride + 1))
        summ = np.full(_N_S, np.nan)
        summ[S_END_T], summ[S_DIVERGE_REASON] = 0.1234, REASON_JOINT_SPEED
        return 1, 1234, rec, summ, 0.0
    monkeypatch.setattr(cl, "_run_arrays", fake)
    with pytest.raises(SimulationError, match=r"t = 0\.1234 s: a joint speed"):
        simulate(raise_on_failure=True)
    res = simulate()
    assert not res.success and "0.1234" in res.message
    assert res.summary["outcome"] == "diverged"


@pytest.mark.parametrize("kw,match", [
    ({"l_index": (0.0, 10.0)}, "L_index"),
    ({"l_index": (-1.0, 10.0)}, "L_index"),
    ({"dt": 0.01}, "too large for stability"),
    ({"dt": 0.0}, "dt"),
    ({"strategy": "brake"}, "strategy"),
])
def test_bad_config(kw, match):
    with pytest.raises(ParameterError, match=match):
        SimConfig(**kw)


def test_bad_gains_and_duration():
    with pytest.raises(ParameterError, match="kp"):
        Gains(kp=(0.0, 1600.0))
    with pytest.raises(ParameterError, match="gc"):
        Gains(gc=0.0)
    from momsafe_cli.sim import paper_clamp
    with pytest.raises(ParameterError, match="shorter than the scenario"):
        paper_clamp(duration=10.0)
    with pytest.raises(ParameterError, match="approach speed"):
        paper_clamp(approach_speed=0.0)


def test_batch_matches_single_runs():
    cfgs = [_short(l_index=(li, li)) for li in (2.0, 5.0, 10.0)]
    rows = simulate_batch(cfgs, workers=2)
    for cfg, row in zip(cfgs, rows):
        single = simulate(cfg).summary
        assert row["success"]
        for k in SUMMARY_KEYS:
            assert row[k] == single[k]


def test_sweep_dataframe():
    df = sweep([8.0, 12.0], [0.2, 0.3], [TABLE_I.as_array()] * 2, workers=2)
    assert list(df["v_c_m_s"]) == [0.2, 0.3]
    assert df["success"].all()
    # slower approach: later contact
    assert df["diag_first_contact_s"][0] > df["diag_first_contact_s"][1]


def test_result_roundtrip(tmp_path, paper):
    from momsafe_cli.sim import load_run
    r = paper["safe-stop"]
    p = tmp_path / "run.h5"
    r.save_h5(p)
    back = load_run(p)
    assert back.summary == r.summary
    assert back.config == r.config
    assert SimConfig.from_dict(back.config).strategy == "safe-stop"
    for name in r.signals:
        np.testing.assert_array_equal(back.signals[name], r.signals[name])
        assert back.units[name] == r.units[name]
    df = back.to_dataframe()
    assert df.attrs["units"]["F_ext_x"] == "N"
    assert math.isclose(df.index[-1], 20.0)


def test_partial_run_file_never_remains(tmp_path, monkeypatch, paper):
    import h5py
    p = tmp_path / "run.h5"

    def boom(*a, **k):
        raise RuntimeError("disk full")
    monkeypatch.setattr(h5py.Group, "create_group", boom)
    with pytest.raises(RuntimeError):
        paper["adjust"].save_h5(p)
    assert list(tmp_path.iterdir()) == []


def test_case_config_and_summary_json(tmp_path, paper):
    import json

    from momsafe_cli.sim import case_config
    from momsafe_cli.sim.config import CASES
    for case, (strategy, comp) in CASES.items():
        cfg = case_config(case, dt=2e-4)
        assert (cfg.strategy, cfg.compensator, cfg.dt) == (strategy, comp, 2e-4)
    with pytest.raises(ParameterError, match="valid"):
        case_config("brake")
    p = paper["none"].save_summary_json(tmp_path / "none.json")
    assert json.loads(p.read_text()) == paper["none"].summary


def test_disk_cache_depends_on_every_model_source():
    """The compiled loop's cache stamp covers the block and tissue sources it embeds."""
    import hashlib
    import inspect

    from momsafe_cli.sim import kernel
    # found by following the compiled functions the loop calls (none can be left out)
    assert {m.__name__ for m in kernel._dependencies()} == {
        "momsafe_cli.control.adjustment", "momsafe_cli.control.bounded",
        "momsafe_cli.control.controller", "momsafe_cli.control.observer",
        "momsafe_cli.control.residual", "momsafe_cli.robot.arm", "momsafe_cli.sim.contact",
        "momsafe_cli.sim.environment", "momsafe_cli.sim.nonideal", "momsafe_cli.sim.scenario",
        "momsafe_cli.sim.slots",
        "momsafe_cli.tissue.model"}
    stamp = kernel.run_closed_loop._cache._cache_file._source_stamp
    h = hashlib.sha256()
    for mod in kernel._dependencies():
        with open(inspect.getfile(mod), "rb") as fh:
            h.update(fh.read())
    assert stamp[1] == h.hexdigest()


def test_load_run_rejects_other_files(tmp_path):
    import h5py

    from momsafe_cli.errors import InputError
    from momsafe_cli.sim import load_run
    with pytest.raises(InputError, match="not found"):
        load_run(tmp_path / "nope.h5")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    with pytest.raises(InputError):
        load_run(junk)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.attrs["format"] = "something-else"
    with pytest.raises(InputError, match="not a momsafe run file"):
        load_run(other)
    broken = tmp_path / "broken.h5"
    with h5py.File(broken, "w") as f:
        f.attrs["format"] = "momsafe-run/1"
    with pytest.raises(InputError, match="damaged"):
        load_run(broken)


def test_pose_singular_along_x_is_reported_not_crashed():
    """Eq. 27 lifts only the (2,2) entry of J M⁻¹ Jᵀ: an arm stretched along x stays singular.
    The run stops, diverged, with a clear reason naming the time (no ZeroDivisionError)."""
    from momsafe_cli.errors import SimulationError
    from momsafe_cli.sim import SimConfig, simulate
    from momsafe_cli.sim.scenario import ScenarioConfig, Segment

    sc = ScenarioConfig("stretched-x", (Segment(0.0, 1.0, (0.37, 0.0), (0.30, 0.05), "quintic",
                                                "M-I"),), surface_x=0.5, duration=1.5,
                        theta0=(0.0, 0.0), free_motion_end=1.5, safe_stop_armed_from=1.5)
    config = SimConfig(scenario=sc)
    with pytest.raises(SimulationError, match=r"t = 0\.0000 s.*singular.*\(2,2\) entry"):
        simulate(config, raise_on_failure=True)
    res = simulate(config)
    assert not res.success and "singular" in res.message
    assert res.summary["outcome"] == "diverged"


def test_sweep_keeps_the_base_scenario():
    """A v_c sweep changes only the approach speed of the base scenario."""
    from momsafe_cli.sim import SimConfig
    from momsafe_cli.sim.closed_loop import sweep
    from momsafe_cli.sim.scenario import paper_clamp, with_approach_speed
    from momsafe_cli.tissue.model import TABLE_I

    base_sc = paper_clamp(compression=0.020, approach_start=11.0, duration=16.0)
    moved = with_approach_speed(base_sc, 0.2)
    assert moved.segments[-1].end == base_sc.segments[-1].end
    assert moved.segments[-1].t0 == 11.0 and moved.duration == 16.0
    assert moved.approach_speed == 0.2
    df = sweep([10.0], [0.2], [TABLE_I.as_array()], base=SimConfig(scenario=base_sc), workers=1)
    assert df.loc[0, "final_x_mm"] <= 270.0 + 1e-6  # M-III ends at x_s + 20 mm, not + 32.4 mm
