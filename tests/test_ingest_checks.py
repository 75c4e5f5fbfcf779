"""Mistakes that used to pass silently (or crash later): each is now a clean, one-line error.

Unit and sign mistakes against what subject.toml declares, garbage numbers, gaps, bad
subject.toml values, file-level problems (BOM, dot-files, encodings, NUL, quotes), fits that
cannot be identified, and the rawdata/store layering.
"""

from __future__ import annotations

import ast
import json
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from tissue_helpers import REPO, make_tree, rewrite_csv

from momsafe_cli.cli import cli
from momsafe_cli.errors import ConfigError, IngestError
from momsafe_cli.rawdata import load_subjects
from momsafe_cli.store import write_store


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    return make_tree(tmp_path_factory.mktemp("raw") / "raw", n_subjects=1, seed=5)


@pytest.fixture
def subj(tree, tmp_path):
    dst = tmp_path / "data_in" / "S01"
    shutil.copytree(tree / "S01", dst)
    for name in ("T2.csv", "T3.csv"):
        (dst / name).unlink()
    return dst


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def one_line_error(result, *needles, code=2):
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output
    err = result.stderr.strip()
    assert err.count("\n") == 0, err
    for needle in needles:
        assert needle in err, err
    return err


def _map_columns(fn):
    """rewrite_csv function applying ``fn(t, x, f) -> (t, x, f)`` (as text) to every row."""
    def rewrite(lines):
        out = [lines[0]]
        for line in lines[1:]:
            t, x, f = (float(v) for v in line.split(","))
            out.append(",".join(fn(t, x, f)))
        return out
    return rewrite


def _edit_toml(folder, old, new):
    toml = folder / "subject.toml"
    text = toml.read_text()
    assert old in text, old
    toml.write_text(text.replace(old, new))


# ------------------------------------------------------------------ unit and sign mistakes

def test_time_in_ms_declared_as_s_is_caught_by_the_rate(subj):
    """Was: ingest passed and the fit returned c2 = 331 N*s/mm (truth ~0.5)."""
    rewrite_csv(subj / "T1.csv", _map_columns(lambda t, x, f: (f"{t * 1e3:.3f}", f"{x:.4f}",
                                                               f"{f:.4f}")))
    one_line_error(run("ingest", subj, "--check"), "T1.csv: sampling rate 1 Hz in the file but "
                   "[sensor] rate_hz = 1000", 'the time column looks like ms, read as s (set '
                   '[columns] time_unit = "ms")')


def test_time_in_ms_without_a_rate_is_caught_by_the_velocity(subj):
    rewrite_csv(subj / "T1.csv", _map_columns(lambda t, x, f: (f"{t * 1e3:.3f}", f"{x:.4f}",
                                                               f"{f:.4f}")))
    _edit_toml(subj, "rate_hz = 1000.0\n", "")
    one_line_error(run("ingest", subj, "--check"), "ramp velocity 0.25 mm/s in the file but "
                   "velocity_mm_s = 250", "the time column looks like ms, read as s")


def test_position_in_metres_is_caught_by_the_depth(subj):
    """Was: the fit crashed with OverflowError: math range error."""
    rewrite_csv(subj / "T1.csv", _map_columns(lambda t, x, f: (f"{t:.6f}", f"{x * 1e-3:.7f}",
                                                               f"{f:.4f}")))
    one_line_error(run("ingest", subj, "--check"), "peak compression 0.032 mm well short of the "
                   "declared max_compression_mm = 32", "the position column looks like m, read as "
                   'mm (set [columns] position_unit = "m")')


def test_declared_velocity_wrong_names_both_values(subj):
    _edit_toml(subj, "velocity_mm_s = 250.0", "velocity_mm_s = 100.0")
    one_line_error(run("ingest", subj, "--check"), "ramp velocity 250 mm/s in the file but "
                   "velocity_mm_s = 100")


def test_negated_force_suggests_force_sign(subj):
    """Was: the fit crashed with OverflowError: math range error."""
    rewrite_csv(subj / "T1.csv", _map_columns(lambda t, x, f: (f"{t:.6f}", f"{x:.4f}",
                                                               f"{-f:.4f}")))
    one_line_error(run("ingest", subj, "--check"), "compressive force is negative during "
                   "compression", "set [columns] force_sign = -1")
    _edit_toml(subj, "[truth]", "[columns]\nforce_sign = -1\n\n[truth]")
    (s,) = load_subjects(subj)
    assert s.trials[0].force.max() > 5.0


def test_all_zero_force_is_rejected(subj):
    """Was: a TypeError in fit's table mode, and --json exited 0 with every parameter at its
    bound."""
    rewrite_csv(subj / "T1.csv", _map_columns(lambda t, x, f: (f"{t:.6f}", f"{x:.4f}", "0")))
    one_line_error(run("ingest", subj, "--check"), "compressive force is zero during "
                   "compression", "is [columns] force the load channel?")
    one_line_error(run("fit", subj, "--no-write"), "compressive force is zero")


def test_decreasing_position_suggests_position_sign(subj):
    rewrite_csv(subj / "T1.csv", _map_columns(lambda t, x, f: (f"{t:.6f}", f"{-x - 40:.4f}",
                                                               f"{f:.4f}")))
    one_line_error(run("ingest", subj, "--check"), "never makes contact",
                   "position_sign = -1")


def test_too_few_precontact_samples_suggests_tared(subj):
    rewrite_csv(subj / "T1.csv", lambda ls: [ls[0]] + [x for x in ls[1:]
                                                       if float(x.split(",")[1]) > -0.5])
    one_line_error(run("ingest", subj, "--check"), "pre-contact samples",
                   "set [protocol] tared = true")
    _edit_toml(subj, "hold_s =", "tared = true\nhold_s =")
    (s,) = load_subjects(subj)
    assert s.trials[0].bias_N == 0.0


# ------------------------------------------------------------------ garbage numbers and gaps

@pytest.mark.parametrize("cell", ["1_0.5", "１０", "٣", "0x10", "1.5.2"])
def test_numbers_python_accepts_but_a_lab_export_never_has(subj, cell):
    rewrite_csv(subj / "T1.csv", lambda ls: ls[:7] + [ls[7].rsplit(",", 1)[0] + "," + cell]
                + ls[8:])
    one_line_error(run("ingest", subj, "--check"), "T1.csv:8, column force_N: non-numeric value")


def test_a_gap_inside_a_trial(subj):
    """Was accepted: an 80,000 s gap inside a trial."""
    rewrite_csv(subj / "T1.csv", lambda ls: ls[:3000] + [
        ",".join([f"{float(a) + 80_000:.6f}", b, c]) for a, b, c in
        (x.split(",") for x in ls[3000:])])
    one_line_error(run("ingest", subj, "--check"), "T1.csv:3001, column time_s: gap of 80000 s "
                   "between samples (the median interval is 0.001 s)")


def test_a_slower_logging_rate_in_the_hold_is_not_a_gap(subj):
    """A machine that logs the hold at 1/20 of the ramp rate is fine."""
    rewrite_csv(subj / "T1.csv", lambda ls: ls[:3000] + ls[3000::20])
    (s,) = load_subjects(subj)
    assert s.trials[0].t.size < 3500


# ------------------------------------------------------------------ subject.toml values

@pytest.mark.parametrize("old, new, needle", [
    ('body_region = "upper_arm_elbow"', 'body_region = "banana"', "unknown body_region 'banana'"),
    ('body_region = "upper_arm_elbow"', 'body_region = ""', "unknown body_region ''"),
    ("hold_s =", "hold_sec =", "unknown key 'protocol.hold_sec' (did you mean 'hold_s'?"),
    ("velocity_mm_s =", "velocty_mm_s =",
     "missing key 'protocol.velocity_mm_s' (and unknown key 'protocol.velocty_mm_s'"),
    ("contact_position_mm = 0.0", "contact_position_mm = 0.0\ntared = 1",
     "'protocol.tared' must be true or false"),
    ("hold_s =", "hold_s = -1\n#", "'protocol.hold_s' must be > 0"),
    ("gamma1 = ", "gamma1 = -", "'truth.gamma1' must be > 0"),
    ("c3 = ", "c4 = 1\nc3 = ", "unknown key 'truth.c4'"),
    ("rate_hz = 1000.0", "rate_hz = -5", "'sensor.rate_hz' must be > 0"),
    ("rate_hz = 1000.0", "rate_hz = 1000.0\nrate = 3", "unknown key 'sensor.rate'"),
    ("[truth]", "[trials.T1]\nvelocity = 3\n\n[truth]", "unknown key 'trials.T1.velocity'"),
    ("[truth]", "[trials.T9]\nhold_s = 3\n\n[truth]", "[trials.T9] names no trial file"),
    ("synthetic = true", "synthetic = true\ntrials = 3", "'trials' must be a table"),
])
def test_bad_subject_toml_values(subj, old, new, needle):
    _edit_toml(subj, old, new)
    one_line_error(run("ingest", subj, "--check"), "subject.toml", needle)
    with pytest.raises(ConfigError):
        load_subjects(subj)


def test_subject_toml_with_a_bom_is_accepted(subj):
    toml = subj / "subject.toml"
    toml.write_bytes(b"\xef\xbb\xbf" + toml.read_bytes())
    assert load_subjects(subj)[0].subject_id == "S01"


def test_subject_toml_not_utf8_names_the_line(subj):
    toml = subj / "subject.toml"
    toml.write_bytes(toml.read_bytes().replace(b"synthetic = true", b"# \xe9t\xe9\nsynthetic = "
                                                                    b"true"))
    one_line_error(run("ingest", subj, "--check"), "subject.toml:5: not UTF-8 text")


# ------------------------------------------------------------------ file-level problems

def test_dot_files_are_skipped(subj):
    """A macOS ._T1.csv used to reject the whole subject."""
    (subj / "._T1.csv").write_bytes(b"\x00\x05\x16\x07\x00\x02\x00\x00Mac OS X")
    (subj / ".T0.csv").write_text("junk")
    (s,) = load_subjects(subj)
    assert [t.name for t in s.trials] == ["T1"]


def test_csv_bom_is_accepted(subj):
    p = subj / "T1.csv"
    p.write_bytes(b"\xef\xbb\xbf" + p.read_bytes())
    assert load_subjects(subj)[0].trials[0].t.size > 1000


def test_non_utf8_names_the_line(subj):
    p = subj / "T1.csv"
    lines = p.read_bytes().split(b"\n")
    lines[49] = lines[49] + b"\xff"
    p.write_bytes(b"\n".join(lines))
    one_line_error(run("ingest", subj, "--check"), "T1.csv:50: not UTF-8 text (byte ")


def test_nul_names_the_line(subj):
    p = subj / "T1.csv"
    lines = p.read_bytes().split(b"\n")
    lines[29] = lines[29][:3] + b"\x00" + lines[29][3:]
    p.write_bytes(b"\n".join(lines))
    one_line_error(run("ingest", subj, "--check"), "T1.csv:30: contains NUL bytes")


def test_unterminated_quote_says_so_with_its_line(subj):
    rewrite_csv(subj / "T1.csv", lambda ls: ls[:39] + ['"' + ls[39]] + ls[40:])
    one_line_error(run("ingest", subj, "--check"), "T1.csv:40: unterminated quote")


def test_two_files_for_one_trial(subj, tmp_path):
    shutil.copy(subj / "T1.csv", subj / "T1.CSV")
    if len({p.name.lower() for p in subj.iterdir()}) == len(list(subj.iterdir())):
        one_line_error(run("ingest", subj, "--check"), "two files for trial 'T1'")


# ------------------------------------------------------------------ fits that identify nothing

def test_decimate_too_coarse_is_a_clean_error(tree):
    """Was: --decimate 100000 gave R^2 -2.28 and zero-width CIs."""
    one_line_error(run("fit", tree / "S01", "--decimate", "100000", "--no-write"),
                   "subject S01: only 3 residual samples to fit 5 parameters (need 50); use a "
                   "smaller --decimate than 100000")


@pytest.mark.parametrize("as_json", [False, True])
def test_unidentifiable_store_fit_exits_3_and_writes_nothing(tree, tmp_path, as_json):
    """A store whose trials carry no force (written by a library caller, bypassing ingest's
    checks): table mode used to raise TypeError, --json exited 0 with parameters at bounds."""
    (s,) = load_subjects(tree / "S01")
    for tr in s.trials:
        tr.force = np.zeros_like(tr.force)
    store = tmp_path / "out" / "store.h5"
    write_store([s], store)
    args = ["fit", store, "--out-dir", tmp_path / "out" / "fits"] + (["--json"] if as_json else [])
    r = run(*args)
    one_line_error(r, "subject S01: the fit does not identify the tissue parameters: the force "
                   "does not vary", code=3)
    assert r.stdout.strip() in ("", "[]")
    assert not (tmp_path / "out" / "fits" / "S01").exists()
    with h5py.File(store) as h5:
        assert "fit" not in h5["subjects/S01"]


# ------------------------------------------------------------------ layering

def test_store_does_not_import_rawdata(tree, tmp_path):
    """The store module (Subject, Trial, read_store) sits below rawdata: reading a store never
    imports it (it used to, inside read_store: the hidden rawdata <-> store cycle)."""
    store = tmp_path / "store.h5"
    write_store(load_subjects(tree), store)
    code = ("import json, sys; import momsafe_cli.store as st; "
            f"st.read_store({str(store)!r}); "
            "print(json.dumps('momsafe_cli.rawdata' in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=REPO).stdout
    assert json.loads(out) is False


@pytest.mark.parametrize("module", ["rawdata.py", "store.py", "tissue/fit.py"])
def test_imports_are_top_level(module):
    """No function-local imports (which hid the rawdata <-> store cycle), except the optional
    openpyxl and scipy.optimize where the fit runs (0.5 s to import; reading a fit must not)."""
    tree = ast.parse((REPO / "momsafe_cli" / module).read_text())
    local = []
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(fn):
                if isinstance(node, ast.Import):
                    local += [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    local.append(node.module)
    assert [m for m in local if not m.startswith("openpyxl") and m != "scipy.optimize"] == []


def test_ingest_error_is_an_ingest_error_for_library_callers(subj):
    rewrite_csv(subj / "T1.csv", lambda ls: ls[:7] + [ls[7].rsplit(",", 1)[0] + ",1_0"]
                + ls[8:])
    with pytest.raises(IngestError):
        load_subjects(subj)
