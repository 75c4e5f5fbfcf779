"""Pipeline file validation, cache decisions and executors."""

import os
import time
from pathlib import Path

import pytest

from momsafe_cli.errors import ConfigError
from momsafe_cli.pipeline.cache import Cache
from momsafe_cli.pipeline.executor import Executor
from momsafe_cli.pipeline.spec import load_spec
from momsafe_cli.sim.config import CASES

REPO = Path(__file__).resolve().parents[1]


def _write(tmp_path, text, name="study.toml"):
    folder = tmp_path / "pipelines"
    folder.mkdir(exist_ok=True)
    path = folder / name
    path.write_text(text)
    return path


def test_minimal_spec_defaults(tmp_path):
    spec = load_spec(_write(tmp_path, "[pipeline]\nname = 'x'\n"))
    assert spec.root == tmp_path.resolve()
    assert spec.raw == (tmp_path / "data/raw").resolve()
    assert spec.cases == tuple(CASES)   # every case, bounded included
    assert spec.criteria["body_region"] == "upper_arm_elbow"
    assert spec.report_path(tmp_path / "out") == (tmp_path / "out/x.pdf").resolve()
    assert not spec.has_sweep and spec.sweep_points() == []


def test_sweep_points_are_a_product(tmp_path):
    spec = load_spec(_write(tmp_path, """
[sweep]
l_index_Ns = [5, 10]
v_c_m_s = { start = 0.1, stop = 0.3, num = 3 }
monte_carlo = { samples = 2, seed = 4 }
"""))
    points = spec.sweep_points()
    assert len(points) == 2 * 3 * 2
    assert points[0] == {"l_index_Ns": 5.0, "v_c_m_s": 0.1, "mc": 0}
    assert points[-1]["v_c_m_s"] == pytest.approx(0.3)


@pytest.mark.parametrize("text, needle", [
    ("[fit]\nmodle = 'ode'\n", "unknown key 'modle' in [fit]"),
    ("[fit]\nmodel = 'spline'\n", "[fit] model must be one of ode, closed-form"),
    ("[criteria]\nenergy_J = -1\n", "[criteria] energy_J must be a positive number"),
    ("[criteria]\nenergy_J = 1\nbody_region = 'face'\n", "takes one of"),
    ("[simulate]\ncases = ['adjust', 'brake']\n", "[simulate] cases entries must be one of"),
    ("[sweep]\nv_c_m_s = { start = 0.1, stop = 0.3 }\n", "missing num"),
    ("[report]\noutput = 'r.png'\n", "ending in .pdf"),
    ("[sweep]\nl_index_Ns = { start = 1, stop = 9, num = 5000 }\n"
     "v_c_m_s = { start = 0.1, stop = 0.3, num = 5000 }\n", "25,000,000 points per subject"),
    ("[fit\nmodel = 'ode'\n", "invalid TOML"),
    ("[extras]\n", "unknown key 'extras' in [top level]"),
    ("[criteria]\nbody_region = 'elbow'\n", "[criteria] unknown body region 'elbow'"),
    ("[criteria]\nbody_region = 'face'\n", "not permissible"),
    ("[simulate]\ndt_s = 0.5\n", "too large for stability"),
    ("[sweep]\ngains = { gc = [100, 5000] }\n", "use dt_s <= 4e-05"),
    ("[fit]\nmodel = 'closed-form'\n", "cannot feed the simulation"),
    ("[report]\noutput = 'data/raw/r.pdf'\n", "under data/raw"),
])
def test_malformed_spec_is_named(tmp_path, text, needle):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_spec(path)
    message = str(info.value)
    assert str(path) in message and needle in message


def test_toml_error_has_line_and_column(tmp_path):
    with pytest.raises(ConfigError, match=r"line 2, column \d+"):
        load_spec(_write(tmp_path, "[fit]\nmodel = \n"))


def test_shipped_pipelines_are_valid():
    files = sorted((REPO / "pipelines").glob("*.toml"))
    assert files, "no pipeline files shipped"
    for path in files:
        load_spec(path)


def test_cache_hit_miss_and_reasons(tmp_path):
    cache = Cache(tmp_path)
    out = tmp_path / "a.json"
    inputs, options = {"raw/x.csv": "h1"}, {"model": "ode"}
    assert cache.decide("fit", "S01", inputs, options, [out]).reason == "no previous run"
    out.write_text("{}")
    cache.record("fit", "S01", inputs, options, [out])
    assert not cache.decide("fit", "S01", inputs, options, [out]).run
    forced = cache.decide("fit", "S01", inputs, options, [out], force=True)
    assert forced.reason.startswith("forced")
    assert cache.decide("fit", "S01", {"raw/x.csv": "h2"}, options, [out]).reason == \
        "input raw/x.csv changed"
    assert "option model changed ('ode' -> 'closed-form')" == \
        cache.decide("fit", "S01", inputs, {"model": "closed-form"}, [out]).reason
    out.unlink()
    assert cache.decide("fit", "S01", inputs, options, [out]).reason == "output a.json missing"
    out.write_text('{"edited": 1}')
    os.utime(out, ns=(time.time_ns(), time.time_ns() + 10**9))
    assert "changed since it was written" in cache.decide("fit", "S01", inputs, options,
                                                         [out]).reason


def _square(x):
    if x == 3:
        raise ValueError("three is bad")
    return x * x


@pytest.mark.parametrize("workers", [1, 2])
def test_local_executor_isolates_failures_and_keeps_order(workers):
    with Executor("local", workers) as ex:
        outcomes = ex.map(_square, [(i,) for i in range(6)])
    assert [o.value for o in outcomes if o.ok] == [0, 1, 4, 16, 25]
    assert outcomes[3].error == "ValueError: three is bad"


def test_executor_rejects_bad_options():
    with pytest.raises(ConfigError):
        Executor("spark")
    with pytest.raises(ConfigError):
        Executor("local", 0)
    with pytest.raises(ConfigError):
        Executor("local", 1, scheduler="tcp://127.0.0.1:1")
