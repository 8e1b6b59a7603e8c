"""Min-jerk profile (paper eqs 62-69) and the piecewise trajectory built from it."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from quadinv_mav.control import minjerk
from quadinv_mav.control.trajectory import Piece, Trajectory, TrajectoryError, goto_trajectory


def test_eq69_zero_to_ten_metres_in_ten_seconds():
    a3, a4, a5 = minjerk.coefficients(0.0, 10.0, 10.0)
    assert (a3, a4, a5) == pytest.approx((0.1, -0.015, 0.0006), rel=1e-12)
    for t in (0.0, 2.5, 5.0, 7.5, 10.0):
        x = minjerk.evaluate(0.0, a3, a4, a5, t)[0]
        assert x == pytest.approx(0.1 * t**3 - 0.015 * t**4 + 0.0006 * t**5, abs=1e-12)


@given(st.floats(-100, 100), st.floats(-100, 100), st.floats(0.1, 100))
def test_rest_to_rest_boundary_conditions(x0, xf, tf):
    a3, a4, a5 = minjerk.coefficients(x0, xf, tf)
    start = minjerk.evaluate(x0, a3, a4, a5, 0.0)
    end = minjerk.evaluate(x0, a3, a4, a5, tf)
    scale = 1.0 + abs(xf - x0)
    assert start[0] == pytest.approx(x0, abs=1e-9 * scale)
    assert start[1] == 0.0 and start[2] == 0.0
    assert end[0] == pytest.approx(xf, abs=1e-9 * scale)
    assert abs(end[1]) <= 1e-9 * scale / tf and abs(end[2]) <= 1e-9 * scale / tf**2


@given(st.floats(-50, 50), st.floats(0.5, 30), st.floats(0.0, 1.0))
def test_derivatives_match_finite_differences(xf, tf, frac):
    a = minjerk.coefficients(0.0, xf, tf)
    t = frac * tf
    h = 1e-5 * tf
    for k in range(4):
        lo = minjerk.evaluate(0.0, *a, t - h)[k]
        hi = minjerk.evaluate(0.0, *a, t + h)[k]
        d = minjerk.evaluate(0.0, *a, t)[k + 1]
        assert (hi - lo) / (2 * h) == pytest.approx(d, rel=1e-4, abs=1e-6 * (1 + abs(xf)))


def test_peak_speed_is_15_over_8_of_the_mean():
    a = minjerk.coefficients(0.0, 20.0, 20.0)
    assert minjerk.evaluate(0.0, *a, 10.0)[1] == pytest.approx(1.875 * 20.0 / 20.0)


def test_multi_segment_trajectory_is_continuous_and_holds_the_end():
    tr = Trajectory([
        Piece("up", 0.0, 4.0, (0.0, 0.0, 0.0), (0.0, 0.0, 3.0), 0.0, 0.0),
        Piece("east", 4.0, 5.0, (0.0, 0.0, 3.0), (0.0, -4.0, 3.0), 0.0, 1.0),
    ])
    assert tr.duration_s == 9.0
    assert tr.phases == ("up", "east")
    assert tr.phase_at(4.5) == "east"
    before, after = tr.reference_at(4.0 - 1e-9), tr.reference_at(4.0 + 1e-9)
    assert before.pos_nwu_m == pytest.approx(after.pos_nwu_m, abs=1e-6)
    end = tr.reference_at(100.0)
    assert end.pos_nwu_m == pytest.approx((0.0, -4.0, 3.0))
    assert end.vel_nwu_m_s == (0.0, 0.0, 0.0) and end.psi_rad == pytest.approx(1.0)
    mid = tr.reference_at(6.5)
    assert mid.vel_nwu_m_s[1] == pytest.approx(-1.875 * 4.0 / 5.0)
    assert mid.psi_dot_rad_s > 0.0


def test_goto_from_speed_uses_distance_and_ned_to_nwu():
    tr = goto_trajectory((0.0, 0.0, -2.0), (3.0, 4.0, -2.0), speed_m_s=1.0, start_yaw_rad=0.5)
    assert tr.duration_s == pytest.approx(5.0)
    assert tr.start_nwu_m == (0.0, -0.0, 2.0)
    assert tr.end_nwu_m == (3.0, -4.0, 2.0)
    assert tr.reference_at(10.0).psi_rad == pytest.approx(0.5)


def test_goto_takes_the_short_way_round_in_yaw():
    tr = goto_trajectory((0, 0, 0), (1, 0, 0), duration_s=2.0, start_yaw_rad=math.radians(170),
                         yaw_rad=math.radians(-170))
    assert tr.pieces[0].psi1_rad == pytest.approx(math.radians(190))
    assert tr.reference_at(5.0).psi_rad == pytest.approx(math.radians(-170))


@pytest.mark.parametrize("kwargs", [
    {"speed_m_s": 0.0}, {"speed_m_s": -1.0}, {"duration_s": 0.0},
    {"duration_s": float("nan")}, {}, {"speed_m_s": 1.0, "duration_s": 1.0},
])
def test_goto_rejects_bad_speed_or_duration(kwargs):
    with pytest.raises(TrajectoryError):
        goto_trajectory((0, 0, 0), (1, 0, 0), **kwargs)


def test_goto_rejects_non_finite_target():
    with pytest.raises(TrajectoryError, match="target_ned_m"):
        goto_trajectory((0, 0, 0), (1, float("inf"), 0), speed_m_s=1.0)
