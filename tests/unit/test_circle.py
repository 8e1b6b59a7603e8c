"""Circle pieces: smooth start and stop, exact derivatives up to snap, cruise speed, direction."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadinv_mav.control.trajectory import Trajectory, TrajectoryError, circle_piece


def _traj(speed=3.0, turns=2.0, ramp=3.0, clockwise=False, radius=2.5):
    return Trajectory([circle_piece("c", 0.0, (1.0, 2.0, 3.0), 0.4, radius, speed, turns, ramp,
                                    clockwise)])


def test_circle_starts_and_ends_at_rest_at_the_start_point_after_whole_turns():
    tr = _traj()
    for t in (0.0, tr.duration_s):
        r = tr.reference_at(t)
        assert r.pos_nwu_m == pytest.approx((1.0, 2.0, 3.0), abs=1e-9)
        assert r.vel_nwu_m_s == pytest.approx((0, 0, 0), abs=1e-9)
        assert r.acc_nwu_m_s2 == pytest.approx((0, 0, 0), abs=1e-9)
    assert tr.reference_at(1.0).psi_rad == pytest.approx(0.4)


def test_cruise_speed_and_radius():
    tr = _traj(speed=4.5)
    r = tr.reference_at(tr.duration_s / 2)
    assert math.hypot(*r.vel_nwu_m_s[:2]) == pytest.approx(4.5)
    assert math.dist(r.pos_nwu_m[:2], (1.0 - 2.5, 2.0)) == pytest.approx(2.5)
    assert math.hypot(*r.acc_nwu_m_s2[:2]) == pytest.approx(4.5**2 / 2.5)  # centripetal


def test_counter_clockwise_by_default_seen_from_above():
    # NWU is z up: counter-clockwise from the north point heads west (+y)
    assert _traj().reference_at(1.0).vel_nwu_m_s[1] > 0.0
    assert _traj(clockwise=True).reference_at(1.0).vel_nwu_m_s[1] < 0.0


@settings(max_examples=60, deadline=None)
@given(st.floats(0.5, 8.0), st.floats(0.3, 3.0), st.floats(0.5, 4.0), st.floats(0.0, 1.0),
       st.booleans())
def test_derivatives_match_finite_differences(speed, turns, ramp, frac, cw):
    tr = _traj(speed, turns, ramp, cw)
    h = 1e-5
    t = h + frac * (tr.duration_s - 2 * h)

    def d(r):
        return (r.pos_nwu_m, r.vel_nwu_m_s, r.acc_nwu_m_s2, r.jerk_nwu_m_s3, r.snap_nwu_m_s4)

    lo, mid, hi = d(tr.reference_at(t - h)), d(tr.reference_at(t)), d(tr.reference_at(t + h))
    for k in range(4):
        for i in range(2):
            num = (hi[k][i] - lo[k][i]) / (2 * h)
            assert num == pytest.approx(mid[k + 1][i], rel=1e-4, abs=1e-4 * (1 + speed) ** 2)


def test_bad_circle_is_refused():
    with pytest.raises(TrajectoryError):
        circle_piece("c", 0.0, (0, 0, 0), 0.0, 0.0, 1.0, 1.0, 1.0, False)
