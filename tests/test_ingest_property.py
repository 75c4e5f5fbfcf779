"""Property tests: malformed CSVs and subject files only ever raise the project's own errors."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from momsafe_cli.errors import ConfigError, FitError, IngestError, InputError
from momsafe_cli.rawdata import (
    ColumnMap,
    parse_subject_toml,
    parse_trial_csv,
    preprocess_trial,
)
from momsafe_cli.store import Subject
from momsafe_cli.tissue.fit import fit_subject
from momsafe_cli.tissue.model import TABLE_I
from momsafe_cli.tissue.synth import SynthConfig, synth_trial

PROTOCOL = {"velocity_mm_s": 250.0, "max_compression_mm": 32.0, "contact_position_mm": 0.0}

cells = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10**6, 10**6).map(str),
    st.sampled_from(["", "nan", "inf", "-inf", "abc", "1e999", "0x10", " ", '"', "1,2", "--1",
                     "１２", "\x00", "1.5.2"]),
    st.text(max_size=6),
)
headers = st.one_of(
    st.just("time_s,position_mm,force_N"),
    st.just("position_mm,time_s,force_N,extra"),
    st.just("time_s,position_mm"),
    st.just("time_s,time_s,position_mm,force_N"),
    st.text(max_size=30),
)


@st.composite
def csv_texts(draw):
    header = draw(headers)
    ncol = max(1, header.count(",") + 1)
    nrows = draw(st.integers(0, 40))
    rows = []
    for _ in range(nrows):
        width = draw(st.one_of(st.just(ncol), st.integers(0, ncol + 2)))
        rows.append(",".join(draw(cells) for _ in range(width)))
    sep = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    return (header + sep + sep.join(rows)).encode("utf-8", "surrogatepass")


@st.composite
def plausible_trials(draw):
    """Mostly well-formed numeric CSVs with random, possibly pathological numbers."""
    n = draw(st.integers(1, 60))
    t = np.cumsum(draw(st.lists(st.floats(-1e-3, 1e-2, allow_nan=False), min_size=n,
                                max_size=n)))
    x = draw(st.lists(st.floats(-50, 200, allow_nan=False), min_size=n, max_size=n))
    f = draw(st.lists(st.floats(-1e3, 1e3), min_size=n, max_size=n))
    lines = ["time_s,position_mm,force_N"] + [f"{a!r},{b!r},{c!r}" for a, b, c in zip(t, x, f)]
    return "\n".join(lines).encode()


def _ingest(data):
    try:
        t, x, f = parse_trial_csv(data, "prop.csv", ColumnMap())
    except IngestError:
        return
    assert t.shape == x.shape == f.shape
    assert np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)
    try:
        trial = preprocess_trial("prop", t, x, f, PROTOCOL, "prop.csv")
    except IngestError:
        return
    assert 0 <= trial.fit_start < trial.fit_stop <= t.size


SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(csv_texts())
def test_malformed_csv_only_raises_ingest_error(data):
    _ingest(data)


@SETTINGS
@given(plausible_trials())
def test_numeric_csv_only_raises_ingest_error(data):
    _ingest(data)


@settings(max_examples=40, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_only_raise_ingest_error(data):
    _ingest(data)


@settings(max_examples=60, deadline=None)
@given(st.one_of(
    st.text(max_size=200),
    st.builds(lambda v, m, c: 'subject_id = "S1"\nbody_region = "x"\n[protocol]\n'
              f"velocity_mm_s = {v}\nmax_compression_mm = {m}\n{c}",
              st.sampled_from(["250", "-1", "nan", '"a"', "true", "[1]", "1e400"]),
              st.sampled_from(["32", "0", "inf", "{a=1}"]),
              st.sampled_from(["", "[columns]\ntime_unit = 3", "[columns]\nfoo = 'x'",
                               "[truth]\ngamma1 = 1", "synthetic = 2", "[columns]\nforce = ''"]))))
def test_subject_toml_only_raises_config_error(text):
    try:
        meta = parse_subject_toml(text, "subject.toml")
    except ConfigError:
        return
    assert meta["protocol"]["velocity_mm_s"] > 0


# ------------------------------------------------------------------ accepted files fit cleanly

def _base_trial():
    cfg = SynthConfig(hold_s=(6.0, 6.0), rest_s=0.05, approach_mm=5.0)
    return synth_trial(TABLE_I, np.random.default_rng(0), cfg, noise_N=0.1, ar1=0.4,
                       bias_N=0.3, hold_s=6.0)


BASE = _base_trial()


def _often(identity, *others):
    """``identity`` about half the time, else one of ``others`` (most mutations must pass
    ingest for the fit to be exercised)."""
    return st.one_of(st.just(identity), st.sampled_from(others))


MUTATIONS = {
    "force": _often(1.0, -1.0, 0.0, 1e-3, 1e3, 1e-6, 0.05),
    "offset": _often(0.0, 5.0, -50.0),
    "position": _often(1.0, -1.0, 1e-3, 10.0, 1.1),
    "time": _often(1.0, 1e-3, 1e3, 0.9),
    "keep": _often(1.0, 0.5, 0.1, 0.04, 0.03, 0.025),
    "spike": _often(None, 50, 400, 3000),
    "noise": _often(0.0, 1.0, 5.0, 30.0),
}


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.fixed_dictionaries(MUTATIONS), st.integers(0, 2**16))
def test_files_ingest_accepts_fit_or_fail_cleanly(m, seed):
    """Mutated synthetic trials (sign, scale, unit, truncation, spikes, noise) that ingest
    accepts either fit to finite values with finite CIs or raise FitError/InputError: never an
    OverflowError, a TypeError or a fit at the search bounds (42 of 400 fuzzed files did)."""
    t, x, f = (np.array(a) for a in BASE)
    n = max(2, int(t.size * m["keep"]))
    t, x, f = t[:n] * m["time"], x[:n] * m["position"], f[:n] * m["force"] + m["offset"]
    f = f + np.random.default_rng(seed).normal(0.0, m["noise"], n)
    if m["spike"] is not None and m["spike"] < n:
        f[m["spike"]] += 40.0
    lines = ["time_s,position_mm,force_N"] + [f"{a:.6f},{b:.4f},{c:.4f}"
                                              for a, b, c in zip(t, x, f)]
    try:
        t1, x1, f1 = parse_trial_csv("\n".join(lines).encode(), "fuzz.csv", ColumnMap())
        trial = preprocess_trial("T1", t1, x1, f1, PROTOCOL, "fuzz.csv", rate_hz=1000.0)
    except IngestError:
        event("rejected by ingest")
        return
    subject = Subject("F1", "upper_arm_elbow", dict(PROTOCOL), [trial])
    try:
        doc = fit_subject(subject, per_trial=False).to_dict()
    except (FitError, InputError) as exc:
        event(f"accepted, fit refused: {type(exc).__name__}")
        return
    event("accepted and fitted")
    for p in doc["params"].values():
        assert np.isfinite(p["value"]) and 0 < p["ci95"][0] <= p["value"] <= p["ci95"][1]
        assert np.isfinite(p["ci95"][1])
    assert np.isfinite(doc["r2"]) and doc["r2"] >= 0
