"""Synthetic data: canonical format, determinism, realism, and refusal to overwrite real data."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from click.testing import CliRunner
from tissue_helpers import RAW, snapshot

from momsafe_cli.cli import cli
from momsafe_cli.errors import InputError
from momsafe_cli.rawdata import load_subjects
from momsafe_cli.tissue.model import PARAM_NAMES, TABLE_I
from momsafe_cli.tissue.synth import SynthConfig, write_synth


def test_cli_writes_canonical_format(tmp_path):
    out = tmp_path / "raw"
    r = CliRunner().invoke(cli, ["synth", str(out), "--subjects", "2", "--seed", "5"])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "S01", "S02"]
    assert sorted(p.name for p in (out / "S01").iterdir()) == [
        "T1.csv", "T2.csv", "T3.csv", "subject.toml"]
    assert (out / "S01" / "T1.csv").read_text().splitlines()[0] == "time_s,position_mm,force_N"
    meta = tomllib.loads((out / "S01" / "subject.toml").read_text())
    assert meta["synthetic"] is True and set(meta["truth"]) == set(PARAM_NAMES)
    assert "momsafe synth" in (out / "README.md").read_text()
    assert "synthetic" in (out / "README.md").read_text().lower()


def test_deterministic_from_seed(tmp_path):
    write_synth(tmp_path / "a", 2, 9)
    write_synth(tmp_path / "b", 2, 9)
    write_synth(tmp_path / "c", 2, 10)
    for name in ("S01/T1.csv", "S02/subject.toml", "S02/T3.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert (tmp_path / "a/S01/T1.csv").read_bytes() != (tmp_path / "c/S01/T1.csv").read_bytes()


def test_realistic_trials(tmp_path):
    (s,) = load_subjects(write_synth(tmp_path / "r", 1, 4)[0])
    for tr in s.trials:
        assert 999.5 < tr.sample_rate_hz < 1000.5
        assert 0.05 <= tr.noise_N <= 0.16
        assert tr.delta[0] < 0 and tr.delta[-1] < 0  # approach and retraction
        hold = tr.t[tr.fit_stop] - tr.t[tr.fit_start] - 32.0 / 250.0
        assert hold >= 6.0 - 1e-3
        assert tr.force[tr.fit_start:tr.fit_stop].max() > 5.0
    ratio = np.array([s.truth[n] for n in PARAM_NAMES]) / TABLE_I.as_array()
    assert np.all((ratio > 0.5) & (ratio < 2.0))


def test_rejects_bad_settings_and_real_data(tmp_path):
    with pytest.raises(InputError):
        write_synth(tmp_path / "x", 1, 0, SynthConfig(hold_s=(2.0, 3.0)))
    with pytest.raises(InputError):
        write_synth(tmp_path / "x", 1, 0, SynthConfig(rate_hz=100.0))
    real = tmp_path / "real" / "S01"
    real.mkdir(parents=True)
    (real / "subject.toml").write_text('subject_id = "S01"\n')
    with pytest.raises(InputError, match="not synthetic"):
        write_synth(tmp_path / "real", 1, 0)


def test_bundled_data_matches_its_command(tmp_path):
    """data/raw is exactly what the command in data/raw/README.md produces."""
    readme = (RAW / "README.md").read_text()
    assert "momsafe synth --out-dir data/raw --subjects 6 --seed 2026" in readme
    write_synth(tmp_path / "raw", 6, 2026,
                command="momsafe synth --out-dir data/raw --subjects 6 --seed 2026")
    assert snapshot(RAW).keys() == snapshot(tmp_path / "raw").keys()
    for rel in snapshot(RAW):
        a, b = RAW / rel, tmp_path / "raw" / rel
        if rel.endswith(".csv"):  # numbers to their printed precision (platform libm may differ)
            x = np.loadtxt(a, delimiter=",", skiprows=1)
            y = np.loadtxt(b, delimiter=",", skiprows=1)
            np.testing.assert_allclose(x, y, rtol=0, atol=2e-4, err_msg=rel)
        else:
            assert a.read_text() == b.read_text(), rel


def test_synth_files_get_the_permissions_of_any_output(tmp_path):
    """Written through the one atomic writer: not the 0600 of a bare temporary file."""
    import os

    from momsafe_cli.tissue.synth import write_synth

    umask = os.umask(0)
    os.umask(umask)
    write_synth(tmp_path / "raw", n_subjects=1, seed=3)
    files = [p for p in (tmp_path / "raw").rglob("*") if p.is_file()]
    assert files and all(p.stat().st_mode & 0o777 == 0o666 & ~umask for p in files)
    assert not list((tmp_path / "raw").rglob("*.tmp"))
