"""Property: whatever a pipeline file holds, loading it gives a spec or a ConfigError naming the
file — never another exception."""

import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from momsafe_cli.errors import ConfigError
from momsafe_cli.pipeline.spec import PipelineSpec, load_spec

SECTIONS = {
    "pipeline": ["name", "description", "nme"],
    "data": ["raw", "subjects", "root"],
    "fit": ["model", "bootstrap", "seed", "method"],
    "criteria": ["body_region", "energy_J", "l_index_Ns", "contact", "velocity_m_s"],
    "simulate": ["scenario", "cases", "tissue", "dt_s", "strategy"],
    "sweep": ["l_index_Ns", "v_c_m_s", "monte_carlo", "gains", "tissue", "chunk"],
    "report": ["output", "enabled"],
    "extra": ["x"],
}

scalars = st.one_of(
    st.integers(-5, 5000), st.floats(allow_nan=False, allow_infinity=False, width=32),
    st.booleans(), st.sampled_from(["ode", "closed-form", "upper_arm_elbow", "face", "adjust",
                                    "none", "fit", "table1", "r.pdf", "*", "", "S0?"]),
    st.text(max_size=8))
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4),
    st.dictionaries(st.sampled_from(["start", "stop", "num", "samples", "seed", "Kp", "c2",
                                     "q"]), inner, max_size=4)), max_leaves=8)


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"


documents = st.dictionaries(
    st.sampled_from(sorted(SECTIONS)),
    st.dictionaries(st.sampled_from(sorted({k for ks in SECTIONS.values() for k in ks})),
                    values, max_size=4),
    max_size=5)


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(doc=documents, garbage=st.one_of(st.just(""), st.text(max_size=20)))
def test_any_pipeline_file_loads_or_raises_config_error(tmp_path, doc, garbage):
    text = "".join(f"[{section}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in table.items())
                   for section, table in doc.items()) + garbage
    path = tmp_path / "pipelines" / "p.toml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(text, encoding="utf-8")
    try:
        spec = load_spec(path)
    except ConfigError as exc:
        assert str(path) in str(exc)
    else:
        assert isinstance(spec, PipelineSpec)
        spec.sweep_points()  # a valid spec also expands its sweep
