"""A file at an output path that momsafe did not write is never replaced or removed: ``momsafe
run`` knows its files by its stamps and claims (momsafe_cli/pipeline/cache.py) or their mark,
the commands that write files of their own (``simulate -o``, ``fit --out-dir``, ``map
--out-dir``, ``report``) by the mark each carries (momsafe_cli/owned.py).  A foreign file is
refused in one line naming it, before anything runs; ``--force`` takes it over."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import h5py
import pytest
from click.testing import CliRunner
from study_helpers import copy_project, small_project

from momsafe_cli.cli import cli
from momsafe_cli.owned import has_mark
from momsafe_cli.pipeline import runner
from momsafe_cli.pipeline.cache import CLAIMS_FILE, Cache
from momsafe_cli.pipeline.spec import load_spec

SWEEP = "[sweep]\nl_index = [8.0, 12.0]\nchunk = 1\n"
MAP = ('[map]\nscenario = "free-bump"\nstrategies = ["none"]\n'
       "vary = { velocity = [0.1, 0.4] }\nchunk = 1\n")
#: Every kind of output ``momsafe run`` writes (one of each), relative to the run folder.
RUN_OUTPUTS = ["store.h5", "fits/S01/fit.json", "criteria.json", "sims/S01/adjust.h5",
               "sims/S01/adjust.json", "sweep/S01/chunk_0000.json", "sweep/summary.csv",
               "map/chunks/none/chunk_0000.json", "map/map.csv", "map/map.h5", "map/map.pdf",
               "small.pdf", "small.summary.json", "small.summary.csv", "pipeline.json",
               "failures.json"]


def _foreign(path: Path, kind: str) -> bytes:
    """Put a file momsafe did not write at ``path``; return what a reader finds there."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if kind == "text":
        path.write_text('{"mine":1}')
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "json":     # JSON of another program, even one with a format key
        path.write_text(json.dumps({"format": "other-tool/2", "rows": [1, 2]}))
    elif kind == "hdf5":     # an HDF5 file of another program
        with h5py.File(path, "w") as h5:
            h5.attrs["format"] = "lab-archive"
            h5["x"] = [1.0, 2.0]
    elif kind == "symlink":  # a link to the user's file elsewhere
        target = path.parent.parent / f"elsewhere-{path.name}"
        target.write_text("the user's")
        path.symlink_to(target)
    return path.read_bytes()


def _invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def _refusal(result, path: Path) -> str:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.startswith("Error")]
    assert len(lines) == 1, result.stderr
    assert f"{path}: exists and momsafe did not write it" in lines[0], lines[0]
    assert "--force to take it over" in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def project(tmp_path):
    """A project of one subject, case adjust, a sweep, a map and the report."""
    return small_project(tmp_path, subjects=("S01",), cases=("adjust",), extra=SWEEP + MAP,
                         report=True)


@pytest.mark.parametrize("rel", RUN_OUTPUTS)
def test_run_refuses_a_foreign_file_at_any_output_path(project, tmp_path, rel):
    root, spec = project
    out = tmp_path / "O"
    target = out / rel
    kept = _foreign(target, "text")
    _refusal(_invoke("run", spec, "--out-dir", out), target)
    assert target.read_bytes() == kept
    written = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert written == {rel} | {".momsafe/lock"} & written, written   # nothing else written
    status = _invoke("status", spec, "--out-dir", out)
    assert status.exit_code == 0 and "a run would refuse: " in status.output, status.output


@pytest.mark.parametrize("kind", ["text", "empty", "json", "hdf5", "symlink"])
def test_every_kind_of_foreign_file_is_refused_and_force_takes_it_over(tmp_path, kind):
    root, spec = small_project(tmp_path, subjects=("S01",), cases=("adjust",))
    out = tmp_path / "O"
    for rel in ("fits/S01/fit.json", "sims/S01/adjust.h5"):
        target = out / rel
        kept = _foreign(target, kind)
        _refusal(_invoke("run", spec, "--out-dir", out), target)
        assert target.read_bytes() == kept and not (out / "store.h5").exists()
        target.unlink()
    target = out / "fits/S01/fit.json"
    _foreign(target, kind)
    done = _invoke("run", spec, "--out-dir", out, "--force")
    assert done.exit_code == 0, done.output
    assert not target.is_symlink() and has_mark(target)        # momsafe's now
    again = _invoke("run", spec, "--out-dir", out)              # and known as such
    assert again.exit_code == 0, again.output


def test_the_issue_case_fit_json_in_a_fresh_folder(tmp_path):
    root, spec = small_project(tmp_path, subjects=("S01",), cases=("adjust",))
    out = tmp_path / "O"
    (out / "fits/S01").mkdir(parents=True)
    (out / "fits/S01/fit.json").write_text('{"mine":1}')
    _refusal(_invoke("run", spec, "--out-dir", out), out / "fits/S01/fit.json")
    assert (out / "fits/S01/fit.json").read_text() == '{"mine":1}'


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    root, spec = small_project(tmp_path_factory.mktemp("finished"), subjects=("S01",),
                               cases=("adjust", "none"))
    done = _invoke("run", spec, "--out-dir", root / "out")
    assert done.exit_code == 0, done.output
    return root, spec


def test_a_finished_run_knows_its_own_files_and_refuses_a_new_foreign_one(finished, tmp_path):
    root, spec = copy_project(*finished, tmp_path / "proj")
    out = root / "out"
    again = _invoke("run", spec, "--out-dir", out, "--json")
    assert again.exit_code == 0, again.output
    assert {it["status"] for it in json.loads(again.stdout)["items"]} == {"reused"}
    # an edited output is still momsafe's path: rerun and rewritten, as before
    fit = out / "fits/S01/fit.json"
    fit.write_text(fit.read_text() + " ")
    assert _invoke("run", spec, "--out-dir", out).exit_code == 0
    # a case added to the study whose outputs the user already has there
    mine = out / "sims/S01/safe-stop.json"
    mine.write_text("the user's own")
    spec.write_text(spec.read_text().replace('"none"]', '"none", "safe-stop"]'))
    _refusal(_invoke("run", spec, "--out-dir", out), mine)
    assert mine.read_text() == "the user's own"
    # a stamp lost: its outputs carry momsafe's mark (the fit) or are claimed, else refused
    (out / ".momsafe/stamps/fit/S01.json").unlink()
    (out / ".momsafe/stamps/simulate/S01__none.json").unlink()
    found = runner.status(load_spec(spec), out).foreign
    assert sorted(Path(p).relative_to(out).as_posix() for p in found) == \
        ["sims/S01/none.json", "sims/S01/safe-stop.json"]   # the fit.json has its mark


def test_outputs_written_before_a_kill_are_claimed_and_taken_back(finished, tmp_path,
                                                                   monkeypatch):
    """Killed after an item's outputs and before its stamp: the resumed run knows them."""
    root, spec = copy_project(*finished, tmp_path / "proj")
    out = root / "out"
    spec.write_text(spec.read_text().replace('"none"]', '"none", "safe-stop"]'))
    real = Cache.record

    def killed(self, stage, item, *a, **k):
        if stage == "simulate" and item == "S01__safe-stop":
            raise KeyboardInterrupt          # as a SIGKILL there: outputs on disk, no stamp
        return real(self, stage, item, *a, **k)

    monkeypatch.setattr(Cache, "record", killed)
    _invoke("run", spec, "--out-dir", out)
    assert (out / "sims/S01/safe-stop.json").is_file()
    assert not (out / ".momsafe/stamps/simulate/S01__safe-stop.json").exists()
    claims = json.loads((out / CLAIMS_FILE).read_text())
    assert "sims/S01/safe-stop.json" in claims and "sims/S01/safe-stop.h5" in claims
    monkeypatch.setattr(Cache, "record", real)
    done = _invoke("run", spec, "--out-dir", out, "--json")
    assert done.exit_code == 0, done.output
    statuses = {it["id"]: it["status"] for it in json.loads(done.stdout)["items"]}
    assert statuses["simulate/S01/safe-stop"] == "ran"
    # settled: only the run's records (never stamped) are left claimed
    assert set(json.loads((out / CLAIMS_FILE).read_text())) <= {"pipeline.json", "failures.json"}


def test_a_departed_output_changed_since_momsafe_wrote_it_is_kept(finished, tmp_path):
    root, spec = copy_project(*finished, tmp_path / "proj")
    out = root / "out"
    mine = out / "sims/S01/none.json"
    mine.write_text("the user's now")                         # replaced after the run
    spec.write_text(spec.read_text().replace('["adjust", "none"]', '["adjust"]'))
    done = _invoke("run", spec, "--out-dir", out)
    assert done.exit_code == 0, done.output
    assert "case none left the study: removed sims/S01/none.h5" in done.output
    assert mine.read_text() == "the user's now"
    assert not (out / "sims/S01/none.h5").exists()


# ----------------------------------------------------------------------------- commands

@pytest.mark.parametrize("kind", ["text", "json", "hdf5", "symlink"])
def test_simulate_refuses_to_replace_a_foreign_run_file(tmp_path, kind):
    target = tmp_path / "runs" / "run.h5"
    kept = _foreign(target, kind)
    _refusal(_invoke("simulate", "-o", target), target)
    assert target.read_bytes() == kept
    done = _invoke("simulate", "-o", target, "--force")
    assert done.exit_code == 0, done.output
    assert has_mark(target) and not target.is_symlink()
    assert _invoke("simulate", "-o", target).exit_code == 0     # its own file: replaced


@pytest.mark.parametrize("suffix", ["png", "svg", "pdf"])
def test_simulate_refuses_to_replace_a_foreign_figure(tmp_path, suffix):
    """``--plot`` over a figure another program made (a plain image of that format) is refused
    before the run; its own figure (marked in the image's metadata) is replaced."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    target = tmp_path / f"fig.{suffix}"
    fig = plt.figure()
    fig.savefig(target, format=suffix)          # matplotlib's own metadata, not momsafe's
    plt.close(fig)
    kept = target.read_bytes()
    args = ("simulate", "--duration", "11", "--plot", target)
    _refusal(_invoke(*args), target)
    assert target.read_bytes() == kept
    done = _invoke(*args, "--force")
    assert done.exit_code == 0, done.output
    assert has_mark(target)
    assert _invoke(*args).exit_code == 0          # its own figure: replaced


@pytest.mark.parametrize("kind", ["text", "json", "symlink"])
def test_fit_refuses_to_replace_a_foreign_fit(tmp_path, kind):
    raw = tmp_path / "raw"
    shutil.copytree(Path(__file__).resolve().parents[1] / "data/raw/S01", raw / "S01")
    target = tmp_path / "fits/S01/fit.json"
    kept = _foreign(target, kind)
    _refusal(_invoke("fit", raw, "--out-dir", tmp_path / "fits"), target)
    assert target.read_bytes() == kept
    assert _invoke("fit", raw, "--out-dir", tmp_path / "fits", "--force").exit_code == 0
    assert has_mark(target)
    assert _invoke("fit", raw, "--out-dir", tmp_path / "fits").exit_code == 0


@pytest.mark.parametrize("name", ["map.csv", "map.h5", "map.pdf"])
def test_map_refuses_to_replace_a_foreign_file(tmp_path, name):
    out = tmp_path / "m"
    args = ("map", "--scenario", "free-bump", "--strategy", "none", "--vary",
            "velocity=0.1,0.4", "--out-dir", out)
    target = out / name
    kept = _foreign(target, "text")
    _refusal(_invoke(*args), target)
    assert target.read_bytes() == kept and not (out / "map.h5").exists() or name == "map.h5"
    assert _invoke(*args, "--force").exit_code == 0
    assert all(has_mark(out / n) for n in ("map.csv", "map.h5", "map.pdf"))
    assert _invoke(*args).exit_code == 0                          # its own files: replaced


@pytest.mark.parametrize("name", ["r.pdf", "r.summary.json", "r.summary.csv"])
def test_report_refuses_to_replace_a_foreign_file(finished, tmp_path, name):
    root, spec = copy_project(*finished, tmp_path / "proj")
    out = root / "out"
    target = tmp_path / "reports" / name
    kept = _foreign(target, "text")
    _refusal(_invoke("report", out, "-o", tmp_path / "reports/r.pdf"), target)
    assert target.read_bytes() == kept
    assert _invoke("report", out, "-o", tmp_path / "reports/r.pdf", "--force").exit_code == 0
    for n in ("r.pdf", "r.summary.json", "r.summary.csv"):
        assert has_mark(tmp_path / "reports" / n), n
    assert _invoke("report", out, "-o", tmp_path / "reports/r.pdf").exit_code == 0


def test_the_marks_are_those_momsafe_writes(finished):
    root, _ = finished
    out = root / "out"
    marked = [p for p in out.rglob("*") if p.is_file() and ".momsafe" not in p.parts
              and has_mark(p)]
    assert {p.relative_to(out).as_posix() for p in marked} >= {
        "store.h5", "fits/S01/fit.json", "sims/S01/adjust.h5", "sims/S01/none.h5"}
    assert not has_mark(out / "criteria.json")       # known by its stamp, not a mark
    assert os.path.exists(out / CLAIMS_FILE)
