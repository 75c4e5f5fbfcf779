"""Real testing-machine exports: legacy encodings, lab headers, units rows, decimal commas, tared
force, 50 Hz over a 30-minute hold, per-trial depths, .xlsx; --check and its suggestions.

The exports are written by :mod:`lab_exports` from the synthetic model (known parameters).
"""

from __future__ import annotations

import json
import re
import shutil
import sys

import numpy as np
import pytest
from click.testing import CliRunner
from lab_exports import HOLD_S, RATE_HZ, lab_trials, write_lab_subject

from momsafe_cli.cli import cli
from momsafe_cli.errors import ConfigError, IngestError
from momsafe_cli.rawdata import (
    ColumnMap,
    load_subjects,
    parse_subject_toml,
    read_trial,
    suggest_columns,
)
from momsafe_cli.store import read_store
from momsafe_cli.tissue.fit import fit_subject
from momsafe_cli.tissue.model import PARAM_NAMES

STYLES = ("gbk", "semicolon")


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A raw tree with one subject per export style (the same true parameters and noise)."""
    root = tmp_path_factory.mktemp("lab") / "raw"
    truth = {style: write_lab_subject(root / style, style, seed=1) for style in STYLES}
    return root, truth


@pytest.fixture(scope="module")
def subjects(lab):
    root, _ = lab
    return {style: load_subjects(root / style)[0] for style in STYLES}


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def _without_columns(src, dst):
    shutil.copytree(src, dst)
    toml = dst / "subject.toml"
    toml.write_text(re.sub(r"\[columns\].*?\n\n", "", toml.read_text(encoding="utf-8"),
                           flags=re.DOTALL), encoding="utf-8")
    return dst


# ------------------------------------------------------------------ the fixture is real-format

def test_fixture_is_a_real_format_export(lab):
    root, _ = lab
    gbk = (root / "gbk" / "relax_32mm.csv").read_bytes()
    with pytest.raises(UnicodeDecodeError):
        gbk.decode("utf-8")
    text = gbk.decode("gbk").splitlines()
    assert text[0] == "时间,位移,力,应变" and text[1] == "(s),(mm),(N),(%)"
    assert text[2].startswith('"0.00","0.0000","')  # tared: the first sample is at contact
    semi = (root / "semicolon" / "relax_32mm.csv").read_bytes().decode("latin-1").splitlines()
    assert semi[0] == "Zeit [ms];Verlängerung [mm];Kraft [kN]"
    assert re.fullmatch(r"20,0;-?\d+,\d{4};-?\d+,\d{7}", semi[2])
    # 50 Hz over a 30-minute hold, plus ramp and return
    assert len(text) - 2 >= RATE_HZ * HOLD_S


def test_every_columns_option_is_exercised():
    """Between them the two styles set every key [columns] has."""
    from lab_exports import COLUMNS

    from momsafe_cli.rawdata import COLUMN_KEYS

    used = set()
    for block in COLUMNS.values():
        used |= set(re.findall(r"^(\w+) =", block, flags=re.MULTILINE))
    assert used == set(COLUMN_KEYS)


@pytest.mark.parametrize("style", STYLES)
def test_export_ingests_to_the_model_trials(subjects, style):
    s = subjects[style]
    assert s.subject_id == f"LAB_{style.upper()}"
    truth = lab_trials(s.truth and _params(s.truth), seed=1)
    assert [t.name for t in s.trials] == [t.name for t in truth]
    for got, want in zip(s.trials, truth):
        np.testing.assert_allclose(got.t, want.t, atol=6e-5)
        np.testing.assert_allclose(got.delta, want.position, atol=6e-5)
        np.testing.assert_allclose(got.force, want.force, atol=6e-5)
        assert got.bias_N == 0.0 and got.fit_start == 0  # tared, contact at the first sample
        assert got.detected["rate_hz"] == pytest.approx(RATE_HZ)
        assert got.detected["velocity_mm_s"] == pytest.approx(10.0, rel=1e-3)
        assert got.max_compression_mm == pytest.approx(want.depth_mm, abs=1e-3)
    # the 40 mm trial carries its own protocol ([trials.relax_40mm]), the 32 mm one the subject's
    assert s.trials[0].protocol == {} and s.protocol["max_compression_mm"] == 32.0
    assert s.trials[1].protocol["max_compression_mm"] == 40.0
    assert s.trials[1].protocol["velocity_mm_s"] == 10.0


def _params(truth):
    from momsafe_cli.tissue.model import TissueParams

    return TissueParams(**truth)


def test_both_styles_read_the_same_numbers(subjects):
    a, b = (subjects[s] for s in STYLES)
    for ta, tb in zip(a.trials, b.trials):
        np.testing.assert_allclose(ta.t, tb.t, atol=1e-9)
        np.testing.assert_allclose(ta.delta, tb.delta, atol=1e-9)
        np.testing.assert_allclose(ta.force, tb.force, atol=1e-4)  # kN to 7 decimals


def test_gbk_export_fits_to_the_true_parameters(subjects, lab):
    _, truth = lab
    doc = fit_subject(subjects["gbk"]).to_dict()
    assert doc["r2"] > 0.999 and not doc["warnings"]
    for n in PARAM_NAMES:
        p, true = doc["params"][n], getattr(truth["gbk"], n)
        assert p["ci95"][0] <= true <= p["ci95"][1], (n, p, true)
    for n in ("gamma1", "gamma2", "c2", "c3"):
        assert doc["params"][n]["value"] == pytest.approx(getattr(truth["gbk"], n), rel=0.02)
    assert doc["sources"][1]["protocol"]["max_compression_mm"] == 40.0


def test_semicolon_export_ingest_then_fit_cli(lab, tmp_path):
    root, truth = lab
    store = tmp_path / "out" / "store.h5"
    r = run("ingest", root / "semicolon", "-o", store)
    assert r.exit_code == 0, r.output
    (s,) = read_store(store)
    assert s.trials[1].protocol["max_compression_mm"] == 40.0  # kept by the store
    r = run("fit", store, "-o", tmp_path / "out" / "fits")
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "out" / "fits" / "LAB_SEMICOLON" / "fit.json").read_text())
    for n in ("gamma1", "gamma2", "c2"):
        assert doc["params"][n]["value"] == pytest.approx(getattr(truth["semicolon"], n),
                                                          rel=0.02)


# ------------------------------------------------------------------ what --check says

def test_check_prints_what_it_detected(lab):
    root, _ = lab
    r = run("ingest", root, "--check")
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    gbk = next(x for x in lines if "gbk" in x and "relax_40mm.csv" in x)
    for needle in ("gbk", "delimiter ','", "units row on line 2", "time '时间' s (units row)",
                   "position '位移' mm ([columns])",
                   "force '力' N (units row)", "50 Hz", "contact at 0 s", "ramp 10 mm/s",
                   "depth 40 mm", "tared"):
        assert needle in gbk, (needle, gbk)
    semi = next(x for x in lines if "semicolon" in x and "relax_32mm.csv" in x)
    for needle in ("latin-1", "delimiter ';'", "decimal ','", "time 'Zeit [ms]' ms ([columns])",
                   "force 'Kraft [kN]' kN ([columns])", "depth 32 mm"):
        assert needle in semi, (needle, semi)
    assert lines[-1] == "OK: 2 subjects, 4 trials valid"


def test_check_json_has_the_detections(lab):
    root, _ = lab
    r = run("ingest", root / "gbk", "--check", "--json")
    assert r.exit_code == 0, r.output
    det = json.loads(r.stdout)["subjects"][0]["detected"]["relax_32mm"]
    assert det["encoding"] == "gbk" and det["units_row"] == 2 and det["tared"] is True
    assert det["columns"] == {"time": "时间", "position": "位移", "force": "力"}


def test_without_columns_the_error_names_the_encoding_and_check_suggests_columns(lab, tmp_path):
    root, _ = lab
    raw = tmp_path / "raw"
    _without_columns(root / "gbk", raw / "gbk")
    _without_columns(root / "semicolon", raw / "semicolon")
    r = run("ingest", raw / "gbk", "--check")
    assert r.exit_code == 2
    err = r.stderr.strip()
    assert err.count("\n") == 0 and "relax_32mm.csv:1: not UTF-8 text (byte 2)" in err
    assert 'encoding = "gbk"' in err
    assert '[columns]\ntime = "时间"\nposition = "位移"\nforce = "力"\nencoding = "gbk"' in r.stdout
    r = run("ingest", raw, "--check")
    assert r.exit_code == 2
    assert ('[columns]\ntime = "Zeit [ms]"\nposition = "Verlängerung [mm]"\n'
            'force = "Kraft [kN]"\nencoding = "latin-1"\ndecimal = ","') in r.stdout
    assert suggest_columns(root / "gbk") is None  # its columns match


def test_suggested_columns_read_the_files(lab, tmp_path):
    """Pasting the suggestion into subject.toml is enough to read the GBK export."""
    root, _ = lab
    folder = _without_columns(root / "gbk", tmp_path / "gbk")
    block = suggest_columns(folder)
    toml = folder / "subject.toml"
    toml.write_text(toml.read_text(encoding="utf-8").replace("[trials.", block + "\n\n[trials.",
                                                              1), encoding="utf-8")
    (s,) = load_subjects(folder)
    assert len(s.trials) == 2


def test_missing_column_error_names_the_columns_table(lab, tmp_path):
    root, _ = lab
    folder = tmp_path / "semi"
    shutil.copytree(root / "semicolon", folder)
    toml = folder / "subject.toml"
    toml.write_text(toml.read_text(encoding="utf-8").replace('position = "Verlängerung"',
                                                              'position = "Weg"'),
                    encoding="utf-8")
    r = run("ingest", folder, "--check")
    err = r.stderr.strip()
    assert r.exit_code == 2 and err.count("\n") == 0
    assert "relax_32mm.csv:1: missing column 'Weg' (header: Zeit [ms];Verlängerung [mm];Kraft " \
           "[kN]); name this file's columns in subject.toml [columns]" in err
    assert 'position = "Verlängerung [mm]"' in r.stdout  # the suggestion


def test_per_trial_depth_needs_its_override(lab, tmp_path):
    root, _ = lab
    folder = tmp_path / "gbk"
    shutil.copytree(root / "gbk", folder)
    toml = folder / "subject.toml"
    text = toml.read_text(encoding="utf-8")
    toml.write_text(re.sub(r"\[trials\.relax_40mm\]\nmax_compression_mm = 40.0\n", "", text),
                    encoding="utf-8")
    with pytest.raises(IngestError, match=r"relax_40mm.csv:\d+: compression 40.00 mm far beyond "
                                          r"the declared maximum \(max_compression_mm = 32\)"):
        load_subjects(folder)
    toml.write_text(text.replace("[trials.relax_40mm]", "[trials.relax_4Omm]"), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"\[trials.relax_4Omm\] names no trial file"):
        load_subjects(folder)


# ------------------------------------------------------------------ each option, small files

def _csv(rows, encoding="utf-8", sep="\n") -> bytes:
    return (sep.join(rows) + sep).encode(encoding)


def _ramp(n=40, dt=0.01, v=250.0, start=-5.0):
    """(t, x, F) of a small trial: approach from ``start``, contact, ramp at ``v``."""
    t = np.arange(n) * dt
    x = np.minimum(start + v * t, 32.0)
    f = np.where(x > 0, 3e-4 * np.clip(x, 0, None) ** 3, 0.0)
    return t, x, f


def _rows(fmt="{:.4f},{:.4f},{:.4f}", header="time_s,position_mm,force_N", n=40):
    t, x, f = _ramp(n)
    return [header] + [fmt.format(a, b, c) for a, b, c in zip(t, x, f)]


@pytest.mark.parametrize("header, kwargs, units", [
    ("Time (s),Position (mm),Force (N)", {"time": "Time", "position": "Position",
                                          "force": "Force"}, ("s", "mm", "N")),
    ("Zeit [ms],Weg [mm],Kraft [N]", {"time": "Zeit", "position": "Weg", "force": "Kraft"},
     ("ms", "mm", "N")),
    ("t,x,F", {"time": 0, "position": 1, "force": 2}, ("s", "mm", "N")),
])
def test_units_in_header_names_and_indices(header, kwargs, units):
    p = read_trial(_csv(_rows(header=header)), "h.csv", ColumnMap(**kwargs))
    t, _, _ = _ramp()
    scale = {"s": 1.0, "ms": 1e-3}[units[0]]
    np.testing.assert_allclose(p.t, np.round(t, 4) * scale)
    assert [p.detected["units"][q].split()[0] for q in ("time", "position", "force")] == \
        list(units)


@pytest.mark.parametrize("sep", [",", ";", "\t"])
def test_delimiter_is_sniffed(sep):
    rows = [r.replace(",", sep) for r in _rows()]
    p = read_trial(_csv(rows), "d.csv")
    assert p.detected["delimiter"] == sep and p.t.size == 40


def test_excel_sep_line_and_bom_are_accepted():
    rows = ["sep=;"] + [r.replace(",", ";") for r in _rows()]
    p = read_trial(b"\xef\xbb\xbf" + _csv(rows), "s.csv")
    assert p.detected["delimiter"] == ";" and p.detected["encoding"] == "utf-8"


def test_units_row_auto_true_false():
    rows = _rows()
    with_units = [rows[0], "[s],[mm],[N]"] + rows[1:]
    assert read_trial(_csv(with_units), "u.csv").detected["units_row"] == 2
    assert read_trial(_csv(rows), "u.csv").detected["units_row"] is None
    with pytest.raises(IngestError, match=r"u.csv:2: \[columns\] units_row = true"):
        read_trial(_csv(rows), "u.csv", ColumnMap(units_row=True))
    with pytest.raises(IngestError, match=r"u.csv:2, column time_s: non-numeric value '\[s\]'"):
        read_trial(_csv(with_units), "u.csv", ColumnMap(units_row=False))
    ms = [rows[0], "ms,mm,N"] + rows[1:]  # bare unit names count too
    assert read_trial(_csv(ms), "u.csv").t[1] == pytest.approx(1e-5)


def test_a_unit_that_contradicts_the_declared_one_is_an_error_naming_both():
    rows = _rows()
    with pytest.raises(IngestError, match=r"u.csv:2: column 'force_N' is in kN \(units row\) but "
                                          r"\[columns\] force_unit = \"N\""):
        read_trial(_csv([rows[0], "(s),(mm),(kN)"] + rows[1:]), "u.csv",
                   ColumnMap(force_unit="N"))
    with pytest.raises(IngestError, match=r"h.csv:1: column 'Zeit \[ms\]' is in ms \(header\) "
                                          r"but \[columns\] time_unit = \"s\""):
        read_trial(_csv(_rows(header="Zeit [ms],x,F")), "h.csv",
                   ColumnMap(time="Zeit", position="x", force="F", time_unit="s"))
    with pytest.raises(IngestError, match="the header says ms, the units row s"):
        read_trial(_csv(["Zeit [ms],x,F", "(s),(mm),(N)"] + _rows()[1:]), "h.csv",
                   ColumnMap(time="Zeit", position="x", force="F"))
    with pytest.raises(IngestError, match=r"column 'Force \(lbf\)': its header says 'lbf', not "
                                          r"a force unit"):
        read_trial(_csv(_rows(header="t,x,Force (lbf)")), "h.csv",
                   ColumnMap(time="t", position="x", force="Force"))


def test_decimal_comma_and_quoted_numbers():
    rows = _rows(fmt='"{:.4f}";"{:.4f}";"{:.4f}"', header="t;x;F")
    rows = [r.replace(".", ",") for r in rows]
    cols = ColumnMap(time="t", position="x", force="F", decimal=",")
    p = read_trial(_csv(rows), "c.csv", cols)
    assert p.detected["delimiter"] == ";" and p.t[1] == 0.01
    with pytest.raises(IngestError, match=r"c.csv:2, column t: non-numeric value '0,0000' \(a "
                                          r"decimal comma\? set \[columns\] decimal = \",\"\)"):
        read_trial(_csv(rows), "c.csv", ColumnMap(time="t", position="x", force="F"))


def test_semicolon_file_error_names_columns_table():
    """Was: missing column 't' (header: t;x;F) because ';' was not a delimiter."""
    rows = [r.replace(",", ";") for r in _rows(header="t,x,F")]
    p = read_trial(_csv(rows), "s.csv", ColumnMap(time="t", position="x", force="F"))
    assert p.t.size == 40
    with pytest.raises(IngestError, match=r"missing column 'time_s' \(header: t;x;F\); name this "
                                          r"file's columns in subject.toml \[columns\]"):
        read_trial(_csv(rows), "s.csv")


def test_legacy_encodings():
    rows = _rows(header="时间,位移,力")
    cols = ColumnMap(time="时间", position="位移", force="力")
    with pytest.raises(IngestError, match=r"g.csv:1: not UTF-8 text \(byte 2\).*encoding = "
                                          r"\"gbk\""):
        read_trial(_csv(rows, "gbk"), "g.csv", cols)
    assert read_trial(_csv(rows, "gbk"), "g.csv", ColumnMap(**{**cols.__dict__,
                                                               "encoding": "gbk"})).t.size == 40
    rows = _rows(header="Zeit,Verlängerung,Kraft")
    with pytest.raises(IngestError, match=r'encoding = "latin-1"'):
        read_trial(_csv(rows, "latin-1"), "l.csv")
    cols = ColumnMap(time="Zeit", position="Verlängerung", force="Kraft", encoding="cp1252")
    assert read_trial(_csv(rows, "cp1252"), "l.csv", cols).t.size == 40


def test_force_and_position_signs():
    t, x, f = _ramp()
    rows = ["t,x,F"] + [f"{a:.4f},{-b:.4f},{-c:.4f}" for a, b, c in zip(t, x, f)]
    cols = ColumnMap(time="t", position="x", force="F", position_sign=-1.0, force_sign=-1.0)
    p = read_trial(_csv(rows), "s.csv", cols)
    np.testing.assert_allclose(p.position, np.round(x, 4))
    np.testing.assert_allclose(p.force, np.round(f, 4))


@pytest.mark.parametrize("block, needle", [
    ('[columns]\nencoding = "klingon"\n', "unknown encoding 'klingon'"),
    ('[columns]\ndelimiter = ","\ndecimal = ","\n', "the delimiter cannot be"),
    ('[columns]\ndecimal = ";"\n', "'columns.decimal' must be"),
    ('[columns]\ndelimiter = "ab"\n', "'columns.delimiter' must be"),
    ('[columns]\nunits_row = "yes"\n', "'columns.units_row' must be"),
    ('[columns]\nforce_sign = 2\n', "'columns.force_sign' must be 1 or -1"),
    ('[columns]\ntime = -1\n', "'columns.time' must be a header name or a 0-based"),
    ('[columns]\ntime = 1\nposition = 1\n', "must be different columns"),
    ('[columns]\nforce_units = "N"\n', "did you mean 'force_unit'"),
])
def test_bad_columns_tables(block, needle):
    text = ('subject_id = "A"\nbody_region = "upper_arm_elbow"\n[protocol]\n'
            'velocity_mm_s = 250\nmax_compression_mm = 32\n' + block)
    with pytest.raises(ConfigError, match=re.escape(needle)):
        parse_subject_toml(text)


def test_column_index_out_of_range():
    with pytest.raises(IngestError, match=r"\[columns\] force = 7: no such column"):
        read_trial(_csv(_rows()), "i.csv", ColumnMap(time=0, position=1, force=7))


# ------------------------------------------------------------------ .xlsx

def _xlsx_bytes(tmp_path, rows):
    openpyxl = pytest.importorskip("openpyxl")
    book = openpyxl.Workbook()
    sheet = book.active
    for row in rows:
        sheet.append(row)
    book.create_sheet("notes").append(["ignored: only the first sheet is read"])
    path = tmp_path / "book.xlsx"
    book.save(path)
    return path.read_bytes()


def test_xlsx_first_sheet_reads_like_csv(tmp_path):
    (tr,) = lab_trials(_params({n: v for n, v in zip(PARAM_NAMES, (3e-4, 3e-6, 1.5e-5, 0.4,
                                                                  0.04))}),
                       seed=2, depths=(32.0,), hold_s=30.0)
    rows = [["Time (s)", "Extension (mm)", "Load (N)"], [None, None, None]]
    rows += [[float(a), float(b), float(c)] for a, b, c in zip(tr.t, tr.position, tr.force)]
    data = _xlsx_bytes(tmp_path, rows)
    cols = ColumnMap(time="Time", position="Extension", force="Load")
    p = read_trial(data, "T1.xlsx", cols)
    np.testing.assert_allclose(p.t, tr.t, rtol=1e-15)  # the sheet keeps 16 digits
    np.testing.assert_allclose(p.force, tr.force, rtol=1e-15, atol=1e-15)
    assert p.lines[0] == 3 and p.detected["encoding"] == "xlsx, sheet 'Sheet'"
    folder = tmp_path / "X1"
    folder.mkdir()
    (folder / "T1.xlsx").write_bytes(data)
    (folder / "~$T1.xlsx").write_bytes(b"lock")  # Excel's lock file is skipped
    (folder / "subject.toml").write_text(
        'subject_id = "X1"\nbody_region = "upper_arm_elbow"\n[protocol]\nvelocity_mm_s = 10.0\n'
        'max_compression_mm = 32.0\ntared = true\n[columns]\ntime = "Time"\n'
        'position = "Extension"\nforce = "Load"\n')
    (s,) = load_subjects(folder)
    assert [t.name for t in s.trials] == ["T1"]
    rows[5][2] = "abc"
    with pytest.raises(IngestError, match=r"T1.xlsx:6, column Load \(N\): non-numeric value"):
        read_trial(_xlsx_bytes(tmp_path, rows), "T1.xlsx", cols)


def test_xlsx_without_openpyxl_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "openpyxl", None)  # import openpyxl -> ImportError
    with pytest.raises(IngestError, match=r"T1.xlsx: reading .xlsx files needs the optional "
                                          r"package openpyxl"):
        read_trial(b"PK\x03\x04", "T1.xlsx")


def test_not_a_workbook(tmp_path):
    pytest.importorskip("openpyxl")
    with pytest.raises(IngestError, match="not a readable .xlsx workbook"):
        read_trial(b"time_s,position_mm,force_N\n", "T1.xlsx")


# ------------------------------------------------------------------ documentation

def test_every_subject_toml_key_is_documented():
    from tissue_helpers import RAW, REPO

    from momsafe_cli.rawdata import COLUMN_KEYS, PROTOCOL_KEYS, SENSOR_KEYS, TOP_KEYS
    from momsafe_cli.tissue.model import PARAM_NAMES

    guide = (REPO / "docs" / "data.md").read_text()
    readme = (RAW / "README.md").read_text()
    keys = set(COLUMN_KEYS) | set(PROTOCOL_KEYS) | set(SENSOR_KEYS) | set(PARAM_NAMES) | {
        k for k in TOP_KEYS if k not in ("protocol", "columns", "trials", "sensor", "truth")}
    for key in sorted(keys):
        assert f"`{key}`" in guide, key
        assert f"`{key}`" in readme, key
    for table in ("[protocol]", "[trials.<name>]", "[columns]", "[sensor]", "[truth]"):
        assert f"`{table}`" in guide and f"`{table}`" in readme, table
    assert "docs/data.md" in readme
