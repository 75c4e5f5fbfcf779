"""Cache keys from the code that runs: each stage's fingerprint is the source its stage function
reaches through imports (momsafe_cli.pipeline.sources), so editing a module reruns exactly the
stages that reach it."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from momsafe_cli.cli import cli
from momsafe_cli.pipeline import runner
from momsafe_cli.pipeline.executor import Executor
from momsafe_cli.pipeline.sources import all_modules, module_file, reached_modules
from momsafe_cli.pipeline.spec import load_spec

REPO = Path(__file__).resolve().parents[1]
STAGE_MODULES = ("momsafe_cli.stages.ingest", "momsafe_cli.stages.fit",
                 "momsafe_cli.stages.criteria", "momsafe_cli.stages.simulate",
                 "momsafe_cli.stages.sweep", "momsafe_cli.stages.map",
                 "momsafe_cli.stages.map_files", "momsafe_cli.report.build")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """One subject, one case, a report: every stage once, then everything up to date."""
    root = tmp_path_factory.mktemp("sources") / "proj"
    shutil.copytree(REPO / "data" / "raw" / "S01", root / "data" / "raw" / "S01")
    (root / "pipelines").mkdir()
    spec = root / "pipelines" / "one.toml"
    spec.write_text('[pipeline]\nname = "one"\n[criteria]\nl_index_Ns = 10.0\n'
                    '[simulate]\ncases = ["adjust"]\n')
    out = root / "out"
    with Executor("local", 1) as ex:
        report = runner.run(load_spec(spec), out, ex)
    assert not report.failures
    return spec, out


#: Stage modules that import inside functions on purpose: the report builds its pages in
#: worker processes, so its main process never imports matplotlib (docs/report.md); the map's
#: files stage imports its figures only to draw them, so that planning a run does not.
LAZY = {"momsafe_cli.report.build", "momsafe_cli.stages.map_files"}


@pytest.mark.parametrize("module", STAGE_MODULES)
def test_static_graph_is_what_importing_runs(module):
    """The statically computed reach equals the momsafe modules a fresh interpreter has loaded
    after importing the stage's module (the library has no hidden lazy imports)."""
    code = (f"import sys, {module}; print(sorted(m for m in sys.modules "
            "if m == 'momsafe_cli' or m.startswith('momsafe_cli.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, check=True).stdout
    loaded, reached = set(eval(out)), set(reached_modules(module))
    if module in LAZY:
        # imports inside its functions run only when called: the static reach is a superset
        assert loaded < reached
    else:
        assert loaded == reached


def test_relative_and_function_level_imports_count(tmp_path):
    pkg = tmp_path / "momsafe_cli"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "a.py").write_text("from . import b\ndef f():\n    from ..c import g\n")
    (pkg / "sub" / "b.py").write_text("")
    (pkg / "c.py").write_text("import momsafe_cli.d\n")
    (pkg / "d.py").write_text("")
    (pkg / "e.py").write_text("")
    assert reached_modules("momsafe_cli.sub.a", pkg) == (
        "momsafe_cli", "momsafe_cli.c", "momsafe_cli.d", "momsafe_cli.sub", "momsafe_cli.sub.a",
        "momsafe_cli.sub.b")


def _would_run(spec, out, edited: str | None) -> set:
    target = module_file(edited) if edited else None

    def read(path):
        data = Path(path).read_bytes()
        return data + b"\n# edited\n" if path == target else data

    return {it.id for it in runner.status(load_spec(spec), out, read_source=read).items
            if it.decision.run}


def _expected(items, module: str) -> set:
    """Items whose stage reaches ``module``, and everything downstream of them (their keys
    are inputs of the downstream items)."""
    sources = runner.stage_sources(items)
    rerun: set = set()
    for it in items:  # planned in dependency order
        if module in sources[it.stage] or any(d in rerun for d in it.deps):
            rerun.add(it.id)
    return rerun


def test_editing_each_module_reruns_exactly_the_stages_reaching_it(study):
    spec, out = study
    assert _would_run(spec, out, None) == set()
    items = runner.plan(load_spec(spec), out)
    for module in all_modules():
        assert _would_run(spec, out, module) == _expected(items, module), module


@pytest.mark.parametrize("module, runs, not_runs", [
    ("momsafe_cli.tissue.model", {"fit", "simulate"}, set()),
    ("momsafe_cli.sim.kernel", {"simulate"}, {"fit", "ingest", "criteria"}),
    ("momsafe_cli.robot.arm", {"simulate"}, {"fit", "ingest", "criteria"}),
    ("momsafe_cli.control.adjustment", {"simulate"}, {"fit", "ingest", "criteria"}),
    ("momsafe_cli.control.observer", {"simulate"}, {"fit", "ingest", "criteria"}),
    ("momsafe_cli.report.figures", {"report"}, {"fit", "ingest", "criteria", "simulate"}),
    ("momsafe_cli.rawdata", {"ingest", "fit"}, {"criteria"}),
    ("momsafe_cli.tissue.synth", set(), {"ingest", "fit", "criteria", "simulate", "report"}),
    ("momsafe_cli.pipeline.runner", set(), {"ingest", "fit", "criteria", "simulate", "report"}),
    ("momsafe_cli.cli.simulate", set(), {"ingest", "fit", "criteria", "simulate", "report"}),
])
def test_the_stages_named_in_the_issue(study, module, runs, not_runs):
    spec, out = study
    stages = {i.split("/")[0] for i in _would_run(spec, out, module)}
    assert runs <= stages and not (not_runs & stages)


def test_the_reason_names_the_code(study):
    spec, out = study
    target = module_file("momsafe_cli.sim.kernel")
    report = runner.status(load_spec(spec), out, read_source=lambda p: Path(p).read_bytes()
                           + (b"#" if p == target else b""))
    why = {it.id: it.decision.reason for it in report.items}
    assert why["simulate/S01/adjust"] == "momsafe's simulate code changed"
    assert why["fit/S01"] == "up to date"
    # the report reads run files through momsafe_cli.sim, so it reaches the kernel too
    assert why["report/one"] in ("momsafe's report code changed",
                                 "input simulate/S01/adjust changed")


def test_status_json_lists_each_stages_sources(study):
    spec, out = study
    res = CliRunner().invoke(cli, ["status", str(spec), "-o", str(out), "--json"])
    assert res.exit_code == 0, res.output
    sources = json.loads(res.stdout)["sources"]
    assert set(sources) == {"ingest", "fit", "criteria", "simulate", "report"}
    assert "momsafe_cli.sim.kernel" in sources["simulate"]
    assert "momsafe_cli.sim.kernel" not in sources["fit"]
    assert "momsafe_cli.report.figures" in sources["report"]
    assert sources["criteria"] == list(reached_modules("momsafe_cli.stages.criteria"))
