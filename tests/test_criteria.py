"""Energy -> momentum criterion (docs/model.md §2)."""

import pytest

from momsafe_cli.criteria import ISO_TS_15066_BODY_MODEL, criteria, momentum_index, region_energy
from momsafe_cli.errors import ParameterError


def test_model_md_check_upper_arm_transient():
    rec = criteria(region="upper_arm_elbow", contact="transient", velocity=0.25)
    assert rec["E_index_J"] == pytest.approx(1.5, abs=1e-12)
    assert rec["L_index_Ns"] == pytest.approx(12.0, abs=1e-12)
    assert set(rec) == {"E_index_J", "v_c_m_s", "L_index_Ns", "source"}


def test_quasi_static_is_a_quarter():
    assert region_energy("chest", "quasi-static") == pytest.approx(
        region_energy("chest", "transient") / 4)


def test_consistent_with_reduced_mass():
    """2E/v = μ v for E = ½ μ v²."""
    mu, v = 3.0, 0.4
    assert momentum_index(0.5 * mu * v * v, v) == pytest.approx(mu * v)


def test_energy_given():
    assert criteria(energy=1.25, velocity=0.25)["L_index_Ns"] == pytest.approx(10.0)


@pytest.mark.parametrize("region", ["skull_forehead", "face"])
def test_non_permissible_transient(region):
    with pytest.raises(ParameterError, match="not permissible"):
        region_energy(region, "transient")
    assert region_energy(region, "quasi-static") > 0


def test_unknown_region_lists_valid():
    with pytest.raises(ParameterError) as exc:
        region_energy("elbow")
    for name in ISO_TS_15066_BODY_MODEL:
        assert name in str(exc.value)


@pytest.mark.parametrize("e,v", [(0.0, 0.25), (-1.0, 0.25), (1.0, 0.0), (1.0, -0.1),
                                 (float("nan"), 0.25)])
def test_bad_values(e, v):
    with pytest.raises(ParameterError):
        momentum_index(e, v)


def test_exactly_one_source():
    with pytest.raises(ParameterError):
        criteria()
    with pytest.raises(ParameterError):
        criteria(energy=1.0, region="chest")
