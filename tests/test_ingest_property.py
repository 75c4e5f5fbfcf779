"""Property tests: malformed CSVs and subject files only ever raise the project's own errors."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from momsafe_cli.errors import ConfigError, IngestError
from momsafe_cli.rawdata import ColumnMap, parse_subject_toml, parse_trial_csv, preprocess_trial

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
