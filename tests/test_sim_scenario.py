"""The paper-clamp path (Table III) and its compiled evaluation."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from momsafe_cli.sim.scenario import (
    ScenarioConfig,
    Segment,
    compression_mm,
    desired,
    desired_from,
    paper_clamp,
)

SC = paper_clamp()
SEG = SC.segment_array()


def test_waypoints_and_contact_time():
    for t, p in ((0.0, (0.0, -0.370)), (1.0, (0.030, -0.298)), (2.0, (0.030, -0.298)),
                 (7.0, (0.150, 0.0)), (10.0, (0.150, 0.0)), (15.0, (0.2824, 0.0))):
        np.testing.assert_allclose(desired(t, SEG)[:2], p, atol=1e-12)
    assert SC.free_motion_end == pytest.approx(10.4)
    assert SC.motion_end == pytest.approx(10.5296)
    assert desired(10.2, SEG)[2] == pytest.approx(0.25)          # 250 mm/s in M-III
    for t in (0.0, 1.0, 3.0, 7.0):                                # quintic: rest to rest
        assert np.allclose(desired(t, SEG)[2:], 0.0, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.001, 19.999))
def test_velocity_is_the_derivative_of_position(t):
    h = 1e-7
    if any(abs(t - b) < 2 * h for b in (1.0, 3.0, 7.0, 10.0, SC.motion_end)):
        return
    xp = np.array(desired(t + h, SEG)[:2])
    xm = np.array(desired(t - h, SEG)[:2])
    np.testing.assert_allclose((xp - xm) / (2 * h), desired(t, SEG)[2:], atol=1e-6)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.05, 0.5), st.floats(0.2, 0.3))
def test_contact_time_follows_speed_and_surface(v, xs):
    sc = paper_clamp(approach_speed=v, surface_x=xs, duration=40.0)
    assert sc.free_motion_end == pytest.approx(10.0 + (xs - 0.150) / v)
    x = desired(sc.free_motion_end, sc.segment_array())[0]
    assert x == pytest.approx(xs, abs=1e-9)


def _desired_by_search(t, sc):
    """The path by definition: hold the first start, move along a segment, hold its end."""
    segs = sc.segments
    if t < segs[0].t0:
        return (*segs[0].start, 0.0, 0.0)
    for prev, s in zip((None, *segs[:-1]), segs):
        if t < s.t0:
            return (*prev.end, 0.0, 0.0)
        if t <= s.t1:
            T = s.t1 - s.t0
            tau = (t - s.t0) / T
            if s.profile == "quintic":
                sv = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
                ds = 30 * tau ** 2 * (1 - tau) ** 2 / T
            else:
                sv, ds = tau, 1.0 / T
            d = np.subtract(s.end, s.start)
            return (*(np.array(s.start) + sv * d), *(ds * d))
    return (*segs[-1].end, 0.0, 0.0)


def test_forward_search_follows_the_path():
    """desired_from with the index it returned (the loop's way) = the path by definition, also
    before the first segment, in the holds and after the last."""
    sc = ScenarioConfig("gaps", (Segment(0.5, 1.0, (0.0, -0.37), (0.03, -0.3), "quintic"),
                                 Segment(1.5, 2.0, (0.03, -0.3), (0.1, -0.2), "linear"),
                                 Segment(2.0, 2.5, (0.1, -0.2), (0.15, 0.0), "quintic")),
                        surface_x=0.3, duration=3.0)
    seg = sc.segment_array()
    i = 0
    for t in np.arange(0, 3001) * 1e-3:
        *got, i = desired_from(t, seg, i)
        np.testing.assert_allclose(got, _desired_by_search(t, sc), rtol=1e-12, atol=1e-12)
        assert tuple(got) == desired(t, seg)


def test_compression():
    assert compression_mm(0.2, 0.25) == 0.0
    assert compression_mm(0.2824, 0.25) == pytest.approx(32.4)
