"""A study project for the end-to-end tests: the bundled pipeline file on bundled subjects.

The session fixture ``study`` (conftest.py) runs one; a test that changes a run works on a
:func:`copy_study` of it.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from momsafe_cli.pipeline.runner import RunReport

REPO = Path(__file__).resolve().parents[1]
BUNDLED_PIPELINE = REPO / "pipelines" / "upper_arm_validation.toml"
#: Two subjects are enough for everything the readers check (per-subject pages, ordering).
STUDY_SUBJECTS = ("S01", "S02")
#: Points per map axis in the test study (the bundled file's 10 x 10 map is 200 runs of 20 s,
#: a third of the study's time; 4 x 4 exercises the same stages and pages).
STUDY_MAP_POINTS = 4


@dataclass(frozen=True)
class Study:
    """A project folder (data/raw, pipelines/, reports/) and its run directory."""

    root: Path
    spec: Path          # the pipeline file
    out: Path           # the run directory (OUT of ``momsafe run``)
    name: str           # the pipeline's name
    report: Path | None  # the PDF the pipeline's report stage writes (None if disabled)
    first: RunReport | None = None  # what the run did (None for a copy)


def _study(root: Path, spec: Path, first: RunReport | None = None) -> Study:
    from momsafe_cli.pipeline.spec import load_spec

    s = load_spec(spec)
    return Study(root, spec, root / "out", s.name, s.report_path(root / "out"), first)


def make_study(root, subjects=STUDY_SUBJECTS, name: str | None = None) -> Study:
    """Write a project at ``root``: the bundled pipeline file (its ``[pipeline] name`` set to
    ``name`` if given; the report is titled by it; its map :data:`STUDY_MAP_POINTS` points
    per axis) and ``subjects`` of data/raw."""
    root = Path(root)
    for sid in subjects:
        shutil.copytree(REPO / "data" / "raw" / sid, root / "data" / "raw" / sid)
    (root / "pipelines").mkdir(parents=True)
    spec = root / "pipelines" / BUNDLED_PIPELINE.name
    text = BUNDLED_PIPELINE.read_text(encoding="utf-8")
    if name is not None:
        lines = [ln for ln in text.splitlines() if ln.startswith("name = ")]
        assert len(lines) == 1, f"{BUNDLED_PIPELINE.name}: expected one name = line"
        text = text.replace(lines[0], f"name = {json.dumps(name)}", 1)
    vary = [ln for ln in text.splitlines() if ln.startswith("vary = ")]
    assert len(vary) == 1 and vary[0].count("num = 10") == 2, \
        f"{BUNDLED_PIPELINE.name}: expected one [map] vary = line with two num = 10"
    text = text.replace(vary[0], vary[0].replace("num = 10", f"num = {STUDY_MAP_POINTS}"), 1)
    spec.write_text(text, encoding="utf-8")
    return _study(root, spec)


def run_study(study: Study, **kw) -> Study:
    """Run the study's pipeline serially into its run directory; the RunReport in ``first``."""
    from momsafe_cli.pipeline import runner
    from momsafe_cli.pipeline.executor import Executor
    from momsafe_cli.pipeline.spec import load_spec

    with Executor("local", 1) as ex:
        report = runner.run(load_spec(study.spec), study.out, ex, **kw)
    return _study(study.root, study.spec, report)


def copy_project(root, spec, dst) -> tuple[Path, Path]:
    """A writable copy at ``dst`` of a project and its runs, and its pipeline file: same folder
    names and modification times (the pipeline cache compares outputs by size and mtime), so
    its items stay up to date — except a report, whose stamp records the PDF's path."""
    dst = Path(dst)
    shutil.copytree(root, dst, copy_function=shutil.copy2)
    return dst, dst / Path(spec).relative_to(root)


def copy_study(study: Study, dst) -> Study:
    """A writable copy of a study's project and run (:func:`copy_project`), taken under the
    run's lock: a test that runs the shared study again in place (another worker process)
    cannot change it halfway through the copy."""
    from momsafe_cli.pipeline.lock import run_lock

    with run_lock(study.out):
        return _study(*copy_project(study.root, study.spec, dst))


def copy_run(study: Study, dst) -> Path:
    """A writable copy of a study's run directory alone at ``dst`` (modification times kept,
    under the run's lock as :func:`copy_study`); give it the same folder name as the run's to
    keep the report's footers, and so its page cache, the same."""
    from momsafe_cli.pipeline.lock import run_lock

    with run_lock(study.out):
        shutil.copytree(study.out, dst, copy_function=shutil.copy2)
    return Path(dst)


def small_project(tmp_path, subjects=("S01", "S02"), cases=("adjust", "none"), *, extra="",
                  report=False, raw="data/raw", name="small", report_output=None):
    """A small project at ``tmp_path/proj``: ``subjects`` of the bundled data under ``raw`` and
    ``pipelines/small.toml`` (L_index 10 N*s given directly, ``cases``, ``extra`` TOML, the
    report on or off and its output); returns (root, pipeline file)."""
    root = Path(tmp_path) / "proj"
    for s in subjects:
        shutil.copytree(REPO / "data" / "raw" / s, root / raw / s)
    (root / "pipelines").mkdir(parents=True)
    spec = root / "pipelines" / "small.toml"
    output = f'output = "{report_output}"' if report_output else ""
    spec.write_text(f"""
[pipeline]
name = "{name}"
[data]
raw = "{raw}"
[criteria]
l_index = 10.0
[simulate]
cases = {json.dumps(list(cases))}
{extra}
[report]
enabled = {"true" if report else "false"}
{output}
""")
    return root, spec
