"""A lab's own machine: the hold as a displacement-controlled machine produces it (an overshoot
settling back, a small creep), a load-unload test without a hold, samples no machine produces
(glitches), a non-breaking space after a number, a folder without subject.toml, and the fit's
plausibility checks for both models.

The exports are written by :mod:`lab_exports` from the synthetic model (known parameters).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import warnings

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from lab_exports import Motion, machine_position, write_lab_subject

from momsafe_cli.cli import cli
from momsafe_cli.errors import ConfigError, FitError, IngestError
from momsafe_cli.rawdata import (
    find_glitches,
    find_hold,
    load_subjects,
    preprocess_trial,
    read_trial,
    subject_toml_template,
)
from momsafe_cli.tissue.fit import fit_subject
from momsafe_cli.tissue.model import PARAM_NAMES, TABLE_I, closed_form_force
from momsafe_cli.tissue.synth import SynthConfig, synth_params, synth_trial

REPORTED_OVERSHOOT = 0.71 / 40.0  # 40.71 -> 40.00 mm


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def one_line_error(r, *needles, code=2):
    assert r.exit_code == code, r.output
    err = r.stderr.strip()
    assert "Traceback" not in r.output and err.count("\n") == 0, err
    for needle in needles:
        assert needle in err, err
    return err


# ------------------------------------------------------------------ the hold, over ranges

def _sampled(depth, motion, hold_s=120.0, rate=50.0, velocity=10.0, noise_mm=0.0, seed=0):
    _, t_end = machine_position(np.zeros(1), depth, velocity, hold_s, motion)
    t = np.arange(int(t_end * rate) + 1) / rate
    x, _ = machine_position(t, depth, velocity, hold_s, motion)
    x = x + np.random.default_rng(seed).normal(0.0, noise_mm, x.size)
    return t, np.round(x, 4)  # exports write 4 decimals


@pytest.mark.parametrize("overshoot", [0.0, 0.005, 0.01, REPORTED_OVERSHOOT, 0.03, 0.05])
@pytest.mark.parametrize("settle_s", [0.2, 2.5, 10.0])
@pytest.mark.parametrize("creep_mm", [0.0, 0.15, -0.15])
def test_hold_is_found_through_overshoot_settling_and_creep(overshoot, settle_s, creep_mm):
    """The window ends at the retraction, not at the settling's 1 % drop (2.16 s of an 1802 s
    hold were used), for overshoots of 0–5 %, settling times and creep either way."""
    hold_s = 120.0
    motion = Motion(overshoot=overshoot, settle_s=settle_s, creep_mm=creep_mm)
    t, x = _sampled(40.0, motion, hold_s)
    h = find_hold(t, x)
    t_ret = 40.0 * (1 + overshoot) / 10.0 + hold_s
    assert h.has_hold and h.ends == "retraction"
    assert abs(t[h.last] - t_ret) < 0.1  # the retraction leaves the 1 % band within 0.04 s
    assert h.duration_s > 0.9 * hold_s
    assert abs(h.level_mm - 40.0) < 0.2


@pytest.mark.parametrize("noise_mm", [0.0, 0.002, 0.02])
@pytest.mark.parametrize("retract", [None, 100.0])
def test_hold_with_encoder_noise_and_a_fast_retraction(noise_mm, retract):
    motion = Motion(overshoot=REPORTED_OVERSHOOT, retract_mm_s=retract)
    t, x = _sampled(32.0, motion, 60.0, noise_mm=noise_mm)
    h = find_hold(t, x)
    assert h.has_hold and abs(t[h.last] - (32.0 * (1 + REPORTED_OVERSHOOT) / 10 + 60)) < 0.1


@pytest.mark.parametrize("velocity, rate", [(10.0, 50.0), (250.0, 1000.0), (1.0, 10.0)])
def test_load_unload_has_no_hold(velocity, rate):
    t, x = _sampled(32.0, Motion(hold=False), rate=rate, velocity=velocity)
    h = find_hold(t, x)
    assert not h.has_hold and h.ends == "no hold" and h.duration_s == 0.0
    # the window ends at the 1 % drop from the peak, as before
    assert x[h.last] >= 0.99 * x.max() > x[h.last + 1]


def test_file_ending_in_the_hold():
    t, x = _sampled(32.0, Motion(overshoot=0.02), 60.0)
    cut = int(np.searchsorted(t, 40.0))
    h = find_hold(t[:cut], x[:cut])
    assert h.has_hold and h.ends == "end of file" and h.last == cut - 1


def test_bundled_fit_windows_unchanged():
    """The bundled study's windows are the old rule's (first 1 % drop from the peak)."""
    for s in load_subjects("data/raw"):
        for tr in s.trials:
            ipk = int(np.argmax(tr.delta))
            old = ipk + int(np.flatnonzero(tr.delta[ipk:] < 0.99 * tr.delta[ipk])[0])
            assert tr.fit_stop == old


# ------------------------------------------------------------------ a lab's export, end to end

@pytest.fixture(scope="module")
def overshoot_subject(tmp_path_factory):
    """The issue's export: 10 mm/s to 40.71 mm, settling to 40.00 mm, a 30-minute hold at 50
    Hz, hold_s declared."""
    folder = tmp_path_factory.mktemp("os") / "LAB01"
    truth = write_lab_subject(folder, "gbk", seed=3, depths=(40.0,), subject_id="LAB01",
                              motion=Motion(overshoot=REPORTED_OVERSHOOT, creep_mm=0.05),
                              protocol_extra="hold_s = 1800.0\n")
    return folder, truth


def test_check_prints_the_fit_window_and_why_it_ends(overshoot_subject):
    folder, _ = overshoot_subject
    r = run("ingest", folder, "--check")
    assert r.exit_code == 0, r.output
    line = r.stdout.splitlines()[0]
    assert "depth 40.71 mm" in line
    assert "fit window 0–1804 s (1804 s), hold 1800 s, ending where the retraction starts" in line


def test_overshoot_export_fits_first_time_and_recovers_truth(overshoot_subject):
    """Round trip: fitted on the first try, every parameter near its truth (within 1.5 times
    its 95 % CI half-width in log: the CI covers a single parameter 95 % of the time, all five
    at once less often), no warning about the hold, nothing on stderr."""
    folder, truth = overshoot_subject
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = run("fit", folder, "--json", "--no-write")
    assert r.exit_code == 0, r.output
    assert r.stderr == ""
    doc = json.loads(r.stdout)
    assert not any("hold" in w for w in doc["warnings"]), doc["warnings"]
    for n in PARAM_NAMES:
        lo, hi = doc["params"][n]["ci95"]
        half = 0.5 * math.log(hi / lo)
        assert abs(math.log(doc["params"][n]["value"] / getattr(truth, n))) <= 1.5 * half, n


def test_closed_form_reports_the_real_hold(overshoot_subject):
    folder, _ = overshoot_subject
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = run("fit", folder, "--model", "closed-form", "--no-write")
    assert "hold of 0.0" not in r.output and "hold of 2." not in r.output
    assert ("relax_40mm: the ramp overshot the hold level 40.05 mm by 1.6% and settled back; "
            "the closed form assumes an ideal ramp-hold") in r.output
    assert "RuntimeWarning" not in r.output


def test_declared_hold_longer_than_found_is_an_error(tmp_path):
    """hold_s is used: a file whose hold ends long before it (a cut export) is refused."""
    folder = tmp_path / "LAB02"
    write_lab_subject(folder, "gbk", seed=4, depths=(32.0,), hold_s=60.0,
                      motion=Motion(overshoot=0.01), protocol_extra="hold_s = 1800.0\n")
    one_line_error(run("ingest", folder, "--check"), "relax_32mm.csv:",
                   "the hold found in the file lasts 60", "[protocol] hold_s = 1800")


def test_load_unload_is_said_to_have_no_hold(tmp_path):
    folder = tmp_path / "LU"
    write_lab_subject(folder, "gbk", seed=5, depths=(32.0,), motion=Motion(hold=False))
    r = run("ingest", folder, "--check")
    assert r.exit_code == 0, r.output
    assert "NO HOLD (a load-unload test): the slow branch (gamma2, c2" in r.stdout
    r = run("fit", folder, "--no-write")
    assert "no hold (a load-unload test)" in r.output and "gamma2 and c2" in r.output


def test_bound_message_names_bound_direction_and_window(overshoot_subject):
    folder, _ = overshoot_subject
    subject = load_subjects(folder)[0]
    bad = dataclasses.replace(subject, trials=[
        dataclasses.replace(t, force=-t.force + 2 * t.force.max()) for t in subject.trials])
    with pytest.raises(FitError) as info:
        fit_subject(bad, per_trial=False)
    msg = str(info.value)
    assert "fit window relax_40mm 0–1804 s (1804 s, hold 1800 s)" in msg, msg
    if "search bound" in msg:
        assert "search bound (lower:" in msg or "search bound (upper:" in msg


def test_bound_problem_names_direction():
    from momsafe_cli.tissue.fit import _identification_problem

    x = np.log(TABLE_I.as_array())
    x[2] = np.log(TABLE_I.gamma3 * 1e3)
    problem = _identification_problem(x, np.full(5, 0.01), np.eye(5), 0.99)
    assert problem.startswith(f"gamma3 at the search bound (upper: {TABLE_I.gamma3 * 1e3:.4g} "
                              "N/mm^4 = Table I x 1000)")


def test_closed_form_does_not_overflow_before_the_hold():
    p = TABLE_I.as_array() * np.array([1, 1, 1e3, 1, 1e-3])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = closed_form_force(np.linspace(0, 1800, 90_000), p, 10.0, 40.0)
    assert np.all(np.isfinite(f))


# ------------------------------------------------------------------ force x 1000: both models

@pytest.mark.parametrize("model", ["ode", "closed-form"])
def test_force_times_1000_refused_by_both_models(model):
    """The closed form accepted 15 of 18 such trials (R^2 0.99, gamma 300-1000 x the truth)."""
    refused = 0
    for s in load_subjects("data/raw"):
        for tr in s.trials:
            one = dataclasses.replace(s, trials=[dataclasses.replace(tr, force=tr.force * 1e3)])
            with pytest.raises(FitError, match="search bound|plausible range"):
                fit_subject(one, model, per_trial=False)
            refused += 1
    assert refused == 18


def test_plausibility_says_kn():
    from momsafe_cli.tissue.fit import _implausible

    x = np.log(TABLE_I.as_array() * np.array([980, 280, 330, 400, 360]))
    assert "force in kN read as N" in _implausible(x)
    assert _implausible(np.log(TABLE_I.as_array() * 50)) is None


# ------------------------------------------------------------------ glitches

def _clean_csv(seed=0, rate=1000.0):
    rng = np.random.default_rng(seed)
    t, x, f = synth_trial(synth_params(rng), rng, SynthConfig(rate_hz=rate), bias_N=0.3)
    rows = [f"{a:.6f},{b:.4f},{c:.4f}" for a, b, c in zip(t, x, f)]
    return ["time_s,position_mm,force_N"] + rows, t, x


PROTOCOL = {"velocity_mm_s": 250.0, "max_compression_mm": 32.0, "contact_position_mm": 0.0}


def _ingest_lines(lines):
    data = ("\n".join(lines) + "\n").encode()
    p = read_trial(data, "T1.csv")
    return preprocess_trial("T1", p.t, p.position, p.force, PROTOCOL, "T1.csv", lines=p.lines,
                            detected=p.detected)


def _where(t, phase):
    """An index in the trial's pre-contact rest, ramp, hold or retraction."""
    contact = 0.25 + 20.0 / 250.0
    return int(np.searchsorted(t, {"rest": 0.05, "ramp": contact + 0.06, "hold": contact + 3.0,
                                   "retraction": contact + 0.128 + 6.0 + 0.05}[phase]))


@pytest.mark.parametrize("phase", ["rest", "ramp", "hold", "retraction"])
@pytest.mark.parametrize("value", [-968.0, -50.0, 3.0, 40.0, 500.0])
def test_position_glitch_is_refused_with_line_and_column(phase, value):
    lines, t, x = _clean_csv()
    i = _where(t, phase)
    a, _, c = lines[i + 1].split(",")
    lines[i + 1] = f"{a},{x[i] + value if abs(value) < 10 else value:.4f},{c}"
    with pytest.raises(IngestError) as info:
        _ingest_lines(lines)
    e = info.value
    assert (e.line, e.column) == (i + 2, "position_mm"), str(e)
    assert "a jump the machine cannot make within one sample" in str(e)
    assert f"[trials.T1] drop_rows = [{i + 2}]" in str(e)


@pytest.mark.parametrize("size", [100.0, 1000.0])
def test_three_force_spikes_are_refused_all_named(size):
    lines, t, _ = _clean_csv(1)
    at = [_where(t, "ramp"), _where(t, "hold"), _where(t, "hold") + 1500]
    for k, i in enumerate(at):
        a, b, c = lines[i + 1].split(",")
        lines[i + 1] = f"{a},{b},{(-size if k % 2 else size):.4f}"
    with pytest.raises(IngestError) as info:
        _ingest_lines(lines)
    e = info.value
    assert (e.line, e.column) == (at[0] + 2, "force_N")
    assert "(3 such samples)" in str(e) and "times the trial's force range" in str(e)
    assert f"drop_rows = [{', '.join(str(i + 2) for i in at)}]" in str(e)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 6999), st.floats(3.0, 1000.0), st.sampled_from([1, -1]),
       st.integers(1, 3))
def test_glitch_runs_anywhere_are_found(i, size, sign, run_length):
    """A run of 1-3 samples jumped by 3-1000 mm anywhere in the trial (ends included) is found
    at its start (the limit here is 1.25 mm: 5 ramp steps of 0.25 mm)."""
    _, t, x = _clean_csv()
    i = min(i, x.size - run_length)
    bad = x.copy()
    bad[i:i + run_length] += sign * size
    found = find_glitches(t, bad, np.zeros_like(t), 250.0, 32.0)
    assert found and found[0].index == i and found[0].quantity == "position"


@pytest.mark.parametrize("seed", range(30))
@pytest.mark.parametrize("rate", [200.0, 1000.0, 2000.0])
def test_clean_synthetic_trials_have_no_glitch(seed, rate):
    rng = np.random.default_rng([seed, int(rate)])
    t, x, f = synth_trial(synth_params(rng), rng, SynthConfig(rate_hz=rate),
                          noise_N=rng.uniform(0.05, 0.15), ar1=0.5, bias_N=0.5, hold_s=6.2)
    assert find_glitches(t, x, f, 250.0, 32.0) == []


@pytest.mark.parametrize("motion", [Motion(overshoot=0.05, settle_s=0.2), Motion(hold=False),
                                    Motion(overshoot=0.02, retract_mm_s=100.0)])
def test_clean_machine_exports_have_no_glitch(motion):
    from lab_exports import machine_trial

    rng = np.random.default_rng(7)
    tr = machine_trial(synth_params(rng), rng, 32.0, motion, hold_s=60.0)
    assert find_glitches(tr.t, tr.position, tr.force, 10.0, 32.0) == []


def test_drop_rows_is_the_users_decision(tmp_path):
    """The glitch is refused until subject.toml drops its line; then the subject ingests, the
    dropped rows are printed, and a line that is no data row is an error."""
    folder = tmp_path / "S"
    write_lab_subject(folder, "gbk", seed=2, depths=(32.0,), hold_s=30.0)
    csv = folder / "relax_32mm.csv"
    rows = csv.read_bytes().decode("gbk").split("\r\n")
    parts = rows[500].split(",")
    parts[1] = '"-968.0000"'
    rows[500] = ",".join(parts)
    csv.write_bytes("\r\n".join(rows).encode("gbk"))
    one_line_error(run("ingest", folder, "--check"), "relax_32mm.csv:501", "column 位移",
                   "drop_rows = [501]")
    toml = folder / "subject.toml"
    text = toml.read_text(encoding="utf-8")
    toml.write_text(text + "\n[trials.relax_32mm]\ndrop_rows = [501]\n", encoding="utf-8")
    r = run("ingest", folder, "--check")
    assert r.exit_code == 0, r.output
    assert "rows dropped (drop_rows): 501" in r.stdout
    toml.write_text(text + "\n[trials.relax_32mm]\ndrop_rows = [1]\n", encoding="utf-8")
    one_line_error(run("ingest", folder, "--check"), "drop_rows: line 1 is not a data row")
    toml.write_text(text + "\n[trials.relax_32mm]\ndrop_rows = \"501\"\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="must be a list of file line numbers"):
        load_subjects(folder)


# ------------------------------------------------------------------ plain ASCII numbers

@pytest.mark.parametrize("space", ["\u00a0", "\u2009", "\u3000", "\u202f"])
@pytest.mark.parametrize("quoted", [False, True])
def test_unicode_space_after_a_number_is_refused(space, quoted):
    lines, _, _ = _clean_csv()
    a, b, c = lines[200].split(",")
    cell = f"{c}{space}"
    lines[200] = f'{a},{b},"{cell}"' if quoted else f"{a},{b},{cell}"
    with pytest.raises(IngestError) as info:
        _ingest_lines(lines)
    e = info.value
    assert (e.line, e.column) == (201, "force_N")
    assert f"U+{ord(space):04X}" in str(e) and "plain ASCII" in str(e)


def test_ascii_spaces_around_numbers_still_read():
    lines, _, _ = _clean_csv()
    a, b, c = lines[200].split(",")
    lines[200] = f" {a}\t, {b} ,{c} "
    _ingest_lines(lines)


# ------------------------------------------------------------------ no subject.toml

def test_folder_without_subject_toml_offers_a_template(tmp_path, overshoot_subject):
    src, _ = overshoot_subject
    folder = tmp_path / "LAB09"
    folder.mkdir()
    (folder / "relax_40mm.csv").write_bytes((src / "relax_40mm.csv").read_bytes())
    one_line_error(run("ingest", folder, "--check"), "no subject.toml",
                   f"momsafe ingest {folder} --template")
    r = run("ingest", folder, "--template")
    assert r.exit_code == 0, r.output
    assert 'force = "力"' in r.stdout and 'encoding = "gbk"' in r.stdout
    assert re.search(r"max_compression_mm = 40(\.0\d)?  # measured in relax_40mm.csv", r.stdout)
    assert re.search(r"hold_s = 1800  # measured", r.stdout)
    (folder / "subject.toml").write_text(r.stdout, encoding="utf-8")
    r = run("ingest", folder, "--check")
    assert r.exit_code == 0, r.output  # the template, as printed, reads the file


def test_template_without_trial_files_is_valid_toml(tmp_path):
    from momsafe_cli.rawdata import parse_subject_toml

    text = subject_toml_template(tmp_path)
    assert parse_subject_toml(text)["protocol"]["velocity_mm_s"] == 10.0


@pytest.mark.parametrize("creep_mm", [0.35, -0.35])
def test_hold_through_creep_of_nearly_1_percent_over_30_minutes(creep_mm):
    t, x = _sampled(40.0, Motion(overshoot=REPORTED_OVERSHOOT, creep_mm=creep_mm), 1800.0)
    h = find_hold(t, x)
    assert h.has_hold and h.ends == "retraction" and h.duration_s > 1790.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_synth_output_passes_every_check(tmp_path, seed):
    """``momsafe synth`` output: no glitch, hold or other refusal (zero false positives)."""
    from momsafe_cli.rawdata import scan_subjects
    from momsafe_cli.tissue.synth import write_synth

    write_synth(tmp_path / "raw", n_subjects=6, seed=seed)
    subjects, failures = scan_subjects(tmp_path / "raw")
    assert failures == [] and len(subjects) == 6
    assert all(t.detected["hold"]["has_hold"] for s in subjects for t in s.trials)


@pytest.mark.parametrize("overshoot", [0.005, REPORTED_OVERSHOOT, 0.05])
@pytest.mark.parametrize("creep_mm", [0.0, 0.1])
def test_round_trip_over_overshoot_levels(tmp_path, overshoot, creep_mm):
    """Two depths, a 5-minute hold: fitted on the first try, every parameter within 1.5 CI
    half-widths of its truth (over 36 such subjects, 6 seeds each: 174 of 180 parameters inside
    their 95 % CI, the worst 1.2 half-widths off), no RuntimeWarning."""
    truth = write_lab_subject(tmp_path / "S", "gbk", seed=11, depths=(32.0, 40.0), hold_s=300.0,
                              motion=Motion(overshoot=overshoot, creep_mm=creep_mm))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = fit_subject(load_subjects(tmp_path / "S")[0], per_trial=False)
    for n in PARAM_NAMES:
        lo, hi = r.ci95[n]
        err = abs(math.log(getattr(r.params, n) / getattr(truth, n)))
        assert err <= 1.5 * 0.5 * math.log(hi / lo), n


@pytest.mark.parametrize("extra, needle", [
    ("drop_rows = [3]\n", "drop_rows belongs in the table of the trial"),
    ("[trials.T1]\ndrop_row = [3]\n", "did you mean 'drop_rows'?"),
    ("[trials.T1]\ndrop_rows = [0]\n", "must be a list of file line numbers (>= 1)"),
    ("[trials.T1]\ndrop_rows = []\n", "must be a list of file line numbers"),
])
def test_drop_rows_mistakes_are_named(extra, needle):
    from momsafe_cli.rawdata import parse_subject_toml

    base = ('subject_id = "S"\nbody_region = "face"\n[protocol]\nvelocity_mm_s = 1.0\n'
            'max_compression_mm = 2.0\n')
    with pytest.raises(ConfigError, match=re.escape(needle)):
        parse_subject_toml(base + extra)
