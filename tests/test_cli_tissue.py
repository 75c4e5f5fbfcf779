"""The synth / ingest / fit commands end to end (CliRunner): outputs, exit codes, messages."""

from __future__ import annotations

import json
import shutil

import pytest
from click.testing import CliRunner
from tissue_helpers import RAW, make_tree, rewrite_csv, snapshot

from momsafe_cli.cli import cli
from momsafe_cli.tissue.fit import load_fit_json
from momsafe_cli.tissue.model import PARAM_NAMES, PARAM_UNITS


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    return make_tree(tmp_path_factory.mktemp("cli") / "raw", n_subjects=2, seed=21)


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.mark.parametrize("cmd", ["synth", "ingest", "fit"])
def test_help_has_example(cmd):
    r = run(cmd, "--help")
    assert r.exit_code == 0
    assert "Example" in r.output and f"momsafe {cmd} " in r.output


def test_quickstart_ingest_then_fit_store(tree, tmp_path):
    store = tmp_path / "out" / "store.h5"
    assert run("ingest", tree, "-o", store).exit_code == 0
    before = store.read_bytes()
    r = run("fit", store, "-o", tmp_path / "out" / "fits")
    assert r.exit_code == 0, r.output
    assert "gamma1" in r.stdout and "N/mm^3" in r.stdout
    for sid in ("S01", "S02"):
        f = tmp_path / "out" / "fits" / sid / "fit.json"
        _, doc = load_fit_json(f)
        assert doc["subject"] == sid
    assert store.read_bytes() == before  # the fit stage never modifies what it reads
    # default output beside the store
    r = run("fit", store, "--json")
    assert r.exit_code == 0
    assert (tmp_path / "out" / "fits" / "S01" / "fit.json").exists()


def test_json_for_subject_and_tree(tree, tmp_path):
    r = run("fit", tree / "S01", "--json", "--no-write")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["subject"] == "S01" and doc["model"] == "ode" and doc["n_trials"] == 3
    assert {n: doc["params"][n]["unit"] for n in PARAM_NAMES} == PARAM_UNITS
    assert set(doc["truth"]) == set(PARAM_NAMES)
    r = run("fit", tree, "--json", "--no-write", "--model", "closed-form")
    docs = json.loads(r.stdout)
    assert [d["subject"] for d in docs] == ["S01", "S02"]
    assert all(d["model"] == "closed-form" for d in docs)


def test_tree_with_bad_subject_fits_the_good_ones(tree, tmp_path):
    raw = tmp_path / "raw"
    shutil.copytree(tree, raw)
    rewrite_csv(raw / "S01" / "T3.csv", lambda ls: ls[:4] + ["0.1,x,1"] + ls[5:])
    out = tmp_path / "fits"
    r = run("fit", raw, "--out-dir", out)
    assert r.exit_code == 2
    assert "Traceback" not in r.output
    err = r.stderr.strip().splitlines()
    assert "T3.csv:5, column time_s" in err[0] or "T3.csv:5, column position_mm" in err[0]
    assert err[-1].endswith("1 of 2 subjects failed to fit: S01")
    assert (out / "S02" / "fit.json").exists() and not (out / "S01").exists()


def test_fit_not_converging_exit_3(tree, tmp_path):
    r = run("fit", tree / "S01", "--max-evals", "1", "--out-dir", tmp_path / "f")
    assert r.exit_code == 3
    assert "Traceback" not in r.output
    assert r.stderr.strip().count("\n") == 0 and "did not converge" in r.stderr
    assert not (tmp_path / "f" / "S01").exists()


def test_fit_bootstrap_option(tree):
    r = run("fit", tree / "S02", "--json", "--no-write", "--bootstrap", "4", "--seed", "3")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["ci_method"] == "bootstrap" and doc["bootstrap"]["n"] == 4


def test_fit_never_writes_under_data_raw(tmp_path):
    before = snapshot(RAW)
    r = run("fit", RAW / "S01", "-o", RAW / "fits")
    assert r.exit_code == 2 and "data/raw" in r.stderr
    assert snapshot(RAW) == before


def test_fit_bundled_tree_leaves_raw_untouched(tmp_path):
    before = snapshot(RAW)
    r = run("fit", RAW, "-o", tmp_path / "fits", "--json")
    assert r.exit_code == 0, r.output
    docs = json.loads(r.stdout)
    assert len(docs) == 6
    for d in docs:
        for n in ("gamma1", "gamma3", "c3"):
            assert d["params"][n]["value"] == pytest.approx(d["truth"][n], rel=0.03)
    assert snapshot(RAW) == before


def test_fit_json_write_is_atomic(tree, tmp_path, monkeypatch):
    """An interrupted fit.json write leaves no fit.json and no temporary file."""
    import pathlib

    real = pathlib.Path.write_text

    def half_then_fail(self, text, *a, **k):
        real(self, text[: len(text) // 2], *a, **k)
        raise KeyboardInterrupt

    monkeypatch.setattr(pathlib.Path, "write_text", half_then_fail)
    out = tmp_path / "fits"
    with pytest.raises(KeyboardInterrupt):
        from momsafe_cli.stages.fit import fit as run_fit

        run_fit(tree / "S01", out)
    monkeypatch.undo()
    leftovers = [p for p in out.rglob("*") if p.is_file()] if out.exists() else []
    assert leftovers == []


def test_bad_path_and_store_as_ingest_source(tree, tmp_path):
    r = run("fit", tmp_path)  # an empty folder
    assert r.exit_code == 2 and "no subject folders" in r.stderr
    store = tmp_path / "s.h5"
    assert run("ingest", tree, "-o", store).exit_code == 0
    r = run("ingest", store, "-o", tmp_path / "t.h5")
    assert r.exit_code == 2 and "not a store" in r.stderr


def test_commands_documented():
    text = (RAW.parents[1] / "docs" / "cli.md").read_text()
    for cmd in ("synth", "ingest", "fit"):
        assert f"## {cmd}" in text and f"momsafe {cmd} " in text
