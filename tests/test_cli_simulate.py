"""`momsafe simulate` and `momsafe criteria` through click's CliRunner."""

import json

import h5py
import pytest
from click.testing import CliRunner

from momsafe_cli.cli import cli


def _run(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def _one_line_error(res, code=2):
    assert res.exit_code == code, res.output
    lines = [ln for ln in res.output.strip().splitlines() if ln]
    assert len(lines) == 1, res.output
    assert "Traceback" not in res.output
    return lines[0]


def test_criteria_check_value_json():
    res = _run("criteria", "--body-region", "upper_arm_elbow", "--contact", "transient",
               "--velocity", "0.25", "--json")
    assert res.exit_code == 0
    rec = json.loads(res.stdout)
    assert rec["L_index_Ns"] == pytest.approx(12.0)
    assert rec["E_index_J"] == pytest.approx(1.5)


def test_criteria_writes_file(tmp_path):
    out = tmp_path / "criteria.json"
    res = _run("criteria", "--energy", "1.25", "-o", str(out))
    assert res.exit_code == 0 and "10 N*s" in res.output
    assert json.loads(out.read_text())["L_index_Ns"] == pytest.approx(10.0)


@pytest.mark.parametrize("args,needle", [
    (["--body-region", "elbow"], "valid regions"),
    (["--body-region", "face", "--contact", "transient"], "not permissible"),
    (["--energy", "1.0", "--velocity", "0"], "velocity"),
    (["--energy", "-1"], "energy"),
    ([], "exactly one"),
])
def test_criteria_bad_input(args, needle):
    line = _one_line_error(_run("criteria", *args))
    assert needle in line


def test_simulate_default_json(tmp_path):
    out = tmp_path / "run.h5"
    res = _run("simulate", "--json", "-o", str(out))
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["scenario"] == "paper-clamp" and s["strategy"] == "adjust" and s["compensator"]
    assert s["L_index_Ns"] == [10.0, 10.0]
    assert s["peak_estimated_momentum_Ns"] <= 10.2
    with h5py.File(out) as f:
        assert f["signals/L_hat"].attrs["units"] == "N*s"
        assert json.loads(f.attrs["summary"]) == s
        for name in ("t", "theta", "dtheta", "x", "x_d", "x_adj", "F_ext", "L_ext", "L_hat",
                     "F_hat", "tau"):
            assert name in f["signals"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5"]


def test_simulate_text_and_criteria_options():
    res = _run("simulate", "--strategy", "none", "--no-compensator", "--body-region",
               "upper_arm_elbow", "--velocity", "0.25")
    assert res.exit_code == 0, res.output
    assert "L_index [12.0, 12.0]" in res.output and "compensator off" in res.output


def _fit_json(path, model="ode", **over):
    params = {"gamma1": 3.0e-4, "gamma2": 3.3e-6, "gamma3": 1.5e-5, "c2": 0.39, "c3": 0.042}
    units = {"gamma1": "N/mm^3", "gamma2": "N/mm^4", "gamma3": "N/mm^4", "c2": "N*s/mm",
             "c3": "N*s/mm"}
    doc = {"subject": "S99", "model": model,
           "params": {k: {"value": v, "unit": units[k], "ci95": [0.9 * v, 1.1 * v]}
                      for k, v in params.items()},
           "rmse_N": 0.05, "r2": 0.999, "n_trials": 3, "warnings": [], "truth": None}
    doc.update(over)
    path.write_text(json.dumps(doc))
    return path


def test_simulate_with_fit_json(tmp_path):
    fit = _fit_json(tmp_path / "fit.json")
    out = tmp_path / "r.h5"
    res = _run("simulate", "--tissue", str(fit), "--strategy", "none", "--json", "-o", str(out))
    assert res.exit_code == 0, res.output
    with h5py.File(out) as f:
        cfg = json.loads(f.attrs["config"])
    assert cfg["tissue"]["gamma1"] == pytest.approx(3.0e-4)
    assert cfg["tissue_source"] == "fit:S99"


@pytest.mark.parametrize("args,needle", [
    (["--l-index", "0,10"], "L_index"),
    (["--l-index", "-5"], "L_index"),
    (["--l-index", "a,b"], "--l-index"),
    (["--velocity", "0"], "contact velocity"),
    (["--dt", "0.01"], "too large for stability"),
    (["--duration", "5"], "shorter than the scenario"),
    (["--scenario", "nope"], "oblique-clamp, paper-clamp"),
    (["--l-index", "10", "--energy", "1"], "exactly one of"),
])
def test_simulate_bad_input(tmp_path, args, needle):
    out = tmp_path / "x.h5"
    line = _one_line_error(_run("simulate", *args, "-o", str(out)))
    assert needle in line
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_simulate_bad_fit_json(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    _one_line_error(_run("simulate", "--tissue", str(bad)))
    other = _fit_json(tmp_path / "cf.json", model="closed-form")
    _one_line_error(_run("simulate", "--tissue", str(other)))
    _one_line_error(_run("simulate", "--tissue", str(tmp_path / "missing.json")))
    neg = _fit_json(tmp_path / "neg.json")
    doc = json.loads(neg.read_text())
    doc["params"]["gamma1"]["value"] = -3e-4
    neg.write_text(json.dumps(doc))
    assert "gamma1" in _one_line_error(_run("simulate", "--tissue", str(neg)))


def test_simulate_diverging_is_an_outcome(tmp_path):
    """A diverged run exits 0 with outcome, time and reason, and is written like any other;
    --strict makes it exit 1; no smaller step is suggested unless --check-step says so."""
    out = tmp_path / "x.h5"
    res = _run("simulate", "--tissue-scale", "3", "-o", str(out), "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["outcome"] == "diverged" and doc["outcome_reason"] and 10 < doc["end_s"] < 20
    assert out.exists()
    from momsafe_cli.sim import load_run
    assert "smaller --dt" not in load_run(out).message
    strict = _run("simulate", "--tissue-scale", "3", "--strict")
    assert strict.exit_code == 1 and "outcome: diverged" in strict.stdout
    checked = _run("simulate", "--tissue-scale", "3", "--check-step", "--json")
    assert json.loads(checked.stdout)["step_halving"]["half_dt_outcome"] == "diverged"


def test_list_scenarios():
    res = _run("simulate", "--list-scenarios", "--json")
    assert res.exit_code == 0
    names = [s["name"] for s in json.loads(res.stdout)]
    assert names[0] == "paper-clamp" and "link-clamp" in names and len(names) == 8
    assert names[-2:] == ["panda-clamp", "ur5-clamp"]            # the spatial ones last
    assert "free-bump" in _run("simulate", "--list-scenarios").stdout


@pytest.mark.parametrize("args", [
    ["--scenario", "rigid-clamp", "--strategy", "none", "--no-compensator"],
    ["--scenario", "iso-clamp", "--body-region", "chest", "--l-index", "10"],
    ["--scenario", "free-bump", "--velocity", "0.3"],
    ["--scenario", "link-clamp", "--encoder-resolution", "1e-5", "--torque-noise", "0.05",
     "--friction", "0.05,0.01", "--model-error", "0.1", "--delay", "1", "--seed", "3"],
])
def test_scenario_options(args):
    res = _run("simulate", *args, "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["scenario"] == args[1] and doc["outcome"] in ("escaped", "clamped", "diverged",
                                                             "moving")


def test_check_step_reports_convergence():
    res = _run("simulate", "--check-step", "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    sh = doc["step_halving"]
    assert sh["dt_s"] == 1e-4 and sh["tolerance"] == 0.02
    assert 0 <= sh["relative_change"] < 0.01
    assert sh["converged"] is True and set(sh["figures"]) == {
        "peak_contact_momentum_Ns", "peak_force_N", "final_force_N"}
    assert all(f["converged"] for f in sh["figures"].values())
    again = abs(sh["peak_contact_momentum_half_dt_Ns"] - doc["peak_contact_momentum_Ns"])
    assert again / doc["peak_contact_momentum_Ns"] == pytest.approx(sh["relative_change"])


def test_plot_is_written_atomically_and_checked(tmp_path):
    import matplotlib.image as mpimg

    png = tmp_path / "run.png"
    res = _run("simulate", "--strategy", "none", "--duration", "12", "--plot", str(png))
    assert res.exit_code == 0, res.output
    assert f"plot written to {png}" in res.output
    image = mpimg.imread(png)
    assert image.shape[0] > 500 and image.shape[1] > 500
    assert list(tmp_path.iterdir()) == [png]  # no temporary file left
    line = _one_line_error(_run("simulate", "--duration", "12", "--plot",
                                str(tmp_path / "run.jpg")))
    assert "run.jpg" in line and ".png, .pdf or .svg" in line


def test_oversized_runs_are_refused_up_front(tmp_path):
    line = _one_line_error(_run("simulate", "--duration", "1e9"))
    assert "control steps" in line and "shorten the duration" in line
    line = _one_line_error(_run("simulate", "--duration", "3000", "--record-dt", "1e-4"))
    assert "recorded samples" in line and "record_dt" in line


def test_unwritable_plot_leaves_no_run_file(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    run_file = tmp_path / "run.h5"
    res = _run("simulate", "--duration", "12", "-o", str(run_file),
               "--plot", str(blocker / "p.png"))
    assert res.exit_code == 2 and "cannot write output" in res.output
    assert not run_file.exists()


def test_a_given_step_that_cannot_resolve_the_contact_warns(tmp_path):
    """`--dt` is kept but warned about; without it the rule's step resolves the contact."""
    res = _run("simulate", "--scenario", "rigid-clamp", "--strategy", "safe-stop", "--dt",
               "1e-4", "--duration", "11", "--json")
    assert res.exit_code == 0
    assert "cannot resolve the rigid contact" in res.output
    doc = json.loads(res.output[res.output.index("{"):])
    assert doc["dt_s"] == 1e-4
    auto = _run("simulate", "--scenario", "rigid-clamp", "--strategy", "safe-stop",
                "--duration", "11", "--json")
    assert "cannot resolve" not in auto.output
    assert json.loads(auto.output)["dt_s"] == 1.25e-5


def test_check_step_text_names_every_figure():
    res = _run("simulate", "--scenario", "rigid-clamp", "--strategy", "safe-stop",
               "--duration", "12", "--check-step")
    assert res.exit_code == 0, res.output
    assert "step halving (dt = 1.25e-05 s vs dt/2): peak |L_c|" in res.output
    assert "final force" in res.output and "contact settled" in res.output
