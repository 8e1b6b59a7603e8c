"""The checks a commanded trajectory passes before it is flown (offboard/flight.py): the
fence and the speed checks use a few points per piece; dense sampling never finds worse."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from quadinv_mav.control.mission import mission_from_mapping
from quadinv_mav.offboard.flight import _accel_peak_times, _fence_points

_coord = st.floats(-40.0, 40.0)
_move = st.fixed_dictionaries({
    "to_position_ned_m": st.tuples(_coord, _coord, st.floats(-30.0, -1.0)).map(list),
    "duration_s": st.floats(0.5, 20.0)})
_circle = st.fixed_dictionaries({
    "circle_radius_m": st.floats(0.5, 20.0), "speed_m_s": st.floats(0.2, 8.0),
    "turns": st.floats(0.1, 3.0), "ramp_s": st.floats(0.2, 5.0)})
_missions = st.lists(st.one_of(_move, _circle, st.fixed_dictionaries(
    {"hover_s": st.floats(0.1, 5.0)})), min_size=1, max_size=5)


def _tilt(a, g=9.81):  # type: ignore[no-untyped-def]
    return math.atan2(math.hypot(a[0], a[1]), a[2] + g)


@settings(max_examples=200, deadline=None)
@given(_missions, st.tuples(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0)))
def test_a_few_points_per_piece_bound_the_whole_trajectory(segments, center_xy) -> None:
    traj = mission_from_mapping({"mission": {"name": "p", "segment": segments}}).trajectory(
        (0.0, 0.0, -2.0), 0.0)
    center = (center_xy[0], center_xy[1], 0.0)  # NWU
    pts = _fence_points(traj, center)
    far = max(math.hypot(p[0] - center[0], p[1] - center[1]) for p in pts)
    high = max(p[2] for p in pts)
    tilt = max(_tilt(traj.reference_at(t).acc_nwu_m_s2) for t in _accel_peak_times(traj))
    n = max(200, int(traj.duration_s * 100))
    for i in range(n + 1):
        ref = traj.reference_at(traj.duration_s * i / n)
        p = ref.pos_nwu_m
        assert math.hypot(p[0] - center[0], p[1] - center[1]) <= far + 1e-6
        assert p[2] <= high + 1e-6
        # straight pieces: exact peaks; circle ramps: 24 samples each, within 2 %
        assert _tilt(ref.acc_nwu_m_s2) <= tilt * 1.02 + 1e-9


def test_an_hour_long_trajectory_is_checked_at_a_handful_of_points() -> None:
    traj = mission_from_mapping({"mission": {"name": "long", "segment": [
        {"to_position_ned_m": [10.0, 0.0, -5.0], "duration_s": 3600.0},
        {"circle_radius_m": 5.0, "speed_m_s": 1.0, "turns": 100.0}]}}).trajectory(
        (0.0, 0.0, -2.0), 0.0)
    assert traj.duration_s > 6000
    assert len(_fence_points(traj, (0.0, 0.0, 0.0))) == 4  # was 10 per second: 60 000
    assert len(_accel_peak_times(traj)) == 2 + 2 * 25 + 1
