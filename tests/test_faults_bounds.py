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
from momsafe_cli.ranges import MIN_ENCODER_STEP, RANGES, check_range, range_text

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
    assert "1 subject valid, 1 subject invalid" in result.output


# ----------------------------------------------------------------------------- resources

#: Option -> its command-line spelling of ``momsafe simulate``.
SIMULATE_OPTION = {"velocity": "--velocity", "tissue_scale": "--tissue-scale",
                   "l_index": "--l-index", "encoder_resolution": "--encoder-resolution",
                   "encoder_noise": "--encoder-noise", "torque_noise": "--torque-noise",
                   "model_error": "--model-error"}


def _outside(name: str) -> list[float]:
    low, high, _, _ = RANGES[name]
    out = [high * 1.001, high * 10, high * 1e6, 1e300, -1e300, float("inf"), float("nan")]
    if low > 0:
        out += [low / 1.001, low / 1e6, 0.0, -low]
    elif low == 0:
        out += [-1e-12, -1.0]
    else:
        out += [low - 1e-6, low * 10]
    if name == "encoder_resolution":
        out += [MIN_ENCODER_STEP / 2, 1e-300, 5e-324]
    return out


def _inside(name: str) -> list[float]:
    low, high, _, _ = RANGES[name]
    values = [low, high, (low + high) / 2]
    if low > 0:
        values += [low * (high / low) ** f for f in (0.1, 0.5, 0.9)]
    if name == "encoder_resolution":
        values += [MIN_ENCODER_STEP, 1e-6]
    return values


@pytest.mark.parametrize("name", sorted(RANGES))
def test_the_ranges_take_their_insides_and_refuse_their_outsides(name):
    for v in _inside(name):
        assert check_range(name, v) == v
    for v in _outside(name):
        with pytest.raises(ValueError, match=f"{name} must be"):
            check_range(name, v)


def test_a_run_is_configured_only_within_the_ranges():
    from momsafe_cli.errors import ParameterError
    from momsafe_cli.sim.config import NonIdeal, SimConfig
    from momsafe_cli.sim.scenario import paper_clamp

    def build(name, v):
        if name == "velocity":   # a slow approach takes longer than the default 20 s
            return SimConfig(scenario=paper_clamp(approach_speed=v, duration=200.0))
        if name == "tissue_scale":
            return SimConfig(tissue_scale=v)
        if name == "l_index":
            return SimConfig(l_index=(v, 10.0))
        return SimConfig(nonideal=NonIdeal(**{name: v}))

    for name in RANGES:
        for v in _inside(name):
            build(name, v)
        for v in _outside(name):
            with pytest.raises(ParameterError, match=f"{name} must be"):
                build(name, v)


@pytest.mark.parametrize("name", sorted(SIMULATE_OPTION))
def test_simulate_refuses_absurd_magnitudes_in_one_line(tmp_path, name):
    out = tmp_path / "run.h5"
    for v in _outside(name)[:4]:
        line = _refused(["simulate", SIMULATE_OPTION[name], repr(v), "-o", out])
        assert f"{name} must be" in line and range_text(name) in line, line
    assert not out.exists()


@pytest.mark.parametrize("args, needle", [
    (["--delay", "1000000000"], "delay = 1,000,000,000 steps is more than the run's 200,000 "
                                "control steps"),
    (["--delay", "200001"], "more than the run's 200,000 control steps"),
    (["--duration", "11", "--delay", "110001"], "more than the run's 110,000 control steps"),
    (["--record-dt", "1e9"], "record_dt = 1e+09 s is longer than the run (20 s)"),
    (["--record-dt", "20.5"], "is longer than the run (20 s)"),
    (["--duration", "12", "--record-dt", "13"], "is longer than the run (12 s)"),
])
def test_delays_and_record_spacing_are_bounded_by_the_run(tmp_path, args, needle):
    import time

    started = time.perf_counter()
    line = _refused(["simulate", *args, "-o", tmp_path / "run.h5"])
    assert needle in line, line
    assert time.perf_counter() - started < 10          # refused, not run (33 s and 15.8 GB)


def test_a_delay_within_the_run_is_taken():
    from momsafe_cli.sim.config import NonIdeal, SimConfig

    for delay in (0, 1, 1000, 200_000):
        assert SimConfig(nonideal=NonIdeal(delay=delay)).nonideal.delay == delay


@pytest.mark.parametrize("num", ["100000000", "10000000", "5000000000000"])
def test_a_map_too_large_for_memory_is_refused_at_once(tmp_path, num):
    import time

    from momsafe_cli.maps.axes import max_cells

    started = time.perf_counter()
    line = _refused(["map", "--vary", f"velocity=0.1:0.4:{num}", "--out-dir", tmp_path / "m"])
    assert time.perf_counter() - started < 5
    assert f"{int(num):,} cells x strategies is more than a map holds on this machine " \
           f"({max_cells():,}" in line and "Dask cluster" in line, line
    assert not (tmp_path / "m").exists()


def test_a_map_whose_axes_multiply_beyond_memory_is_refused(tmp_path):
    from momsafe_cli.maps.axes import max_cells

    side = int(max_cells() ** 0.5) + 1
    line = _refused(["map", "--vary", f"velocity=0.1:0.4:{side}",
                     "--vary", f"tissue_scale=0.5:4:{side}", "--strategy", "adjust",
                     "--strategy", "bounded", "--out-dir", tmp_path / "m"])
    assert f"{side:,} velocity x {side:,} tissue_scale x 2 strategies: " \
           f"{2 * side * side:,} cells x strategies" in line, line


@pytest.mark.parametrize("axis", ["velocity=0.1,9", "velocity=0.1:50:3", "tissue_scale=1,1e300",
                                  "l_index=5,1e308", "encoder_noise=0,1", "model_error=-0.95,0",
                                  "tissue_scale=1e-9:1:3:log"])
def test_map_axes_take_the_same_ranges(tmp_path, axis):
    line = _refused(["map", "--vary", axis, "--out-dir", tmp_path / "m"])
    assert f"--vary {axis}: " in line and " must be " in line, line


@pytest.mark.parametrize("table, needle", [
    ("[criteria]\nl_index = 1e308\n", "l_index must be 0.001 to 1000 N*s"),
    ("[criteria]\nbody_region = \"chest\"\nvelocity = 1e9\n", "velocity must be 0.001 to 5"),
    ("[simulate]\ncases = [\"adjust\"]\ntissue_scale = 1e300\n", "[simulate] tissue_scale must"),
    ("[sweep]\nvelocity = [0.2, 1e9]\n", "[sweep] velocity must be 0.001 to 5 m/s"),
    ("[sweep]\ntissue_scale = { start = 1, stop = 1e300, num = 3 }\n",
     "[sweep] tissue_scale must be"),
    ("[sweep]\nl_index = { start = 1, stop = 2, num = 100000000 }\n",
     "num = 100,000,000 is more than 1,000,000 values"),
    ("[map]\nvary = { velocity = [0.1, 9.0] }\n", "[map.vary] velocity: velocity must be"),
    ("[map]\nvary = { velocity = { start = 0.1, stop = 0.4, num = 100000000 } }\n",
     "num = 100,000,000 is more than"),
    ("[map]\nvary = { k2 = [10.0, 20.0] }\nvelocity = 1e9\n", "velocity must be 0.001 to 5"),
])
def test_pipeline_files_take_the_same_ranges(tmp_path, table, needle):
    root, spec = small_project(tmp_path, subjects=("S01",))
    text = spec.read_text(encoding="utf-8")
    for head in ("[criteria]\nl_index = 10.0\n", "[simulate]\ncases = [\"adjust\", \"none\"]\n"):
        if table.split("\n")[0] == head.split("\n")[0]:
            text = text.replace(head, "")
    spec.write_text(text + "\n" + table, encoding="utf-8")
    import time

    started = time.perf_counter()
    line = _refused(["status", spec])
    assert needle in line and "small.toml" in line, line
    assert time.perf_counter() - started < 5


@pytest.mark.parametrize("command", ["map", "run"])
def test_workers_are_capped_at_a_multiple_of_the_cpus(tmp_path, command):
    from momsafe_cli.pipeline.executor import MAX_WORKERS_PER_CPU, cpu_count

    cap = MAX_WORKERS_PER_CPU * cpu_count()
    _, spec = small_project(tmp_path, subjects=("S01",))
    head = (["map", "--vary", "velocity=0.1:0.4:3", "--out-dir", tmp_path / "m"]
            if command == "map" else ["run", spec, "--out-dir", tmp_path / "o"])
    for workers in (cap + 1, 10 * cap, 100_000):
        line = _refused([*head, "--workers", workers])
        assert f"--workers {workers:,} is more than {MAX_WORKERS_PER_CPU} x the " \
               f"{cpu_count()} CPUs of this machine ({cap})" in line, line
    assert not (tmp_path / "m").exists() and not (tmp_path / "o").exists()


def test_workers_above_the_cpu_count_are_warned_about(caplog):
    from momsafe_cli.pipeline.executor import Executor, cpu_count

    with caplog.at_level("WARNING", logger="momsafe_cli"):
        Executor("local", cpu_count())
        assert not caplog.records
        Executor("local", cpu_count() + 1)
    assert f"--workers {cpu_count() + 1} is more than the {cpu_count()} CPUs" in caplog.text
