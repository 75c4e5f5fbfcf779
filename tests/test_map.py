"""Robustness maps: axes, cells, the files and pages of a map, failures, executors, the CLI
and the pipeline's [map] (docs/maps.md)."""

import json

import h5py
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from report_helpers import layout_problems

from momsafe_cli.cli import cli
from momsafe_cli.errors import ConfigError
from momsafe_cli.maps.axes import parse_axis
from momsafe_cli.maps.figures import map_figures
from momsafe_cli.maps.grid import FIELDS, MapSpec, run_cells
from momsafe_cli.maps.output import map_frame, read_h5
from momsafe_cli.pipeline.executor import Executor
from momsafe_cli.sim import SimConfig, case_config, get_scenario, simulate
from momsafe_cli.stages.map_files import run_map

#: A free limb under `none`: the delivered momentum is 0.52 (0.1 m/s), 0.66 (0.25 m/s) and
#: 0.66 N*s (0.4 m/s), so against L_index 0.2, 0.6 and 2 N*s the safe cells are known.
KNOWN = MapSpec(axes=(parse_axis("velocity=0.1,0.25,0.4"), parse_axis("l_index=0.2,0.6,2")),
                strategies=("none",), scenario="free-bump")


@pytest.fixture(scope="module")
def known(tmp_path_factory):
    out = tmp_path_factory.mktemp("map")
    with Executor("local", 1) as ex:
        result = run_map(KNOWN, out, ex)
    return out, result


def test_axis_forms():
    a = parse_axis("tissue_scale=0.5:20:12:log")
    assert len(a.values) == 12 and a.log and a.values[0] == pytest.approx(0.5)
    assert a.values[-1] == pytest.approx(20) and np.allclose(np.diff(np.log(a.values)),
                                                             np.log(40) / 11)
    assert parse_axis("velocity=0.05:0.5:10").values[1] == pytest.approx(0.1)
    assert parse_axis("delay=0,1,2").values == (0.0, 1.0, 2.0)
    assert len(parse_axis("body_region=all").values) == 12
    assert parse_axis("velocity=0.1,0.2").label == "velocity [m/s]"
    # as a reader sees them (files keep N*s, 1/s^2: the HDF5 units, tests below)
    assert parse_axis("l_index=5,10").label == "l_index [N·s]"
    assert parse_axis("k1=100,200").label == "k1 [1/s²]"


@pytest.mark.parametrize("text,match", [
    ("nope=1:2:3", "unknown axis"), ("velocity", "expected NAME="),
    ("velocity=1:2", "START:STOP:NUM"), ("velocity=0:1:1", ">= 2"),
    ("tissue_scale=0:1:3:log", "log range"), ("velocity=-1,2", "must be 0.001 to 5 m/s"),
    ("body_region=banana", "unknown body region"), ("delay=0.5,1", "whole numbers"),
    ("velocity=1,1", "repeated"), ("l_index=a,b", "not a number")])
def test_bad_axes(text, match):
    with pytest.raises(ConfigError, match=match):
        parse_axis(text)


def test_bad_specs():
    v = parse_axis("velocity=0.1,0.2")
    with pytest.raises(ConfigError, match="1 to 3 axes"):
        MapSpec(axes=())
    with pytest.raises(ConfigError, match="twice"):
        MapSpec(axes=(v, v))
    with pytest.raises(ConfigError, match="unknown strategy"):
        MapSpec(axes=(v,), strategies=("brake",))
    with pytest.raises(ConfigError, match="not both"):
        MapSpec(axes=(parse_axis("l_index=5,10"),), l_index=10.0)


def test_known_safe_split(known):
    out, result = known
    frame = pd.read_csv(out / "map.csv")
    assert list(frame.columns) == ["strategy", "velocity", "l_index", *FIELDS]
    safe = {(r.velocity, r.l_index): bool(r.safe) for r in frame.itertuples()}
    assert safe == {(v, li): li == 2.0 or (v == 0.1 and li == 0.6)
                    for v in (0.1, 0.25, 0.4) for li in (0.2, 0.6, 2.0)}
    assert (frame["outcome"] == "escaped").all()
    assert result.summary["safe_share"] == {"none": pytest.approx(4 / 9)}
    # every cell is the run `momsafe simulate` would make
    one = simulate(case_config("none", SimConfig(scenario=get_scenario("free-bump",
                                                                       approach_speed=0.25),
                                                 l_index=(0.6, 0.6)))).summary
    row = frame[(frame.velocity == 0.25) & (frame.l_index == 0.6)].iloc[0]
    assert row.peak_contact_momentum_Ns == pytest.approx(one["peak_contact_momentum_Ns"],
                                                         rel=1e-5)


def test_h5_has_the_axes_as_dimension_scales(known):
    out, _ = known
    with h5py.File(out / "map.h5", "r") as h5:
        ds = h5["none/delivered_over_L_index"]
        assert ds.shape == (3, 3)
        assert [d[0].name for d in ds.dims] == ["/axes/velocity", "/axes/l_index"]
        assert h5["axes/velocity"].attrs["units"] == "m/s"
        assert h5["axes/l_index"].attrs["units"] == "N*s"
        assert ds.attrs["units"] == "-"
    spec, data = read_h5(out / "map.h5")
    assert spec == KNOWN
    assert data["none"]["safe"].sum() == 4


def test_pdf_pages(known):
    pypdf = pytest.importorskip("pypdf")
    out, result = known
    assert len(pypdf.PdfReader(out / "map.pdf").pages) == result.summary["pages"] == 4


def test_a_failing_cell_is_recorded_and_the_map_goes_on(tmp_path):
    """skull_forehead has no transient limit: that cell fails with the reason; the others run."""
    spec = MapSpec(axes=(parse_axis("body_region=skull_forehead,upper_arm_elbow,chest"),),
                   strategies=("no-compensator",), scenario="iso-clamp")
    rows = run_cells(spec, "no-compensator", spec.cells())
    assert rows[0]["outcome"] == "failed" and "not permissible" in rows[0]["error"]
    assert [r["outcome"] for r in rows[1:]] == ["clamped", "clamped"]
    assert rows[1]["force_limit_N"] == 150.0 and rows[2]["force_limit_N"] == 140.0


def _spec3():
    return MapSpec(axes=(parse_axis("tissue_scale=0.5,2"), parse_axis("velocity=0.2,0.3"),
                         parse_axis("l_index=8,12")), strategies=("adjust", "none"))


def _fake_frame(spec):
    """A tiny synthetic table: the figure functions on known numbers, no simulation."""
    rows = []
    rng = np.random.default_rng(0)
    for s in spec.strategies:
        for cell in spec.cells():
            d = rng.uniform(0.5, 1.5)
            rows.append({"strategy": s, **cell, "outcome": "escaped" if d < 1 else "clamped",
                         "safe": d < 1, "delivered_over_L_index": d,
                         "force_over_limit": d / 2})
    return map_frame(spec, rows)


@pytest.mark.parametrize("axes", ["1", "2", "2x", "3"])
def test_heat_map_pages_have_labelled_axes_with_units(axes):
    spec = {"1": MapSpec(axes=(parse_axis("velocity=0.1,0.2,0.3"),), strategies=("adjust",
                                                                                 "none")),
            "2": MapSpec(axes=(parse_axis("tissue_scale=0.5:4:4:log"),
                               parse_axis("body_region=chest,hand_finger")),
                         strategies=("adjust", "none")),
            "2x": MapSpec(axes=(parse_axis("body_region=all"), parse_axis("velocity=0.1:0.4:3")),
                          strategies=("adjust", "none")),
            "3": _spec3()}[axes]
    figs = map_figures(spec, _fake_frame(spec))
    assert len(figs) == 1 + 3 * 2 + 1                      # cover, 3 per strategy, difference
    for fig in figs[1:]:
        for ax in fig.axes:
            if not ax.get_visible() or ax.get_label() == "<colorbar>":
                continue
            assert ax.get_xlabel() and ("[" in ax.get_xlabel() or axes.startswith("2"))
    # no overlapping or clipped text, every axis labelled, the report's unit style: a page of
    # each kind (a metric, the outcome, the difference; the other strategy's are alike)
    for fig in (figs[1], figs[3], figs[-1]):
        assert layout_problems(fig) == [], (axes, fig.texts[0].get_text())


def test_same_map_with_one_and_two_workers(tmp_path):
    spec = MapSpec(axes=(parse_axis("tissue_scale=0.5,1,3"), parse_axis("velocity=0.2,0.3")),
                   strategies=("adjust", "none"), l_index=10.0)
    tables = []
    for workers in (1, 2):
        with Executor("local", workers) as ex:
            run_map(spec, tmp_path / f"w{workers}", ex, chunk=4)
        tables.append((tmp_path / f"w{workers}" / "map.csv").read_text())
    assert tables[0] == tables[1]


def test_the_shared_prefix_gives_the_same_table_bitwise():
    """Cells resumed from their group's pre-contact snapshot give the rows of their runs from
    the start: every column, over cells that resume (the tissue then changes the outcome) and
    cells that fall back from the shared prefix (an L_index the phantom momentum of the start
    pose crosses, so the adjustment engages before contact: with 5 N*s they resume from the
    prefix of their L_index; with 2 N*s the setpoint leaves the workspace at 0.2 s, there is
    no prefix and they run from the start), for adjust, bounded and none."""
    from momsafe_cli.maps import snapshot
    from momsafe_cli.maps.grid import cell_config

    spec = MapSpec(axes=(parse_axis("tissue_scale=0.5,3"), parse_axis("velocity=0.2,0.35"),
                         parse_axis("l_index=2,5,10")),
                   strategies=("adjust", "bounded", "none"))
    for strategy in spec.strategies:
        how = [snapshot.cell_summary(cell_config(spec, strategy, c))[1] for c in spec.cells()]
        if strategy == "adjust":   # L_index 2, 5 < the phantom |L̂_y|: not the shared prefix
            assert how == [{2: snapshot.FROM_START, 5: snapshot.OWN_L_INDEX,
                            10: snapshot.SHARED}[c["l_index"]] for c in spec.cells()]
        else:
            assert set(how) == {snapshot.SHARED}
        with_snap = map_frame(spec, run_cells(spec, strategy, spec.cells()))
        without = map_frame(spec, run_cells(spec, strategy, spec.cells(), snapshot=False))
        assert list(with_snap.columns) == list(without.columns)
        for col in with_snap.columns:
            a, b = with_snap[col].to_numpy(), without[col].to_numpy()
            if a.dtype.kind == "f":
                assert np.array_equal(a, b, equal_nan=True), (strategy, col)
            else:
                assert np.array_equal(a, b), (strategy, col)
        # the tissue acts after the shared prefix: it moves the figures of resumed cells
        soft, stiff = (with_snap[with_snap["tissue_scale"] == v] for v in (0.5, 3.0))
        assert not np.array_equal(soft["peak_force_N"].to_numpy(),
                                  stiff["peak_force_N"].to_numpy())


@pytest.mark.slow
def test_same_map_with_dask(tmp_path):
    pytest.importorskip("dask.distributed")
    spec = MapSpec(axes=(parse_axis("tissue_scale=0.5,3"),), strategies=("adjust",),
                   l_index=10.0)
    with Executor("local", 1) as ex:
        run_map(spec, tmp_path / "local", ex, chunk=1)
    with Executor("dask", 2) as ex:
        run_map(spec, tmp_path / "dask", ex, chunk=1)
    assert (tmp_path / "local/map.csv").read_text() == (tmp_path / "dask/map.csv").read_text()


def test_cli_map(tmp_path):
    res = CliRunner().invoke(cli, ["map", "--scenario", "free-bump", "--strategy", "none",
                                   "--vary", "velocity=0.1,0.4", "--l-index", "0.6",
                                   "--out-dir", str(tmp_path), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["cells"] == 2 and doc["safe_share"] == {"none": 0.5}
    assert (tmp_path / "map.pdf").exists()
    text = CliRunner().invoke(cli, ["map", "--scenario", "free-bump", "--strategy", "none",
                                    "--vary", "velocity=0.1,0.4", "--l-index", "0.6",
                                    "--out-dir", str(tmp_path)])
    assert "safe: none 50%" in text.stdout


@pytest.mark.parametrize("args,match", [
    (["--vary", "nope=1,2"], "unknown axis"),
    (["--vary", "velocity=0.1,0.2", "--vary", "l_index=1,2", "--vary", "k1=1,2",
      "--vary", "k2=1,2"], "1 to 3 axes"),
    (["--vary", "velocity=0.1,0.2", "--strategy", "brake"], "unknown strategy")])
def test_cli_map_bad_input(tmp_path, args, match):
    res = CliRunner().invoke(cli, ["map", *args, "--out-dir", str(tmp_path)])
    assert res.exit_code == 2 and match in res.output and "Traceback" not in res.output


def test_pipeline_map(tmp_path):
    """[map] in a pipeline file runs with the same caching as the rest."""
    import shutil
    from pathlib import Path

    from momsafe_cli.pipeline import runner
    from momsafe_cli.pipeline.spec import load_spec

    repo = Path(__file__).resolve().parents[1]
    root = tmp_path / "proj"
    shutil.copytree(repo / "data/raw/S01", root / "data/raw/S01")
    (root / "pipelines").mkdir()
    spec_file = root / "pipelines" / "m.toml"
    spec_file.write_text('[pipeline]\nname = "m"\n[criteria]\nl_index = 0.6\n'
                         '[simulate]\ncases = ["none"]\ntissue = "table1"\n'
                         '[map]\nscenario = "free-bump"\nstrategies = ["none"]\n'
                         'vary = { velocity = [0.1, 0.4] }\nchunk = 1\n'
                         '[report]\nenabled = false\n')
    out = root / "out"
    with Executor("local", 1) as ex:
        first = runner.run(load_spec(spec_file), out, ex)
        assert {it.id: it.status for it in first.items if it.stage.startswith("map")} == {
            "map/none/0000": "ran", "map/none/0001": "ran", "map-summary/map": "ran"}
        again = runner.run(load_spec(spec_file), out, ex)
    assert all(it.status == "reused" for it in again.items)
    frame = pd.read_csv(out / "map" / "map.csv")
    assert list(frame["safe"]) == [True, False]
