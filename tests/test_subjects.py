"""Subjects in a pipeline: the subject_id names them (their folder is only where they came from),
two folders cannot be one subject, a renamed folder is a new source, and subjects that leave the
study take their outputs with them; the report's hints about subjects work when followed."""

from __future__ import annotations

import json
import re
import shlex
import shutil
from pathlib import Path

import h5py
import pytest
from click.testing import CliRunner
from study_helpers import copy_project, small_project

from momsafe_cli.cli import cli
from momsafe_cli.errors import StageMissingError
from momsafe_cli.pipeline import runner
from momsafe_cli.pipeline.executor import Executor
from momsafe_cli.pipeline.spec import load_spec
from momsafe_cli.report.collect import collect

#: The folder S02 is moved to, in the tests of a folder not named as its subject.
FOLDER = "lab-b"


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished run (with its report) of subjects S01 and S02: (root, spec, out)."""
    root, spec = small_project(tmp_path_factory.mktemp("subjects"), cases=("adjust",),
                               report=True)
    out = root / "out"
    result = _cli("run", spec, out)
    assert result.exit_code == 0, result.output
    return root, spec, out


def _copy(finished, tmp_path):
    """A writable copy of the finished run (times kept: its items stay up to date)."""
    root, spec = copy_project(finished[0], finished[1], tmp_path / "proj")
    return root, spec, root / "out"


def _cli(command, spec, out, *args):
    return CliRunner().invoke(cli, [command, str(spec), "--out-dir", str(out), *args])


def _run(spec, out):
    with Executor("local", 1) as ex:
        return runner.run(load_spec(spec), out, ex)


def _summary(out: Path) -> dict:
    return json.loads((out / "small.summary.json").read_text(encoding="utf-8"))


def _select(spec: Path, glob: str) -> None:
    text = spec.read_text(encoding="utf-8")
    text = re.sub(r'\nsubjects = "[^"]*"', "", text)
    spec.write_text(text.replace('raw = "data/raw"', f'raw = "data/raw"\nsubjects = "{glob}"'),
                    encoding="utf-8")


def _reasons(spec, out) -> dict:
    return {it.id: it.decision.reason for it in runner.status(load_spec(spec), out).items}


def _error_line(output: str) -> str:
    assert "Traceback" not in output, output
    lines = [x for x in output.splitlines() if x.startswith("Error:")]
    assert len(lines) == 1, output
    return lines[0]


# ----------------------------------------------------------------------------- identity

def test_a_subject_is_named_by_its_subject_id_not_its_folder(finished, tmp_path):
    root, spec, out = _copy(finished, tmp_path)
    (root / "data/raw/S02").rename(root / "data/raw" / FOLDER)
    result = _cli("run", spec, out)
    assert result.exit_code == 0, result.output
    ids = [it.id for it in runner.status(load_spec(spec), out).items]
    assert "fit/S02" in ids and "simulate/S02/adjust" in ids
    assert not any(FOLDER in i for i in ids)
    assert (out / "fits/S02/fit.json").is_file() and (out / "sims/S02/adjust.h5").is_file()
    assert not (out / "fits" / FOLDER).exists() and not (out / "sims" / FOLDER).exists()
    summary = _summary(out)
    assert summary["subjects"] == ["S01", "S02"]
    assert summary["config"]["tissue_per_subject"]["S02"]["tissue_source"] == "fit:S02"
    with h5py.File(out / "store.h5", "r") as h5:  # the store knows where S02 came from
        assert Path(h5["subjects/S02"].attrs["source"]).name == FOLDER

    # A subject.toml that breaks: still S02 (its fit stamp says so), rejected by the ingest,
    # not a subject that left.
    (root / "data/raw" / FOLDER / "subject.toml").write_text("subject_id = \n")
    report = runner.status(load_spec(spec), out)
    assert report.departed == {}
    assert {it.id: it.decision.reason for it in report.items}["fit/S02"] == \
        f"input {FOLDER}/subject.toml changed"


def test_two_folders_declaring_one_subject_id_are_one_error_naming_both(tmp_path):
    root, spec = small_project(tmp_path, cases=("adjust",))
    raw = root / "data/raw"
    shutil.copytree(raw / "S02", raw / "S02-again")
    for command in ("run", "status"):
        result = _cli(command, spec, root / "out")
        assert result.exit_code == 2, result.output
        line = _error_line(result.output)
        assert "subject_id 'S02' is declared by 2 subject folders" in line
        assert str(raw / "S02") in line and str(raw / "S02-again") in line
    assert not (root / "out/store.h5").exists()  # nothing ran
    result = CliRunner().invoke(cli, ["ingest", str(raw), "-o", str(tmp_path / "store.h5")])
    assert result.exit_code == 2, result.output
    assert "2 of 3 subjects failed to ingest: S02, S02-again" in result.output
    with h5py.File(tmp_path / "store.h5", "r") as h5:  # neither folder is taken for S02
        assert list(h5["subjects"]) == ["S01"]


# ----------------------------------------------------------------------------- renamed folder

def test_a_renamed_folder_rewrites_the_store_and_status_says_why(finished, tmp_path):
    root, spec, out = _copy(finished, tmp_path)
    input_sha = _summary(out)["input_sha256"]
    (root / "data/raw/S02").rename(root / "data/raw" / FOLDER)
    reasons = _reasons(spec, out)
    moved = f"subject S02 moved (folder S02 -> {FOLDER})"
    assert reasons["ingest/store"] == moved and reasons["fit/S02"] == moved
    assert reasons["fit/S01"] == reasons["simulate/S01/adjust"] == "up to date"
    status = _cli("status", spec, out)
    assert status.exit_code == 0 and moved in status.output
    report = _run(spec, out)
    statuses = {it.id: it.status for it in report.items}
    assert not report.failures, statuses
    assert statuses["ingest/store"] == "ran" and statuses["fit/S01"] == "reused"
    with h5py.File(out / "store.h5", "r") as h5:
        assert Path(h5["subjects/S02"].attrs["source"]).name == FOLDER
        assert json.loads(h5.attrs["sources"]) == [["S01", "S01"], ["S02", FOLDER]]
    summary = _summary(out)
    assert summary["subjects"] == ["S01", "S02"]
    assert summary["input_sha256"] == input_sha  # the data's hash, wherever it lies


# ----------------------------------------------------------------------------- leaving the study

def test_narrowing_the_subjects_removes_the_departed_outputs_and_widening_restores_them(
        finished, tmp_path):
    root, spec, out = _copy(finished, tmp_path)
    notes = out / "sims/S02/notes.txt"
    notes.write_text("not momsafe's")
    _select(spec, "S01")
    files = ["fits/S02/fit.json", "sims/S02/adjust.h5", "sims/S02/adjust.json"]
    status = _cli("status", spec, out)
    assert f"S02 left the study: would remove {', '.join(files)}" in status.output
    assert (out / files[0]).is_file()  # status removes nothing
    result = _cli("run", spec, out)
    assert result.exit_code == 0, result.output
    assert f"S02 left the study: removed {', '.join(files)}" in result.output
    assert not any((out / f).exists() for f in files) and not (out / "fits/S02").exists()
    assert notes.read_text() == "not momsafe's"  # not momsafe's: kept
    stamps = out / ".momsafe/stamps"
    assert not [p for p in stamps.rglob("*.json") if p.stem.startswith("S02")]
    assert _summary(out)["subjects"] == ["S01"]  # exactly the current subjects
    again = _cli("run", spec, out)
    assert again.exit_code == 0 and "left the study" not in again.output

    _select(spec, "*")
    assert _reasons(spec, out)["ingest/store"] == "new subject S02 (folder S02)"
    spec.write_text(spec.read_text().replace("enabled = true", "enabled = false"))  # faster
    report = _run(spec, out)
    assert {it.id: it.status for it in report.items}["fit/S02"] == "ran"
    assert not report.departed and not report.failures
    assert collect(out).subjects == ["S01", "S02"]  # what the report would cover


def test_a_removed_subject_folder_leaves_the_study(finished, tmp_path):
    root, spec, out = _copy(finished, tmp_path)
    shutil.rmtree(root / "data/raw/S02")
    report = runner.status(load_spec(spec), out)
    assert report.departed == {"S02": ["fits/S02/fit.json", "sims/S02/adjust.h5",
                                       "sims/S02/adjust.json"]}
    assert _reasons(spec, out)["ingest/store"] == "subject S02 left the study"


def test_a_report_no_longer_built_is_kept_and_said_to_be(finished, tmp_path):
    """Unlike what leaves the study (tests/test_departed.py), a report the pipeline no longer
    builds is kept — and every status and run says it no longer follows the run."""
    root, spec, out = _copy(finished, tmp_path)
    files = [out / f"small{suffix}" for suffix in (".pdf", ".summary.json", ".summary.csv")]
    before = {p: p.read_bytes() for p in files}
    # (The copy's report would rerun: its options record the PDF's absolute path.)
    decided = _reasons(spec, out)["report/small"]
    text = spec.read_text()
    spec.write_text(text.replace("enabled = true", "enabled = false"))
    line = ("report small.pdf is no longer rebuilt ([report] enabled = false): kept, but it "
            "shows the run that built it, not later changes")
    assert line in _cli("status", spec, out).output
    assert line in _cli("run", spec, out, "--dry-run").output
    listed = json.loads(_cli("status", spec, out, "--json").stdout)["not_rebuilt"]
    assert listed == {"small.pdf": "[report] enabled = false"}
    result = _cli("run", spec, out)
    assert result.exit_code == 0 and line in result.output, result.output
    assert {p: p.read_bytes() for p in files} == before

    spec.write_text(text.replace('name = "small"', 'name = "renamed"'))
    assert ("report small.pdf is no longer rebuilt (the report is now renamed.pdf)"
            in _cli("status", spec, out).output)

    spec.write_text(text)  # built again: decided as before it was turned off
    status = _cli("status", spec, out)
    assert "no longer rebuilt" not in status.output
    assert _reasons(spec, out)["report/small"] == decided


def test_a_report_moved_by_its_output_is_kept_and_said_to_be(finished, tmp_path):
    """Only ``[report] output`` changes: the report is built at the new path, and the earlier
    PDF, kept, is said to be no longer rebuilt by status and by every run after."""
    root, spec, out = _copy(finished, tmp_path)
    old = out / "small.pdf"
    before = old.read_bytes()
    spec.write_text(spec.read_text().replace("[report]\n", '[report]\noutput = "out/moved.pdf"\n',
                                             1))
    line = ("report small.pdf is no longer rebuilt (the report is now moved.pdf): kept, but "
            "it shows the run that built it, not later changes")
    assert line in _cli("status", spec, out).output
    for _ in range(2):               # the run that moves it, and the next one
        result = _cli("run", spec, out)
        assert result.exit_code == 0 and line in result.output, result.output
    assert (out / "moved.pdf").is_file() and old.read_bytes() == before
    assert json.loads(_cli("status", spec, out, "--json").stdout)["not_rebuilt"] == {
        "small.pdf": "the report is now moved.pdf"}


def test_status_of_a_run_named_by_a_relative_folder_reads_it_as_the_run_did(finished,
                                                                           monkeypatch):
    root, spec, out = finished
    monkeypatch.chdir(out.parent)
    status = _cli("status", spec, Path(out.name))  # read only: the module's run itself
    assert status.exit_code == 0, status.output
    assert "0 of 7 items would run" in status.output, status.output


# ----------------------------------------------------------------------------- report hints

def _narrow_store(root: Path, out: Path) -> None:
    """Replace the run's store by one of S01 alone, as a hand-run ingest would."""
    only = root / "only"
    shutil.copytree(root / "data/raw/S01", only / "S01")
    result = CliRunner().invoke(cli, ["ingest", str(only), "-o", str(out / "store.h5")])
    assert result.exit_code == 0, result.output


def _follow(hint: str, choice: str, raw: Path) -> None:
    """Do what the hint says: remove the folders it names, or run its commands."""
    if choice == "remove":
        said = re.search(r"remove (.+?);", hint)
        assert said, hint
        for path in said.group(1).split(" and "):
            shutil.rmtree(path)
        return
    commands = re.findall(r"`(momsafe [^`]+)`", hint.split("if it is,", 1)[1])
    assert commands, hint
    for command in commands:
        args = shlex.split(command)[1:]
        if "RAW" in args:  # the hint says what RAW is: a raw tree holding the subjects' folders
            assert "RAW: a raw tree holding S02's folder" in hint
            args[args.index("RAW")] = str(raw)
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 0, (command, result.output)


@pytest.mark.parametrize("without_fit", [False, True], ids=["fit", "simulations only"])
@pytest.mark.parametrize("choice", ["remove", "ingest"])
def test_the_hints_for_a_subject_not_in_the_store_work(finished, tmp_path, choice, without_fit):
    root, spec, out = _copy(finished, tmp_path)
    _narrow_store(root, out)
    if without_fit:
        shutil.rmtree(out / "fits/S02")
    with pytest.raises(StageMissingError) as err:
        collect(out)
    hint = err.value.message
    assert "S02" in hint and "is not in store.h5" in hint
    _follow(hint, choice, root / "data/raw")
    if choice == "ingest":  # named where the fit records it came from: nothing to fill in
        assert ("RAW" in hint) == without_fit
    data = collect(out)
    assert data.subjects == (["S01"] if choice == "remove" else ["S01", "S02"])


@pytest.mark.parametrize("own", [False, True], ids=["misplaced", "duplicate"])
def test_the_hint_for_a_fit_under_its_folder_name_works(finished, tmp_path, own):
    """Outputs named by folder (as runs did before subjects were named by subject_id)."""
    root, spec, out = _copy(finished, tmp_path)
    for stage in ("fits", "sims"):
        (shutil.copytree if own else shutil.move)(out / stage / "S02", out / stage / FOLDER)
    with pytest.raises(Exception) as err:
        collect(out)
    hint = err.value.message
    assert f"fit is for subject 'S02' but lies in {FOLDER}/" in hint
    for step in hint.split(": ", 1)[1].split("; "):
        if step.startswith("rename "):
            src, dst = step[len("rename "):].split(" to ")
            Path(src).rename(dst)
        else:
            shutil.rmtree(re.match(r"remove (\S+)", step).group(1))
    assert collect(out).subjects == ["S01", "S02"]
