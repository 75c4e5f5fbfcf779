"""Ingest: validation of raw logs (every bad-input case), bias removal, the HDF5 store."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from tissue_helpers import RAW, make_tree, rewrite_csv, snapshot

from momsafe_cli.cli import cli
from momsafe_cli.errors import ConfigError, IngestError
from momsafe_cli.rawdata import load_subjects, parse_subject_toml, parse_trial_csv
from momsafe_cli.store import read_store, write_store


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    return make_tree(tmp_path_factory.mktemp("raw") / "raw", n_subjects=2, seed=11)


@pytest.fixture
def subj(tree, tmp_path):
    """A fresh, writable copy of one valid subject folder."""
    dst = tmp_path / "data_in" / "S01"
    shutil.copytree(tree / "S01", dst)
    return dst


def _ingest_check(path):
    result = CliRunner().invoke(cli, ["ingest", str(path), "--check"])
    return result


def _assert_one_line_error(result, *needles, code=2):
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output
    err = result.stderr.strip()
    assert err.count("\n") == 0, err
    for needle in needles:
        assert needle in err, err
    return err


# ------------------------------------------------------------------ valid data

def test_bias_removed_and_compression(tree):
    (s,) = load_subjects(tree / "S01")
    import tomllib

    meta = tomllib.loads((tree / "S01" / "subject.toml").read_text())
    for tr in s.trials:
        assert tr.bias_N == pytest.approx(meta["sensor"]["bias_N"], abs=0.03)
        pre = tr.force[: tr.fit_start + 1]
        assert abs(pre.mean()) < 1e-9
        assert tr.max_compression_mm == pytest.approx(32.0, abs=1e-3)
        # the fit window ends at the start of the retraction
        assert tr.delta[tr.fit_stop - 1] >= 0.99 * 32.0 - 1e-9
        assert tr.delta[tr.fit_stop] < 0.99 * 32.0
        assert tr.delta[tr.fit_start] <= 0 < tr.delta[tr.fit_start + 1]
        assert len(tr.sha256) == 64


def test_column_mapping_and_units(subj):
    ref = load_subjects(subj)[0]
    # convert T1 to ms, m, kN with other names
    p = subj / "T1.csv"
    t, x, f = parse_trial_csv(p.read_bytes(), p)
    lines = ["t_ms;x_m;F_kN".replace(";", ",")]
    lines += [f"{a * 1e3:.6f},{b / 1e3:.8f},{c / 1e3:.8f}" for a, b, c in zip(t, x, f)]
    for q in ("T2.csv", "T3.csv"):
        (subj / q).unlink()
    p.write_text("\n".join(lines) + "\n")
    toml = subj / "subject.toml"
    toml.write_text(toml.read_text().replace(
        "[truth]", '[columns]\ntime = "t_ms"\ntime_unit = "ms"\nposition = "x_m"\n'
        'position_unit = "m"\nforce = "F_kN"\nforce_unit = "kN"\n\n[truth]'))
    got = load_subjects(subj)[0].trials[0]
    want = ref.trials[0]
    np.testing.assert_allclose(got.t, want.t, atol=1e-9)
    np.testing.assert_allclose(got.delta, want.delta, atol=1e-5)
    np.testing.assert_allclose(got.force, want.force, atol=1e-5)


def test_contact_position_offset(subj):
    ref = load_subjects(subj)[0].trials[0]
    for q in ("T2.csv", "T3.csv"):
        (subj / q).unlink()
    rewrite_csv(subj / "T1.csv", lambda ls: [ls[0]] + [
        ",".join([a, f"{float(b) + 5.0:.4f}", c]) for a, b, c in (x.split(",") for x in ls[1:])])
    toml = subj / "subject.toml"
    toml.write_text(toml.read_text().replace("contact_position_mm = 0.0",
                                             "contact_position_mm = 5.0"))
    got = load_subjects(subj)[0].trials[0]
    np.testing.assert_allclose(got.delta, ref.delta, atol=1e-9)


# ------------------------------------------------------------------ bad input, one per case

def _header(name):
    return lambda ls: [ls[0].replace("force_N", name)] + ls[1:]


BAD_CSV = {
    "missing column": (_header("force"), ["T1.csv:1", "missing column 'force_N'"]),
    "renamed column": (lambda ls: [ls[0].replace("time_s", "Time")] + ls[1:],
                       ["T1.csv:1", "missing column 'time_s'"]),
    "header only": (lambda ls: ls[:1], ["T1.csv", "header only"]),
    "non-numeric": (lambda ls: ls[:5] + [ls[5].rsplit(",", 1)[0] + ",abc"] + ls[6:],
                    ["T1.csv:6", "column force_N", "non-numeric"]),
    "nan": (lambda ls: ls[:9] + [ls[9].rsplit(",", 1)[0] + ",nan"] + ls[10:],
            ["T1.csv:10", "column force_N", "non-finite"]),
    "inf": (lambda ls: ls[:9] + ["inf," + ls[9].split(",", 1)[1]] + ls[10:],
            ["T1.csv:10", "column time_s", "non-finite"]),
    "ragged row": (lambda ls: ls[:7] + [ls[7] + ",1.0"] + ls[8:], ["T1.csv:8", "expected 3"]),
    "implausible force": (lambda ls: ls[:11] + [ls[11].rsplit(",", 1)[0] + ",1e300"] + ls[12:],
                          ["T1.csv:12", "column force_N", "implausible value 1e+300 N"]),
    "duplicated time": (lambda ls: ls[:20] + [ls[19]] + ls[21:],
                        ["T1.csv:21", "column time_s", "duplicated time"]),
    "non-monotonic time": (lambda ls: ls[:30] + [ls[31], ls[30]] + ls[32:],
                           ["T1.csv:32", "column time_s", "backwards"]),
    "never contact": (lambda ls: [ls[0]] + [f"{a},-20.0000,{c}" for a, b, c in
                                            (x.split(",") for x in ls[1:])],
                      ["T1.csv", "never makes contact"]),
    "far beyond max": (lambda ls: [ls[0]] + [",".join([a, f"{3 * float(b):.4f}", c])
                                             for a, b, c in (x.split(",") for x in ls[1:])],
                       ["T1.csv:", "far beyond the declared maximum"]),
    "starts in contact": (lambda ls: [ls[0]] + [x for x in ls[1:] if float(x.split(",")[1]) > 0],
                          ["T1.csv", "pre-contact samples"]),
}


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_bad_csv(subj, case):
    fn, needles = BAD_CSV[case]
    rewrite_csv(subj / "T1.csv", fn)
    _assert_one_line_error(_ingest_check(subj), *needles)
    with pytest.raises(IngestError):
        load_subjects(subj)


def test_empty_file(subj):
    (subj / "T1.csv").write_bytes(b"")
    _assert_one_line_error(_ingest_check(subj), "T1.csv", "empty file")


def test_binary_file(subj):
    (subj / "T1.csv").write_bytes(b"\xff\xfe\x00garbage")
    _assert_one_line_error(_ingest_check(subj), "T1.csv")


BAD_TOML = {
    "malformed": (lambda s: s.replace("[protocol]", "[protocol"), "malformed TOML"),
    "unknown unit": (lambda s: s.replace("[truth]", '[columns]\nforce_unit = "lbf"\n[truth]'),
                     "unknown force unit 'lbf'"),
    "missing key": (lambda s: s.replace("velocity_mm_s", "speed"), "protocol.velocity_mm_s"),
    "bad type": (lambda s: s.replace("max_compression_mm = 32.0", 'max_compression_mm = "a"'),
                 "must be a number"),
    "bad id": (lambda s: s.replace('subject_id = "S01"', 'subject_id = "../x"'), "subject_id"),
    "misspelt table": (lambda s: s.replace("[protocol]", "[protocl]"), "unknown key 'protocl'"),
}


@pytest.mark.parametrize("case", sorted(BAD_TOML))
def test_bad_subject_toml(subj, case):
    fn, needle = BAD_TOML[case]
    toml = subj / "subject.toml"
    toml.write_text(fn(toml.read_text()))
    _assert_one_line_error(_ingest_check(subj), "subject.toml", needle)
    with pytest.raises(ConfigError):
        load_subjects(subj)


def test_subject_without_trials(subj):
    for p in subj.glob("*.csv"):
        p.unlink()
    _assert_one_line_error(_ingest_check(subj), "S01", "no trials")


def test_missing_path(tmp_path):
    result = CliRunner().invoke(cli, ["ingest", str(tmp_path / "nope")])
    assert result.exit_code == 2


def test_tree_with_bad_subject(tree, tmp_path):
    raw = tmp_path / "raw"
    shutil.copytree(tree, raw)
    rewrite_csv(raw / "S02" / "T2.csv", _header("F"))
    out = tmp_path / "out" / "store.h5"
    result = CliRunner().invoke(cli, ["ingest", str(raw), "-o", str(out)])
    assert result.exit_code == 2
    assert "Traceback" not in result.output
    assert "T2.csv:1" in result.stderr and "1 of 2 subjects failed" in result.stderr
    assert [s.subject_id for s in read_store(out)] == ["S01"]  # the good one is written


# ------------------------------------------------------------------ store

def test_store_roundtrip_and_units(tree, tmp_path):
    out = tmp_path / "store.h5"
    subjects = load_subjects(tree)
    assert write_store(subjects, out) == "written"
    with h5py.File(out) as h5:
        d = h5["subjects/S01/trials/T1"]
        assert d["t"].attrs["units"] == "s"
        assert d["delta"].attrs["units"] == "mm"
        assert d["force"].attrs["units"] == "N"
        assert len(d.attrs["sha256"]) == 64
    back = read_store(out)
    assert [s.subject_id for s in back] == [s.subject_id for s in subjects]
    for a, b in zip(back, subjects):
        assert a.truth == b.truth and a.protocol == b.protocol
        for ta, tb in zip(a.trials, b.trials):
            np.testing.assert_array_equal(ta.force, tb.force)
            assert (ta.fit_start, ta.fit_stop, ta.sha256) == (tb.fit_start, tb.fit_stop, tb.sha256)


def test_reingest_unchanged_and_changed(tree, tmp_path):
    raw = tmp_path / "raw"
    shutil.copytree(tree, raw)
    out = tmp_path / "out" / "store.h5"
    r1 = CliRunner().invoke(cli, ["ingest", str(raw), "-o", str(out)])
    assert r1.exit_code == 0 and r1.stdout.startswith("written")
    before = (out.read_bytes(), out.stat().st_mtime_ns)
    r2 = CliRunner().invoke(cli, ["ingest", str(raw), "-o", str(out)])
    assert r2.exit_code == 0 and r2.stdout.startswith("unchanged")
    assert (out.read_bytes(), out.stat().st_mtime_ns) == before
    rewrite_csv(raw / "S01" / "T1.csv", lambda ls: ls[:-1])  # drop one sample
    r3 = CliRunner().invoke(cli, ["ingest", str(raw), "-o", str(out)])
    assert r3.exit_code == 0 and r3.stdout.startswith("written")
    assert out.read_bytes() != before[0]


def test_check_writes_nothing(tree, tmp_path):
    out = tmp_path / "out" / "store.h5"
    before = snapshot(tmp_path)
    result = CliRunner().invoke(cli, ["ingest", str(tree), "--check", "-o", str(out)])
    assert result.exit_code == 0 and "OK: 2 subjects, 6 trials valid" in result.stdout
    assert not out.exists() and snapshot(tmp_path) == before


def test_store_write_is_atomic(tree, tmp_path):
    """A failure half-way through writing leaves no store and no temporary file."""
    subjects = load_subjects(tree)

    class Boom(RuntimeError):
        pass

    class BadTrial(type(subjects[1].trials[0])):
        @property
        def force(self):
            raise Boom("interrupted")

        @force.setter
        def force(self, value):
            pass

    t = subjects[1].trials[0]
    subjects[1].trials[0] = BadTrial(t.name, t.t, t.delta, t.force, t.sha256, t.source)
    out = tmp_path / "store.h5"
    with pytest.raises(Boom):
        write_store(subjects, out)
    assert list(tmp_path.iterdir()) == []
    # an existing store is left as it was
    good = load_subjects(tree)
    write_store(good[:1], out)
    data = out.read_bytes()
    with pytest.raises(Boom):
        write_store(subjects, out)
    assert out.read_bytes() == data
    assert [p.name for p in tmp_path.iterdir()] == ["store.h5"]


def test_never_writes_under_data_raw(tmp_path):
    before = snapshot(RAW)
    target = RAW / "store.h5"
    result = CliRunner().invoke(cli, ["ingest", str(RAW / "S01"), "-o", str(target)])
    _assert_one_line_error(result, "data/raw")
    assert not target.exists() and snapshot(RAW) == before


def test_bundled_data_is_valid_and_synthetic():
    subjects = load_subjects(RAW)
    assert [s.subject_id for s in subjects] == [f"S0{i}" for i in range(1, 7)]
    for s in subjects:
        assert s.synthetic and s.truth is not None and len(s.trials) == 3
        for tr in s.trials:
            assert 999.5 <= tr.sample_rate_hz <= 2000.5
            assert tr.t[tr.fit_stop] - tr.t[tr.fit_start] >= 6.0
            assert 0.05 <= tr.noise_N <= 0.16


def test_parse_subject_toml_defaults():
    meta = parse_subject_toml('subject_id = "A"\nbody_region = "upper_arm_elbow"\n'
                              '[protocol]\nvelocity_mm_s = 250\nmax_compression_mm = 32\n')
    assert meta["protocol"]["contact_position_mm"] == 0.0
    assert meta["truth"] is None and meta["synthetic"] is False


def test_line_numbers_count_blank_lines(subj):
    # two blank lines after line 3, then a bad cell on original data line 6 -> file line 8
    rewrite_csv(subj / "T1.csv",
                lambda ls: ls[:3] + ["", ""] + ls[3:5] + ["0.0041,abc,0.1"] + ls[6:])
    _assert_one_line_error(_ingest_check(subj), "T1.csv:8", "column position_mm")


def test_far_beyond_max_names_the_line(subj):
    # one sample at 99 mm in a 32 mm trial: a jump no machine makes within a sample (a glitch,
    # found before the depth check, which then never sees it)
    rewrite_csv(subj / "T1.csv", lambda ls: ls[:100] + [ls[100].split(",")[0] + ",99.0,1.0"]
                + ls[101:])
    _assert_one_line_error(_ingest_check(subj), "T1.csv:101", "column position_mm",
                           "a jump the machine cannot make", "drop_rows = [101]")


def test_old_format_store_is_rewritten_and_refused_until_then(tree, tmp_path):
    store = tmp_path / "store.h5"
    write_store(load_subjects(tree), store)
    with h5py.File(store, "a") as h5:
        h5.attrs["format_version"] = 0
    with pytest.raises(IngestError, match=r"older or unknown format version \(0;"):
        read_store(store)
    assert write_store(load_subjects(tree), store) == "written"  # not "unchanged"
    assert read_store(store)


def test_ingest_refuses_to_overwrite_a_file_that_is_not_a_store(tree, tmp_path):
    other = tmp_path / "notes.json"
    other.write_text('{"keep": "me"}')
    result = CliRunner().invoke(cli, ["ingest", str(tree), "-o", str(other)])
    _assert_one_line_error(result, str(other), "not a momsafe store")
    assert other.read_text() == '{"keep": "me"}'


def test_store_inside_the_raw_tree_is_refused(tree, tmp_path):
    raw = tmp_path / "raw"
    shutil.copytree(tree, raw)
    result = CliRunner().invoke(cli, ["ingest", str(raw), "-o", str(raw / "S01" / "s.h5")])
    _assert_one_line_error(result, "inside the raw data it reads")
    assert not (raw / "S01" / "s.h5").exists()


def test_read_store_can_read_one_subject(tree, tmp_path):
    store = tmp_path / "store.h5"
    write_store(load_subjects(tree), store)
    every = read_store(store)
    one = read_store(store, [every[-1].subject_id])
    assert [s.subject_id for s in one] == [every[-1].subject_id]
    assert np.array_equal(one[0].trials[0].force, every[-1].trials[0].force)


def test_read_store_checks_the_units_attribute(tree, tmp_path):
    store = tmp_path / "store.h5"
    write_store(load_subjects(tree), store)
    with h5py.File(store, "a") as h5:
        h5["subjects/S01/trials/T1/t"].attrs["units"] = "ms"
    with pytest.raises(IngestError, match=r"trial S01/T1: dataset t has units 'ms', expected 's'"):
        read_store(store)
