"""Figure-eight and waypoint-spline pieces: positions, derivatives to snap, ends at rest."""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from quadinv_mav.config.spec import ConfigError
from quadinv_mav.control.mission import load_mission, mission_from_mapping, mission_path
from quadinv_mav.control.paths import (
    figure_eight,
    minimum_jerk_spline,
    waypoint_durations_s,
)


def _num_diff(f, tau: float, h: float = 1e-5) -> tuple[float, float, float]:  # type: ignore[no-untyped-def]
    a, b = f(tau + h), f(tau - h)
    return tuple((x - y) / (2 * h) for x, y in zip(a, b, strict=True))  # type: ignore[return-value]


EIGHT, EIGHT_S = figure_eight((1.0, 2.0, 3.0), 6.0, 3.0, 3.0, 2.0, 3.0)


@settings(max_examples=200)
@given(st.floats(min_value=0.01, max_value=EIGHT_S - 0.01))
def test_figure_eight_derivatives_are_those_of_its_position(tau: float) -> None:
    # the phase ramp's snap jumps where the ramps meet the cruise (as the circle's): the jerk
    # is continuous there, its derivative is not
    assume(min(abs(tau - 3.0), abs(tau - (EIGHT_S - 3.0))) > 1e-3)
    s = EIGHT.sample(tau, EIGHT_S)
    for k in range(4):  # velocity .. snap: each the time derivative of the one before
        d = _num_diff(lambda t, k=k: EIGHT.sample(t, EIGHT_S)[k], tau)
        assert d == pytest.approx(s[k + 1], abs=2e-4 * (1 + 10 ** k))


def test_figure_eight_starts_and_ends_at_rest_on_its_centre() -> None:
    for tau in (0.0, EIGHT_S):
        p, v, a, j, _ = EIGHT.sample(tau, EIGHT_S)
        assert p == pytest.approx((1.0, 2.0, 3.0), abs=1e-9)
        assert max(map(abs, (*v, *a, *j))) < 1e-9


def test_figure_eight_peaks_at_the_requested_speed_and_spans_its_size() -> None:
    samples = [EIGHT.sample(EIGHT_S * i / 4000, EIGHT_S) for i in range(4001)]
    speeds = [math.hypot(s[1][0], s[1][1]) for s in samples]
    assert max(speeds) == pytest.approx(3.0, rel=1e-3)
    xs = [s[0][0] - 1.0 for s in samples]
    ys = [s[0][1] - 2.0 for s in samples]
    assert (min(xs), max(xs)) == pytest.approx((-3.0, 3.0), abs=1e-3)
    assert (min(ys), max(ys)) == pytest.approx((-1.5, 1.5), abs=1e-3)
    assert all(s[0][2] == 3.0 for s in samples)  # horizontal


PTS = [(0.0, 0.0, 3.0), (4.0, 0.0, 3.0), (4.0, -4.0, 4.0), (0.0, -4.0, 5.0), (0.0, 0.0, 3.0)]
DURS = waypoint_durations_s(PTS, 2.0, 1.0)
SPLINE = minimum_jerk_spline(PTS, DURS)


def test_spline_passes_through_every_waypoint_and_stops_at_both_ends() -> None:
    for seg, d, p0, p1 in zip(SPLINE, DURS, PTS, PTS[1:], strict=False):
        assert seg.sample(0.0, d)[0] == pytest.approx(p0, abs=1e-9)
        assert seg.sample(d, d)[0] == pytest.approx(p1, abs=1e-9)
    for seg, tau in ((SPLINE[0], 0.0), (SPLINE[-1], DURS[-1])):
        _, v, a, _, _ = seg.sample(tau, DURS[0])
        assert max(map(abs, (*v, *a))) < 1e-9


def test_spline_is_smooth_up_to_snap_at_the_waypoints() -> None:
    for i in range(len(SPLINE) - 1):
        end = SPLINE[i].sample(DURS[i], DURS[i])
        start = SPLINE[i + 1].sample(0.0, DURS[i + 1])
        for k in range(1, 5):
            assert end[k] == pytest.approx(start[k], abs=1e-7), (i, k)


def test_waypoint_times_follow_the_mean_speed_with_slower_first_and_last_legs() -> None:
    durs = waypoint_durations_s(PTS, 2.0, 1.0)
    assert durs == pytest.approx([1.5 * 4.0 / 2.0, math.sqrt(17) / 2.0, math.sqrt(17) / 2.0,
                                  1.5 * math.sqrt(20) / 2.0])


def test_figure_eight_and_waypoint_missions_build_their_trajectories() -> None:
    eight = load_mission(mission_path("figure_eight")).trajectory((0.0, 0.0, 0.0), 0.0)
    assert eight.phases == ("move0", "hover1", "eight2", "hover3", "land4")
    wp = load_mission(mission_path("waypoints")).trajectory((0.0, 0.0, 0.0), 0.0)
    assert wp.phases[1:6] == tuple(f"waypoints1.{k}" for k in range(5))
    # the spline's pieces follow each other in time and reach each waypoint (NWU: y, z flip)
    piece = wp.pieces[3]
    r = wp.reference_at(piece.t1_s - 1e-12)
    assert r.pos_nwu_m == pytest.approx((0.0, -4.0, 5.0), abs=1e-6)
    assert wp.pieces[4].t0_s == piece.t1_s


@pytest.mark.parametrize(("segment", "why"), [
    ({"waypoints_ned_m": [], "speed_m_s": 1.0}, "expected 1 to 200 points"),
    ({"waypoints_ned_m": [[0.0, 0.0, -1.0]] * 201, "speed_m_s": 1.0}, "expected 1 to 200"),
    ({"waypoints_ned_m": [[0.0, 0.0]], "speed_m_s": 1.0}, "waypoints_ned_m"),
    ({"waypoints_ned_m": [[0.0, 0.0, 1e9]], "speed_m_s": 1.0}, "waypoints_ned_m"),
    ({"figure_eight_length_m": 6.0, "speed_m_s": 3.0}, "width_m"),
    ({"figure_eight_length_m": 6.0, "width_m": 3.0, "speed_m_s": 0.0}, "speed_m_s"),
    ({"figure_eight_length_m": 6.0, "circle_radius_m": 2.0}, "exactly one of"),
])
def test_bad_figure_eight_or_waypoints_segments_are_refused(segment: dict, why: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(ConfigError, match=why):
        mission_from_mapping({"mission": {"name": "x", "segment": [segment]}})
