"""What leaves a study takes its outputs with it: a case dropped from ``[simulate] cases``, a
``[sweep]`` or ``[map]`` table removed from the pipeline file, fewer sweep points.  Before the
stages run, the files momsafe's stamps say it wrote for them are removed (only those, only in
the run's own folders), the run says so, and the report covers exactly what the pipeline runs.
(Subjects leaving: tests/test_subjects.py, with the report no longer built.)"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner
from study_helpers import copy_project, small_project

from momsafe_cli.cli import cli
from momsafe_cli.pipeline import runner
from momsafe_cli.pipeline.spec import load_spec
from momsafe_cli.report.collect import collect

SWEEP = "[sweep]\nl_index = [8.0, 12.0]\nchunk = 1\n"
MAP = ('[map]\nscenario = "free-bump"\nstrategies = ["none"]\n'
       "vary = { velocity = [0.1, 0.4] }\nchunk = 1\n")
#: What the finished run wrote for each table (one subject, two points or cells, chunks of 1).
TABLE_FILES = {
    "sweep": ["sweep/S01/chunk_0000.json", "sweep/S01/chunk_0001.json", "sweep/summary.csv"],
    "map": ["map/chunks/none/chunk_0000.json", "map/chunks/none/chunk_0001.json",
            "map/map.csv", "map/map.h5", "map/map.pdf"],
}


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished run of S01, cases adjust and none, a sweep and a map (no report: what it
    would show is what :func:`collect` reads): (root, spec, out)."""
    root, spec = small_project(tmp_path_factory.mktemp("departed"), subjects=("S01",),
                               extra=SWEEP + MAP)
    out = root / "out"
    result = _cli("run", spec, out)
    assert result.exit_code == 0, result.output
    data = collect(out)
    assert data.cases == ["adjust", "none"]
    assert data.sweep is not None and data.map is not None
    return root, spec, out


def _copy(finished, tmp_path):
    """A writable copy of the finished run (times kept: its items stay up to date)."""
    root, spec = copy_project(finished[0], finished[1], tmp_path / "proj")
    return spec, root / "out"


def _cli(command, spec, out, *args):
    return CliRunner().invoke(cli, [command, str(spec), "--out-dir", str(out), *args])


def _edit(spec: Path, old: str, new: str) -> None:
    text = spec.read_text(encoding="utf-8")
    assert old in text
    spec.write_text(text.replace(old, new), encoding="utf-8")


def _stamps(out: Path) -> set[str]:
    root = out / ".momsafe/stamps"
    return {p.relative_to(root).with_suffix("").as_posix() for p in root.rglob("*.json")}


def _leaves(spec, out, what: str, files: list[str]) -> None:
    """status says what would go (removing nothing); the run removes it and says so; the
    next run has nothing left to remove."""
    status = _cli("status", spec, out)
    assert status.exit_code == 0, status.output
    assert f"{what} left the study: would remove {', '.join(files)}" in status.output
    dry = _cli("run", spec, out, "--dry-run", "--json")
    assert json.loads(dry.stdout)["departed"] == {what: files}
    assert all((out / f).is_file() for f in files)
    result = _cli("run", spec, out)
    assert result.exit_code == 0, result.output
    assert f"{what} left the study: removed {', '.join(files)}" in result.output
    assert not any((out / f).exists() for f in files)
    again = _cli("run", spec, out)
    assert again.exit_code == 0 and "left the study" not in again.output, again.output


def test_a_case_dropped_from_cases_takes_its_simulations_with_it(finished, tmp_path):
    spec, out = _copy(finished, tmp_path)
    notes = out / "sims/S01/none-notes.txt"
    notes.write_text("not momsafe's")
    _edit(spec, 'cases = ["adjust", "none"]', 'cases = ["adjust"]')
    _leaves(spec, out, "case none", ["sims/S01/none.h5", "sims/S01/none.json"])
    assert notes.read_text() == "not momsafe's"  # not momsafe's: kept
    assert "simulate/S01__none" not in _stamps(out)
    assert (out / "sims/S01/adjust.h5").is_file()
    assert collect(out).cases == ["adjust"]  # what the report shows (summary.json "cases")


@pytest.mark.parametrize("table", ["sweep", "map"])
def test_a_removed_table_takes_its_outputs_with_it(finished, tmp_path, table):
    spec, out = _copy(finished, tmp_path)
    notes = out / table / "notes.txt"
    notes.write_text("not momsafe's")
    _edit(spec, SWEEP if table == "sweep" else MAP, "")
    _leaves(spec, out, f"[{table}]", TABLE_FILES[table])
    # Only the user's file is left in the folder (the chunk folders momsafe emptied are gone).
    assert [p.name for p in (out / table).rglob("*")] == ["notes.txt"]
    assert not {s for s in _stamps(out) if s.split("/")[0] in (table, f"{table}-summary")}
    data = collect(out)  # the report shows no sweep (map), and still the other
    assert (data.sweep is None) == (table == "sweep") and (data.map is None) == (table == "map")


def test_fewer_sweep_points_take_their_chunks_with_them(finished, tmp_path):
    spec, out = _copy(finished, tmp_path)
    _edit(spec, "l_index = [8.0, 12.0]", "l_index = [8.0]")
    _leaves(spec, out, "[sweep] chunks", ["sweep/S01/chunk_0001.json"])
    frame = pd.read_csv(out / "sweep/summary.csv")
    assert list(frame["l_index_Ns"]) == [8.0]


def test_only_what_the_stamps_record_in_the_runs_own_folders_is_removed(finished, tmp_path):
    """A stamp of an item no longer planned that names files outside the run's own folders
    (the run folder's top level, a folder beside it, through ``..``) removes none of them."""
    spec, out = _copy(finished, tmp_path)
    outside = out.parent / "outside.txt"
    outside.write_text("someone else's")
    (out / "sims/S01/gone.json").write_text("{}")
    stamps = out / ".momsafe/stamps/simulate"
    stamp = json.loads((stamps / "S01__none.json").read_text())
    stamp["outputs"] = {name: None for name in ("../outside.txt", "sims/../../outside.txt",
                                                 "store.h5", "criteria.json",
                                                 str(outside), "sims/S01/gone.json")}
    st = (out / "sims/S01/gone.json").stat()   # as momsafe wrote it (else it is kept)
    stamp["outputs"]["sims/S01/gone.json"] = {"size": st.st_size, "mtime_ns": st.st_mtime_ns}
    (stamps / "S01__gone.json").write_text(json.dumps(stamp))
    report = runner.status(load_spec(spec), out)
    assert report.departed == {"case gone": ["sims/S01/gone.json"]}
    result = _cli("run", spec, out)
    assert result.exit_code == 0, result.output
    assert "case gone left the study: removed sims/S01/gone.json" in result.output
    assert outside.read_text() == "someone else's"
    assert (out / "store.h5").is_file() and (out / "criteria.json").is_file()
    assert "simulate/S01__gone" not in _stamps(out)
    assert re.search(r"simulate\s+0\s+2\s", result.output), result.output  # nothing reran
