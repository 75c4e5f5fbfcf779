"""The command line as a new user meets it: the verdict line, -v/-q/--version everywhere, the
whole command list, where reports go, one vocabulary (old spellings warn), shell completion,
and the small messages."""

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner

from momsafe_cli.cli import COMMANDS, cli
from momsafe_cli.cli.verdict import verdict_line
from momsafe_cli.errors import ConfigError
from momsafe_cli.layout import default_report_path, report_summary_paths
from momsafe_cli.pipeline.spec import find_default_pipeline, load_spec

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _restore_log_level():
    """-v/-q set the level of momsafe's loggers for the process: leave it as found."""
    import logging

    logger = logging.getLogger("momsafe_cli")
    level = logger.level
    yield
    logger.setLevel(level)


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def _project(tmp_path, name="tiny", body="[criteria]\nl_index = 10.0\n"
                                         "[simulate]\ncases = [\"adjust\"]\n"):
    root = tmp_path / "proj"
    shutil.copytree(REPO / "data" / "raw" / "S01", root / "data" / "raw" / "S01")
    (root / "pipelines").mkdir(parents=True)
    spec = root / "pipelines" / f"{name}.toml"
    spec.write_text(f"[pipeline]\nname = \"{name}\"\n{body}")
    return root, spec


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """One subject, the adjust case, the report: `momsafe run -v` once, as a user would (-v
    only adds the log on stderr, which test_run_dash_v_logs_every_stage_on_stderr reads)."""
    import logging

    logger = logging.getLogger("momsafe_cli")
    level = logger.level
    root, spec = _project(tmp_path_factory.mktemp("ux"))
    try:
        result = invoke("run", spec, "-v")
    finally:
        logger.setLevel(level)
    return root, spec, result


# ------------------------------------------------------------------------- the verdict line

def _summary(checks, pipeline_failures=0):
    passed = sum(1 for c in checks if c["passed"])
    return {"verdict": {"n_checks": len(checks), "passed": passed,
                        "failed": len(checks) - passed, "pipeline_failures": pipeline_failures,
                        "all_passed": passed == len(checks) and not pipeline_failures},
            "checks": checks}


def _check(name, subject, passed):
    return {"name": name, "subject": subject, "passed": passed}


def test_verdict_line_groups_checks_and_ranges_subjects():
    subjects = ["S01", "S02", "S03", "S04", "S05", "S06"]
    checks = [_check("Peak true |L_c| (adjust)", s, False) for s in subjects]
    checks += [_check("Escape: final force (adjust)", s, s not in ("S02", "S03")) for s in subjects]
    checks += [_check("RMS thing", s, True) for s in subjects]
    line = verdict_line(_summary(checks))
    assert line == ("10 of 18 checks passed, 8 failed: peak true |L_c| (adjust) for S01–S06; "
                    "escape: final force (adjust) for S02, S03")


@pytest.mark.parametrize("subjects, expected", [
    (["S01", "S02", "S03", "S05"], "S01–S03, S05"),
    (["S09", "S10", "S11"], "S09–S11"),
    (["S1", "S01", "S02"], "S1, S01, S02"),        # different widths: no range
    (["alice", "bob", "carol"], "alice, bob, carol"),
    (["A1", "B2", "B3", "B4"], "A1, B2–B4"),
])
def test_verdict_line_subject_ranges(subjects, expected):
    line = verdict_line(_summary([_check("Fit quality: R²", s, False) for s in subjects]))
    assert line.endswith(f"failed: fit quality: R² for {expected}")


def test_verdict_line_all_passed_and_pipeline_failures():
    checks = [_check("Escape", "S01", True), _check("Escape", "S02", True)]
    assert verdict_line(_summary(checks)) == "2 of 2 checks passed"
    assert verdict_line(_summary(checks, pipeline_failures=2)) == \
        "2 of 2 checks passed; 2 pipeline items failed (not in the report)"


def test_run_ends_with_the_report_and_its_verdict(tiny):
    root, spec, result = tiny
    assert result.exit_code == 0, result.output
    pdf = root / "out" / "tiny" / "tiny.pdf"
    summary = json.loads(report_summary_paths(pdf)[0].read_text())
    lines = result.stdout.strip().splitlines()
    assert lines[-2] == f"report: {pdf.resolve()}"
    assert lines[-1] == f"verdict: {verdict_line(summary)}"
    assert lines[-1].startswith(f"verdict: {summary['verdict']['passed']} of "
                                f"{summary['verdict']['n_checks']} checks passed")
    assert not (root / "reports").exists()  # nothing outside the run folder


def test_strict_run_exits_1_on_a_failed_check_even_when_reused(tiny):
    root, spec, _ = tiny
    summary = json.loads(report_summary_paths(root / "out/tiny/tiny.pdf")[0].read_text())
    assert not summary["verdict"]["all_passed"]  # at L_index 10 N*s the true momentum overshoots
    again = invoke("run", spec)  # everything reused: the verdict comes from the file on disk
    assert again.exit_code == 0, again.output
    assert again.stdout.strip().splitlines()[-1] == f"verdict: {verdict_line(summary)}"
    strict = invoke("run", spec, "--strict")
    assert strict.exit_code == 1 and "Traceback" not in strict.output
    doc = json.loads(invoke("run", spec, "--json").stdout)
    assert doc["verdict"] == summary["verdict"]
    assert doc["verdict_line"] == verdict_line(summary)


def test_report_prints_the_same_verdict_line(tiny, tmp_path):
    root, spec, run_result = tiny
    out = tmp_path / "again.pdf"
    result = invoke("report", root / "out" / "tiny", "-o", out)
    assert result.exit_code == 0, result.output
    assert result.stdout.strip().splitlines()[-1] == run_result.stdout.strip().splitlines()[-1]


# ------------------------------------------------------------------ -v, -q, --version everywhere

@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_takes_version_verbose_and_quiet(name):
    result = invoke(name, "--version")
    assert result.exit_code == 0 and result.output.startswith("momsafe, version ")
    for flags in (["-v"], ["-vv"], ["-q"]):
        result = invoke(name, *flags, "--help")
        assert result.exit_code == 0, result.output
    text = invoke(name, "--help").output
    assert "-v, --verbose" in text and "-q, --quiet" in text and "--version" in text


def test_verbosity_adds_up_over_group_and_command():
    import logging

    logger = logging.getLogger("momsafe_cli")
    for args, level in ((["criteria", "--energy", "1"], logging.WARNING),
                        (["criteria", "-v", "--energy", "1"], logging.INFO),
                        (["-v", "criteria", "-v", "--energy", "1"], logging.DEBUG),
                        (["criteria", "-q", "--energy", "1"], logging.ERROR),
                        (["-v", "criteria", "-q", "--energy", "1"], logging.WARNING)):
        assert invoke(*args).exit_code == 0
        assert logger.level == level, args


def test_run_dash_v_logs_every_stage_on_stderr(tiny):
    root, spec, result = tiny
    assert result.exit_code == 0, result.output
    err = result.stderr
    for needle in ("momsafe_cli.stages.ingest: read 1 subject, 3 trials from",
                   "momsafe_cli.stages.ingest: store ",
                   "momsafe_cli.stages.fit: fitted S01 (3 trials): R^2",
                   "momsafe_cli.stages.criteria: v_c 0.25 m/s -> L_index [10.0, 10.0] N*s",
                   "momsafe_cli.stages.simulate: ran paper-clamp, strategy adjust",
                   "momsafe_cli.stages.simulate: wrote ",
                   "momsafe_cli.pipeline.runner: fit/S01: ran in ",
                   "momsafe_cli.pipeline.runner: report/tiny: ran in "):
        assert needle in err, needle
    assert f"wrote {(root / 'out/tiny/tiny.pdf').resolve()}" in err
    assert "INFO" not in result.stdout
    quiet = invoke("run", spec, "-q")  # all reused now
    assert quiet.exit_code == 0 and quiet.stderr == ""


def test_stage_commands_log_what_they_read_and_wrote(tmp_path):
    store = tmp_path / "store.h5"
    result = invoke("ingest", "-v", REPO / "data/raw/S01", "-o", store)
    assert result.exit_code == 0, result.output
    assert "read 1 subject, 3 trials" in result.stderr and f"store {store}" in result.stderr
    result = invoke("criteria", "-v", "--energy", "1.25", "-o", tmp_path / "c.json")
    assert f"wrote {tmp_path / 'c.json'}" in result.stderr


# ------------------------------------------------------------------- the whole command list

def test_group_help_shows_every_description_whole():
    import re

    text = invoke("--help").output
    flat = re.sub(r"\s+", " ", text)
    for name in COMMANDS:
        command = cli.get_command(None, name)
        first = command.help.split("\n\n")[0]
        assert re.sub(r"\s+", " ", first).strip() in flat, name
    assert "..." not in text[text.index("Commands:"):]


# ------------------------------------------------------------------------ where reports go

def test_report_goes_into_the_run_folder_unless_named(tmp_path):
    root, spec = _project(tmp_path)
    spec = load_spec(spec)
    assert spec.report_output is None
    assert spec.report_path(root / "out/other") == (root / "out/other/tiny.pdf").resolve()
    named = spec.with_report(tmp_path / "r" / "x.pdf")
    assert named.report_path(root / "out/other") == (tmp_path / "r/x.pdf").resolve()
    with pytest.raises(ConfigError, match="--report must be a path ending in .pdf"):
        spec.with_report(tmp_path / "x.png")
    with pytest.raises(ConfigError, match="under data/raw"):
        spec.with_report(root / "data/raw/x.pdf")
    off = load_spec(_project(tmp_path / "b", body="[report]\nenabled = false\n")[1])
    assert off.report_path(root / "out") is None
    assert off.with_report(tmp_path / "y.pdf").report_path(root / "out") is not None
    file_says = load_spec(_project(tmp_path / "c", body="[report]\noutput = 'reports/a.pdf'\n")[1])
    assert file_says.report_path(tmp_path / "anywhere") == \
        (tmp_path / "c/proj/reports/a.pdf").resolve()


def test_status_and_dry_run_name_the_report_of_the_run_asked_about(tmp_path):
    root, spec = _project(tmp_path)
    result = invoke("status", spec, "--out-dir", root / "out/other")
    assert result.exit_code == 0, result.output
    assert result.stdout.strip().splitlines()[-1] == \
        f"report: {(root / 'out/other/tiny.pdf').resolve()}"
    result = invoke("status", spec, "--report", tmp_path / "c.pdf")
    assert result.stdout.strip().splitlines()[-1] == f"report: {(tmp_path / 'c.pdf').resolve()}"
    result = invoke("run", spec, "--out-dir", root / "out/b", "--report", tmp_path / "b.pdf",
                    "--dry-run", "--json")
    assert json.loads(result.stdout)["report"] == str((tmp_path / "b.pdf").resolve())
    assert not (root / "out").exists()


def test_default_report_path_of_a_run_folder(tmp_path):
    run = tmp_path / "out" / "other"
    run.mkdir(parents=True)
    assert default_report_path(run) == run / "other.pdf"  # stages run one by one
    (run / "pipeline.json").write_text(json.dumps({"name": "upper_arm_validation"}))
    assert default_report_path(run) == run / "upper_arm_validation.pdf"
    (run / "pipeline.json").write_text("{not json")
    assert default_report_path(run) == run / "other.pdf"


def test_bundled_pipelines_write_their_report_into_their_folder():
    for path in sorted((REPO / "pipelines").glob("*.toml")):
        spec = load_spec(path)
        assert spec.report_output is None and spec.deprecations == (), path.name
        assert spec.report_path(spec.default_out) == spec.default_out / f"{spec.name}.pdf"
    ci = (REPO / ".ci" / "run").read_text()
    assert "report.verify out/upper_arm_validation/upper_arm_validation.pdf" in ci


# ---------------------------------------------------------------------- one vocabulary

OLD_NEW = [  # old spelling, new spelling, how many old keys
    ("[criteria]\nvelocity_m_s = 0.2\nenergy_J = 1.5\n",
     "[criteria]\nvelocity = 0.2\nenergy = 1.5\n", 2),
    ("[criteria]\nl_index_Ns = [9, 11]\n", "[criteria]\nl_index = [9, 11]\n", 1),
    ("[sweep]\nl_index_Ns = [5, 10]\nv_c_m_s = { start = 0.1, stop = 0.3, num = 3 }\n",
     "[sweep]\nl_index = [5, 10]\nvelocity = { start = 0.1, stop = 0.3, num = 3 }\n", 2),
]


@pytest.mark.parametrize("old, new, n_old", OLD_NEW)
def test_pipeline_keys_unitless_with_old_spellings_as_aliases(tmp_path, old, new, n_old):
    old_spec = load_spec(_project(tmp_path / "old", body=old)[1])
    new_spec = load_spec(_project(tmp_path / "new", body=new)[1])
    # the internal form is the old one: criteria.json "inputs" and sweep columns do not change
    assert old_spec.criteria == new_spec.criteria
    assert old_spec.sweep_points() == new_spec.sweep_points()
    assert new_spec.deprecations == ()
    assert len(old_spec.deprecations) == n_old
    assert all("deprecated" in n and "; use " in n for n in old_spec.deprecations)


def test_internal_record_keeps_unit_suffixed_names(tmp_path):
    spec = load_spec(_project(tmp_path, body="[criteria]\nvelocity = 0.2\nenergy = 1.5\n"
                                             "[sweep]\nvelocity = [0.2]\nl_index = [8]\n")[1])
    assert spec.criteria == {"velocity_m_s": 0.2, "contact": "transient", "energy_J": 1.5}
    assert spec.sweep_points() == [{"l_index_Ns": 8.0, "v_c_m_s": 0.2}]


@pytest.mark.parametrize("body, needle", [
    ("[criteria]\nvelocity = 0.2\nvelocity_m_s = 0.2\n",
     "[criteria] gives both velocity and velocity_m_s: keep velocity"),
    ("[sweep]\nl_index_Ns = [1]\nl_index = [2]\n", "[sweep] gives both l_index_Ns and l_index"),
    ("[criteria]\nenergy_J = -1\n", "[criteria] energy_J must be a positive number"),
    ("[criteria]\nvelocity = 0\n", "[criteria] velocity must be a positive number"),
    ("[criteria]\nenergy = 1\nl_index_Ns = 3\n", "takes one of body_region, energy, l_index; "
                                                 "got ['energy', 'l_index_Ns']"),
    ("[criteria]\nvelocity_ms = 1\n", "unknown key 'velocity_ms' in [criteria]; expected one of"),
])
def test_pipeline_key_errors_name_the_spelling_used(tmp_path, body, needle):
    with pytest.raises(ConfigError) as info:
        load_spec(_project(tmp_path, body=body)[1])
    assert needle in str(info.value)


def test_old_pipeline_keys_warn_on_stderr_once_each(tmp_path):
    root, spec = _project(tmp_path, body="[criteria]\nl_index_Ns = 10.0\nvelocity_m_s = 0.25\n")
    result = invoke("status", spec)
    assert result.exit_code == 0, result.output
    warnings = [ln for ln in result.stderr.splitlines() if ln.startswith("warning: ")]
    assert warnings == [
        f"warning: {spec.resolve()}: [criteria] l_index_Ns is deprecated and will be removed in "
        "the next release; use l_index",
        f"warning: {spec.resolve()}: [criteria] velocity_m_s is deprecated and will be removed "
        "in the next release; use velocity"]
    assert "deprecated" not in result.stdout


def test_out_dir_for_folders_old_dash_o_warns(tmp_path):
    root, spec = _project(tmp_path)
    old = invoke("run", spec, "-o", root / "out/x", "--dry-run")
    new = invoke("run", spec, "--out-dir", root / "out/x", "--dry-run")
    assert old.exit_code == new.exit_code == 0
    assert old.stdout == new.stdout and "out/x/tiny.pdf" in new.stdout
    assert "warning: -o/--out for a folder is deprecated" in old.stderr
    assert "use --out-dir DIR" in old.stderr and new.stderr == ""
    both = invoke("run", spec, "-o", root / "a", "--out-dir", root / "b", "--dry-run")
    assert both.exit_code == 2 and "give --out-dir DIR only" in both.output
    assert "Traceback" not in both.output


def test_fit_out_dir_and_its_old_spelling(tmp_path):
    new = invoke("fit", REPO / "data/raw/S01", "--out-dir", tmp_path / "new", "--max-evals", "1")
    old = invoke("fit", REPO / "data/raw/S01", "--out", tmp_path / "old", "--max-evals", "1")
    assert new.exit_code == old.exit_code == 3  # the fit is capped: quick, and the same outcome
    assert "deprecated" in old.stderr and "deprecated" not in new.stderr


def test_synth_out_dir_and_the_old_positional(tmp_path):
    new = invoke("synth", "--out-dir", tmp_path / "new", "--subjects", "1", "--json")
    assert new.exit_code == 0, new.output and new.stderr == ""
    old = invoke("synth", tmp_path / "old", "--subjects", "1", "--json")
    assert old.exit_code == 0, old.output
    assert "warning: the positional OUT is deprecated" in old.stderr
    assert json.loads(old.stdout)["subjects"] == json.loads(new.stdout)["subjects"]
    readme = (tmp_path / "new" / "README.md").read_text()
    assert f"momsafe synth --out-dir {tmp_path / 'new'} --subjects 1 --seed 0" in readme
    none = invoke("synth", "--subjects", "1")
    assert none.exit_code == 2 and "give the folder to write: --out-dir DIR" in none.output


@pytest.mark.parametrize("old, new", [("--transient", "transient"),
                                      ("--quasi-static", "quasi-static")])
def test_contact_option_and_the_old_flags(old, new):
    a = invoke("criteria", "--body-region", "chest", old, "--json")
    b = invoke("criteria", "--body-region", "chest", "--contact", new, "--json")
    assert a.exit_code == b.exit_code == 0, a.output
    assert json.loads(a.stdout) == json.loads(b.stdout)
    assert json.loads(b.stdout)["inputs"]["contact"] == new
    assert "use --contact transient|quasi-static" in a.stderr and b.stderr == ""
    both = invoke("criteria", "--body-region", "chest", old, "--contact", new)
    assert both.exit_code == 2 and "give --contact" in both.output


def test_docs_name_the_vocabulary_and_its_old_spellings():
    text = (REPO / "docs" / "cli.md").read_text(encoding="utf-8")
    section = text[text.index("## Names: one vocabulary"):text.index("## Shell completion")]
    for name in ("--velocity", "--l-index", "--energy", "--body-region", "--contact",
                 "--out-dir DIR", "-o/--out FILE", "velocity_m_s", "energy_J", "l_index_Ns",
                 "v_c_m_s", "synth OUT", "--transient"):
        assert name in section, name


# -------------------------------------------------------------------------- completion

def _complete(words, cword):
    env = dict(os.environ, _MOMSAFE_COMPLETE="bash_complete", COMP_WORDS=words,
               COMP_CWORD=str(cword), PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, "-m", "momsafe_cli"], env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout.splitlines()


def test_shell_completion_works_and_is_documented():
    assert "plain,run" in _complete("momsafe ru", 1)
    options = _complete("momsafe run --", 2)
    assert "plain,--out-dir" in options and "plain,--strict" in options
    assert "plain,--out" not in options  # old spellings are not offered
    assert _complete("momsafe criteria --contact ", 3) == ["plain,transient", "plain,quasi-static"]
    docs = (REPO / "docs" / "cli.md").read_text(encoding="utf-8")
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    for shell in ("bash", "zsh", "fish"):
        assert f"_MOMSAFE_COMPLETE={shell}_source momsafe" in docs
        assert f"_MOMSAFE_COMPLETE={shell}_source momsafe" in readme


# ------------------------------------------------------------------------- small messages

def test_simulate_says_when_adjustment_engaged_only_when_there_is_one():
    none = invoke("simulate", "--strategy", "none", "--duration", "12")
    assert none.exit_code == 0, none.output
    assert "engaged" not in none.stdout and "n/a s" not in none.stdout
    adjust = invoke("simulate", "--duration", "12")
    assert "adjustment engaged at " in adjust.stdout
    from momsafe_cli.cli.simulate import _engaged

    assert _engaged({"strategy": "adjust", "adjust_engaged_s": None}) == \
        ", adjustment never engaged"


def test_status_table_does_not_repeat_up_to_date(tiny):
    root, spec, _ = tiny
    result = invoke("status", spec)
    assert result.exit_code == 0, result.output
    rows = result.stdout.splitlines()[1:-2]
    assert rows and all(r.split()[1:] == ["up", "to", "date"] for r in rows)
    other = invoke("status", spec, "--out-dir", root / "out/fresh").stdout.splitlines()[1:-2]
    assert all(r.endswith("would run   no previous run") for r in other)


def test_run_finds_the_default_pipeline_from_a_subfolder(tmp_path, monkeypatch):
    root, _ = _project(tmp_path, name="upper_arm_validation")
    (root / "data" / "deep").mkdir()
    for folder in (root, root / "pipelines", root / "data" / "deep"):
        monkeypatch.chdir(folder)
        assert find_default_pipeline() == root / "pipelines" / "upper_arm_validation.toml"
        result = invoke("status")
        assert result.exit_code == 0, result.output
        assert f"report: {root.resolve()}/out/upper_arm_validation/" in result.stdout
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    result = invoke("run")
    assert result.exit_code == 2 and result.output.count("\n") == 1
    assert result.output == (
        f"Error: no pipeline file given and no pipelines/upper_arm_validation.toml in "
        f"{elsewhere.resolve()} or any folder above it: name one, e.g. momsafe run "
        "path/to/study.toml\n")


# -------------------------------------------------------------------------- the verify extra

def test_pinocchio_is_in_the_verify_extra_only():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    assert not any(d.startswith("pin") for d in extras["test"])
    assert any(d.startswith("pin") for d in extras["verify"])
    assert "pip install --quiet '.[test,verify]'" in (REPO / ".ci" / "run").read_text()
    assert "pip install '.[test]' && python -m pytest" in (REPO / "README.md").read_text()


def test_report_progress_counts_pages():
    """The report is one item of many pages: its bar counts the pages as they are drawn."""
    from momsafe_cli.report.progress import PageProgress

    seen = []

    class Bar:
        def update(self, n):
            seen.append(n)

    opened = []

    def factory(name, total):
        import contextlib

        opened.append((name, total))
        return contextlib.nullcontext(Bar())

    p = PageProgress(factory)
    for done in range(1, 5):
        p(done, 4)
    assert opened == [("pages", 4)] and seen == [1, 1, 1, 1]


# ------------------------------------------------------------ one vocabulary of strategies

def test_simulate_takes_the_strategy_cases_of_map_and_the_pipeline_file():
    from momsafe_cli.cli.options import STRATEGY_CASES
    from momsafe_cli.sim.config import CASES

    assert STRATEGY_CASES == tuple(CASES)
    case = json.loads(invoke("simulate", "--strategy", "no-compensator", "--duration", "12",
                             "--json").stdout)
    flag = json.loads(invoke("simulate", "--strategy", "none", "--no-compensator",
                             "--duration", "12", "--json").stdout)
    assert case == flag and case["strategy"] == "none" and case["compensator"] is False
    bad = invoke("map", "--strategy", "nocomp", "--vary", "velocity=0.1,0.2")
    assert bad.exit_code == 2 and bad.output.count("\n") == 1
    assert "unknown strategy 'nocomp'; valid: adjust, none, no-compensator" in bad.output


@pytest.mark.parametrize("command", ["simulate", "map", "criteria"])
def test_l_index_is_one_type_in_every_command(command):
    from momsafe_cli.cli.options import LIndex

    param = next(p for p in cli.get_command(None, command).params if p.name == "l_index")
    assert isinstance(param.type, LIndex)
    extra = {"map": ["--vary", "velocity=0.1,0.2"], "simulate": [], "criteria": []}[command]
    for bad in ("0", "-1", "a,b", "1,2,3", "inf"):
        result = invoke(command, "--l-index", bad, *extra)
        assert result.exit_code == 2 and "Traceback" not in result.output, (bad, result.output)
        assert result.output.count("\n") == 1
        assert "--l-index must be one number or LX,LY, each a finite L_index > 0" in result.output


def test_criteria_takes_the_l_index_its_own_error_names():
    result = invoke("criteria", "--l-index", "12", "--json")
    assert result.exit_code == 0, result.output
    rec = json.loads(result.stdout)
    assert rec["L_index_Ns"] == [12.0, 12.0] and rec["source"] == "L_index given directly"
    both = invoke("criteria", "--l-index", "12", "--energy", "1")
    assert both.exit_code == 2
    assert "give exactly one of an L_index [N*s], an energy [J] or a body region" in both.output
    assert invoke("criteria", "--l-index", "9,11").stdout.startswith("L_index = 9, 11 N*s")
    pair = invoke("map", "--vary", "velocity=0.1,0.2", "--l-index", "9,11")
    assert pair.exit_code == 2 and "a map takes one L_index for both axes" in pair.output


def test_status_reasons_name_the_pipeline_file_keys(tiny):
    root, spec, _ = tiny
    other = spec.with_name("tiny_faster.toml")  # the same run (name), another velocity
    other.write_text(spec.read_text().replace("l_index = 10.0\n",
                                              "l_index = 10.0\nvelocity = 0.3\n"))
    result = invoke("status", other)
    assert result.exit_code == 0, result.output
    row = next(r for r in result.stdout.splitlines() if r.startswith("criteria/L_index"))
    assert row.endswith("option [criteria] velocity changed (0.25 -> 0.3)"), row
    assert "velocity_m_s" not in result.stdout and "_Ns" not in result.stdout


def test_a_reason_names_an_option_by_its_key_and_hides_hashes(tmp_path):
    from momsafe_cli.pipeline.cache import Cache

    cache = Cache(tmp_path)
    out = tmp_path / "x.json"
    out.write_text("{}")
    cache.record("sweep", "S01__0000", {}, {"points": "a" * 64, "dt_s": None}, [out])
    decision = cache.decide("sweep", "S01__0000", {}, {"points": "b" * 64, "dt_s": None},
                            [out], names={"points": "[sweep] points of the chunk"})
    assert decision.reason == "option [sweep] points of the chunk changed"


# --------------------------------------------------------------------- -q and no arguments

def test_quiet_leaves_errors_the_verdict_and_json_only(tiny, tmp_path):
    from momsafe_cli.cli.options import QUIET_HELP

    root, spec, _ = tiny
    quiet = invoke("run", spec, "-q")
    summary = json.loads(report_summary_paths(root / "out/tiny/tiny.pdf")[0].read_text())
    assert quiet.exit_code == 0 and quiet.stderr == ""
    assert quiet.stdout == f"verdict: {verdict_line(summary)}\n"
    assert invoke("status", spec, "-q").output == ""
    assert invoke("criteria", "-q", "--energy", "1").output == ""
    assert json.loads(invoke("-q", "criteria", "--energy", "1", "--json").stdout)["E_index_J"] == 1
    assert invoke("simulate", "-q", "--duration", "12").output == ""
    old = invoke("criteria", "-q", "--body-region", "chest", "--transient")
    assert old.exit_code == 0 and old.output == ""      # a warning is not an error
    bad = invoke("criteria", "-q", "--energy", "-1")
    assert bad.exit_code == 2 and "energy must be a finite number > 0" in bad.output
    assert QUIET_HELP in " ".join(invoke("run", "--help").output.split())
    docs = " ".join((REPO / "docs" / "cli.md").read_text(encoding="utf-8").split())
    assert "errors only, and the verdict line of `run` and `report`" in docs


def test_momsafe_alone_prints_the_help_and_exits_0():
    result = invoke()
    assert result.exit_code == 0
    assert result.output == invoke("--help").output and "Commands:" in result.output


# ------------------------------------------------------------------------------ plurals

def test_counts_are_singular_for_one():
    from momsafe_cli.wording import counted

    assert [counted(n, "strategy") for n in (0, 1, 2)] == ["0 strategies", "1 strategy",
                                                          "2 strategies"]
    assert counted(1, "cell") == "1 cell" and counted(1200, "cell") == "1,200 cells"
    assert counted(2, "pass") == "2 passes" and counted(3, "day") == "3 days"


def test_no_count_message_says_item_s():
    """Every count goes through wording.counted: no "subject(s)" left in a message."""
    import re

    pattern = re.compile(r"(?:\}|%d|\d) [a-z.]+\(s\)")  # "{n} item(s)", "%d subject(s)"
    hits = [f"{p.relative_to(REPO)}:{i}" for p in sorted((REPO / "momsafe_cli").rglob("*.py"))
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
            if pattern.search(line)]
    assert hits == []


def test_one_strategy_one_cell(tmp_path):
    result = invoke("map", "--vary", "velocity=0.25", "--l-index", "10",
                    "--out-dir", tmp_path / "m")
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("map: 1 cell x 1 strategy in ")


# ----------------------------------------------------------------------------- completion

def test_completion_offers_regions_scenarios_strategies_and_axes():
    from momsafe_cli.criteria import ISO_TS_15066_BODY_MODEL
    from momsafe_cli.maps.axes import AXES
    from momsafe_cli.sim.scenario import ARM_SCENARIOS, SCENARIOS

    regions = _complete("momsafe simulate --body-region ", 3)
    assert regions == [f"plain,{r}" for r in ISO_TS_15066_BODY_MODEL]
    assert _complete("momsafe criteria --body-region up", 3) == ["plain,upper_arm_elbow"]
    assert _complete("momsafe map --body-region lower_", 3) == ["plain,lower_arm_wrist",
                                                                "plain,lower_leg"]
    scenarios = _complete("momsafe simulate --scenario ", 3)
    assert [s.split(",")[1] for s in scenarios] == [*SCENARIOS, *ARM_SCENARIOS]
    assert _complete("momsafe map --scenario link", 3) == ["plain,link-clamp"]
    from momsafe_cli.sim.scenario import ARM_SCENARIOS

    spatial = [s.split(",")[1] for s in _complete("momsafe simulate --scenario ", 3)]
    assert set(ARM_SCENARIOS) <= set(spatial)                # simulate runs them on their arm
    planar = [s.split(",")[1] for s in _complete("momsafe map --scenario ", 3)]
    assert planar == list(SCENARIOS)                         # a map runs no URDF arm
    for command in ("simulate", "map"):
        assert _complete(f"momsafe {command} --strategy no", 3) == ["plain,none",
                                                                    "plain,no-compensator"]
    assert _complete("momsafe map --vary ", 3) == [f"plain,{a}=" for a in AXES]
    assert _complete("momsafe map --vary body_region=ch", 3) == ["plain,body_region=chest"]
    from momsafe_cli.robot.registry import ROBOTS

    assert [r.split(",")[1] for r in _complete("momsafe robots ", 2)] == list(ROBOTS)
    assert sorted(_complete("momsafe robots pa", 2)) == ["plain,panda", "plain,paper-2r"]


# ------------------------------------------------------------ the first run is not silent

def test_a_cold_compiled_core_is_announced_once_with_its_time(tmp_path):
    """A fresh cache (an empty NUMBA_CACHE_DIR): one line on stderr before compiling, with
    the expected time; none with -q, none once the core is cached (this process's)."""
    from momsafe_cli.sim import closed_loop

    code = ("from momsafe_cli.sim.closed_loop import announce_compile as a; a(); a(); "
            "import logging; logging.getLogger('momsafe_cli').setLevel(logging.ERROR)")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), PYTHONPATH=str(REPO))
    cold = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=120)
    assert cold.returncode == 0 and cold.stderr == closed_loop.COMPILE_NOTICE + "\n"
    assert "about 30 s" in cold.stderr
    quiet = subprocess.run([sys.executable, "-c", "import logging; logging.getLogger("
                            "'momsafe_cli').setLevel(logging.ERROR); " + code], env=env,
                           capture_output=True, text=True, timeout=120)
    assert quiet.stderr == ""
    chain = subprocess.run([sys.executable, "-c", code.replace("a(); a();", "a(chain=True); "
                            "a(chain=True); a();")], env=env, capture_output=True, text=True,
                           timeout=120)
    assert chain.stderr == (closed_loop.CHAIN_COMPILE_NOTICE + "\n"
                            + closed_loop.COMPILE_NOTICE + "\n")


def test_a_compiled_core_is_not_announced(capsys, monkeypatch):
    from momsafe_cli.sim import closed_loop, simulate

    simulate()                             # compiled or loaded in this process now
    monkeypatch.setattr(closed_loop, "_compile_checked", __import__("threading").Event())
    closed_loop.announce_compile()
    assert capsys.readouterr().err == ""


def test_run_off_a_terminal_says_each_stage_as_it_finishes(tiny):
    root, spec, result = tiny  # its stderr is not a terminal
    assert result.exit_code == 0, result.output
    lines = [ln for ln in result.stderr.splitlines() if " finished in " in ln]
    assert [ln.split(":")[0] for ln in lines] == ["ingest", "fit", "criteria", "simulate",
                                                  "report"], result.stderr
    assert lines[3].startswith("simulate: 1 item finished in ")
