"""Every command: an example in its help, a section in docs/cli.md, a light import, and the
clean error edge (one line, the error's exit code, no traceback)."""

import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from momsafe_cli.cli import COMMANDS, cli

DOCS = Path(__file__).resolve().parents[1] / "docs" / "cli.md"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_help_has_an_example(name):
    result = CliRunner().invoke(cli, [name, "--help"])
    assert result.exit_code == 0, result.output
    assert "Example" in result.output
    assert f"momsafe {name}" in result.output


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_command_is_documented(name):
    assert f"\n## {name} " in DOCS.read_text(encoding="utf-8")


def test_help_imports_no_heavy_module():
    """`momsafe --help` and every command's help render without numpy, numba, h5py or
    matplotlib (their import costs seconds; the CLI imports them lazily)."""
    code = ("import sys\n"
            "from click.testing import CliRunner\n"
            "from momsafe_cli.cli import COMMANDS, cli\n"
            "for args in [['--help']] + [[c, '--help'] for c in COMMANDS]:\n"
            "    assert CliRunner().invoke(cli, args).exit_code == 0\n"
            "print(sorted(m for m in ('numpy', 'numba', 'h5py', 'matplotlib', 'pandas', 'scipy')"
            " if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_library_errors_become_one_clean_line():
    result = CliRunner().invoke(cli, ["criteria", "--body-region", "elbow"])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1 and result.output.startswith("Error: ")
    assert "upper_arm_elbow" in result.output  # the valid names are listed
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_report_output_must_be_a_pdf(tmp_path):
    result = CliRunner().invoke(cli, ["report", str(tmp_path), "-o", str(tmp_path / "r.png")])
    assert result.exit_code == 2 and "ending in .pdf" in result.output


def test_synth_refuses_a_subject_folder(tmp_path):
    subject = tmp_path / "S01"
    subject.mkdir()
    (subject / "subject.toml").write_text('subject_id = "S01"\nsynthetic = true\n')
    result = CliRunner().invoke(cli, ["synth", str(subject), "--subjects", "1"])
    assert result.exit_code == 2 and "is a subject folder" in result.output
    assert sorted(p.name for p in subject.iterdir()) == ["subject.toml"]
