"""Faults of size and place: values far outside any sensible range (workers, map cells, delays,
magnitudes), paths that lead out of the run folder, and huge values quoted in errors.  Each is
refused at once in one short line with exit code 2, before anything is allocated or written.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner
from study_helpers import small_project

from momsafe_cli.cli import cli
from momsafe_cli.errors import MESSAGE_LIMIT, QUOTE_LIMIT, ConfigError, quote, shorten

REPO = Path(__file__).resolve().parents[1]
HUGE = "x" * 1_000_000


def _refused(args, exit_code=2) -> str:
    """The one error line of a command that must be refused."""
    result = CliRunner().invoke(cli, [str(a) for a in args])
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        repr(result.exception)
    assert result.exit_code == exit_code, result.output[:2000]
    assert "Traceback" not in result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.startswith("Error")]
    assert len(lines) == 1, result.stderr[:2000]
    return lines[0]


# ----------------------------------------------------------------------------- huge values

def test_quote_keeps_short_values_and_cuts_long_ones():
    assert quote("chest") == "'chest'"
    assert quote(1.5) == "1.5"
    for n in (QUOTE_LIMIT + 1, 10_000, 1_000_000):
        q = quote("y" * n)
        assert len(q) < QUOTE_LIMIT + 40 and q.endswith(f"({n} characters)"), q
    assert len(quote(list(range(100_000)))) < QUOTE_LIMIT + 40
    for n in (MESSAGE_LIMIT, MESSAGE_LIMIT + 1, 10**6):
        text = "a" * n
        assert len(shorten(text)) <= MESSAGE_LIMIT + 50
        assert shorten(text) == text or "characters left out" in shorten(text)
    # the start and the end of a long message are kept
    long = "start " + "z" * 10_000 + " end"
    assert shorten(long).startswith("start ") and shorten(long).endswith(" end")
    assert len(str(ConfigError("m " + HUGE, path="f.toml"))) <= MESSAGE_LIMIT + 60


def _raw_with_region(tmp_path, region: str) -> Path:
    raw = tmp_path / "raw"
    shutil.copytree(REPO / "data/raw/S01", raw / "S01")
    toml = raw / "S01/subject.toml"
    text = toml.read_text(encoding="utf-8")
    start = text.index("body_region")
    end = text.index("\n", start)
    toml.write_text(text[:start] + f'body_region = "{region}"' + text[end:], encoding="utf-8")
    return raw


def _pipeline_with(tmp_path, **tables) -> Path:
    _, spec = small_project(tmp_path, subjects=("S01",))
    text = spec.read_text(encoding="utf-8")
    for old, new in tables.items():
        assert old in text
        text = text.replace(old, new)
    spec.write_text(text, encoding="utf-8")
    return spec


@pytest.mark.parametrize("size", [100, 10_000, 1_000_000])
@pytest.mark.parametrize("where", ["subject.toml", "pipeline criteria", "pipeline name",
                                   "criteria option", "map axis", "simulate l-index",
                                   "click choice", "map scenario"])
def test_a_huge_value_comes_back_in_a_short_line(tmp_path, where, size):
    value = "q" * size
    if where == "subject.toml":
        raw = _raw_with_region(tmp_path, value)
        args = ["ingest", raw, "--check"]
    elif where == "pipeline criteria":
        spec = _pipeline_with(tmp_path, **{"l_index = 10.0": f'body_region = "{value}"'})
        args = ["status", spec]
    elif where == "pipeline name":
        spec = _pipeline_with(tmp_path, **{'name = "small"': f'name = "{value}/x"'})
        args = ["status", spec]
    elif where == "criteria option":
        args = ["criteria", "--body-region", value]
    elif where == "map axis":
        args = ["map", "--vary", f"body_region={value}", "--out-dir", tmp_path / "m"]
    elif where == "simulate l-index":
        args = ["simulate", "--l-index", value]
    elif where == "click choice":
        args = ["fit", tmp_path, "--model", value]
    else:
        args = ["map", "--scenario", value, "--vary", "velocity=0.1,0.2",
                "--out-dir", tmp_path / "m"]
    line = _refused(args)
    assert len(line) < MESSAGE_LIMIT + 200, (where, len(line))
    assert "q" * 20 in line or size < 20          # the value is still recognisable


# ----------------------------------------------------------------------------- paths

@pytest.mark.parametrize("output", ["../../../../tmp/evil.pdf", "../evil.pdf", "/tmp/evil.pdf",
                                    "reports/../../evil.pdf", "link/evil.pdf"])
def test_a_pipeline_file_cannot_send_the_report_outside_the_project(tmp_path, output):
    root, spec = small_project(tmp_path, subjects=("S01",), report=True, report_output=output)
    (root / "link").symlink_to(tmp_path)             # a folder of the project that leads out
    before = sorted(p for p in tmp_path.rglob("*.pdf"))
    line = _refused(["run", spec, "--out-dir", root / "out", "--dry-run"])
    assert "[report] output" in line and "leads outside the project" in line, line
    assert "--report FILE" in line
    line = _refused(["run", spec])
    assert sorted(p for p in tmp_path.rglob("*.pdf")) == before
    assert not (root / "out").exists()


@pytest.mark.parametrize("output", ["reports/a.pdf", "out/elsewhere/b.pdf", "./c.pdf",
                                    "reports/../d.pdf"])
def test_a_report_inside_the_project_is_accepted(tmp_path, output):
    from momsafe_cli.pipeline.spec import load_spec

    root, spec = small_project(tmp_path, subjects=("S01",), report=True, report_output=output)
    assert load_spec(spec).report_path(root / "out") == (root / output).resolve()


def test_the_command_line_may_send_the_report_anywhere(tmp_path):
    from momsafe_cli.pipeline.spec import load_spec

    root, spec = small_project(tmp_path, subjects=("S01",), report=True)
    elsewhere = tmp_path.parent / "elsewhere.pdf"
    assert load_spec(spec).with_report(elsewhere).report_path(root / "out") == elsewhere


@pytest.mark.parametrize("name", ["..", ".", ".hidden", "a/b", "a\\\\b", "", "   ", "tab\\tname",
                                  "../../x"])
def test_bad_pipeline_names_are_refused_where_the_file_is_read(tmp_path, name):
    _, spec = small_project(tmp_path, subjects=("S01",), name=name)
    line = _refused(["status", spec])
    assert "[pipeline] name must be a file name" in line and "small.toml" in line, line


@pytest.mark.parametrize("name", ["study", "upper arm v2", "S01-2026.12", "étude"])
def test_plain_pipeline_names_are_accepted(tmp_path, name):
    from momsafe_cli.pipeline.spec import load_spec

    _, spec = small_project(tmp_path, subjects=("S01",), name=name)
    assert load_spec(spec).name == name


@pytest.mark.parametrize("folders", [0, 1, 40])
def test_a_tree_without_one_subject_folder_is_not_a_raw_tree(tmp_path, folders):
    raw = tmp_path / "etc"
    raw.mkdir()
    for i in range(folders):
        (raw / f"d{i}").mkdir()
        (raw / f"d{i}" / "conf.csv").write_text("a,b\n1,2\n")
    _, spec = small_project(tmp_path, subjects=("S01",), extra="")
    spec.write_text(spec.read_text().replace('raw = "data/raw"', f'raw = "{raw}"'))
    for args in (["ingest", raw, "--check"], ["fit", raw, "--out-dir", tmp_path / "fits"],
                 ["status", spec], ["run", spec, "--out-dir", tmp_path / "out"]):
        line = _refused(args)
        assert f"{raw}: no subject folders (each needs a subject.toml" in line, (args, line)
        if folders:
            assert f"none of its {folders} folders has one" in line
    assert not (tmp_path / "fits").exists()


def test_one_subject_folder_among_others_makes_a_raw_tree(tmp_path):
    raw = tmp_path / "raw"
    shutil.copytree(REPO / "data/raw/S01", raw / "S01")
    (raw / "notes").mkdir()
    result = CliRunner().invoke(cli, ["ingest", str(raw), "--check"])
    assert result.exit_code == 2                      # notes/ rejected, S01 checked
    assert "notes: no subject.toml in subject folder" in result.stderr, result.stderr
    assert "1 subject valid, 1 invalid" in result.output
