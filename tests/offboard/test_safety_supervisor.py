"""The safety supervisor's decisions at their boundaries (quadinv_mav/offboard/safety.py):
each limit is strict (at the limit: fine, beyond it: act), measured from the start position,
and each reason names the figure and the limit. Pure, no clock but the caller's."""

from __future__ import annotations

import math

import pytest

from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.safety import OK, SafetySupervisor, Verdict

P = OffboardParams(telemetry_timeout_s=0.2, stale_land_after_s=1.0, geofence_radius_m=30.0,
                   max_altitude_m=20.0, max_tilt_deg=40.0)
HOME = (10.0, -5.0, -1.0)  # the start, NED: the limits are relative to it
HERE = (10.0, -5.0, -3.0)


def test_fresh_telemetry_within_every_limit_is_ok() -> None:
    s = SafetySupervisor(P, HOME)
    assert s.check(0.0, 0.0, HERE, 0.0) == OK == Verdict("ok", "")
    assert s.stale_since is None


def test_telemetry_exactly_at_the_timeout_is_still_fresh() -> None:
    s = SafetySupervisor(P, HOME)
    assert s.check(5.0, 0.2, HERE, 0.0) is OK
    v = s.check(5.0, 0.2 + 1e-9, HERE, 0.0)
    assert v == Verdict("hold", "telemetry stale (0.20 s > 0.2 s)")
    assert s.stale_since == 5.0


def test_no_position_at_all_is_stale_too() -> None:
    s = SafetySupervisor(P, HOME)
    assert s.check(3.0, 0.0, None, 0.0).action == "hold"


def test_the_hold_becomes_a_land_exactly_stale_land_after_s_later() -> None:
    s = SafetySupervisor(P, HOME)
    assert s.check(2.0, 0.3, HERE, 0.0).action == "hold"
    assert s.check(2.5, 0.8, HERE, 0.0).action == "hold"  # the timer runs from the first
    assert s.check(2.999, 1.299, HERE, 0.0).action == "hold"
    v = s.check(3.0, 1.3, HERE, 0.0)
    assert v == Verdict("land", "telemetry stale for 1.30 s (> 0.2 s, then 1 s on hold)")
    assert s.stale_since == 2.0


def test_fresh_telemetry_restarts_the_stale_timer() -> None:
    s = SafetySupervisor(P, HOME)
    s.check(2.0, 0.3, HERE, 0.0)
    assert s.check(2.9, 0.0, HERE, 0.0) is OK and s.stale_since is None
    assert s.check(3.1, 0.3, HERE, 0.0).action == "hold"
    assert s.check(4.0, 1.2, HERE, 0.0).action == "hold"  # 0.9 s since the new start
    assert s.check(4.125, 1.3, HERE, 0.0).action == "land"


@pytest.mark.parametrize(("dn", "de", "action"), [
    (30.0, 0.0, "ok"), (0.0, -30.0, "ok"), (18.0, 24.0, "ok"),  # exactly 30 m away
    (30.001, 0.0, "land"), (0.0, 30.001, "land"), (-18.1, -24.1, "land")])
def test_geofence_is_the_horizontal_distance_from_the_start(dn: float, de: float,
                                                            action: str) -> None:
    s = SafetySupervisor(P, HOME)
    v = s.check(0.0, 0.0, (HOME[0] + dn, HOME[1] + de, -50.0 + 30.0), 0.0)
    assert v.action == action
    if action == "land":
        assert v.reason == (f"geofence: {math.hypot(dn, de):.1f} m from the start (> 30 m)")


@pytest.mark.parametrize(("height", "action"), [(20.0, "ok"), (20.001, "land"),
                                                (-5.0, "ok")])
def test_altitude_is_the_height_above_the_start(height: float, action: str) -> None:
    s = SafetySupervisor(P, HOME)
    v = s.check(0.0, 0.0, (HOME[0], HOME[1], HOME[2] - height), 0.0)
    assert v.action == action
    if action == "land":
        assert v.reason == "altitude limit: 20.0 m above the start (> 20 m)"


@pytest.mark.parametrize(("tilt_deg", "action"), [(40.0, "ok"), (40.01, "land"), (0.0, "ok")])
def test_tilt_beyond_the_limit_lands(tilt_deg: float, action: str) -> None:
    s = SafetySupervisor(P, HOME)
    v = s.check(0.0, 0.0, HERE, math.radians(tilt_deg))
    assert v.action == action
    if action == "land":
        assert v.reason == "tilt 40 deg (> 40 deg)"


def test_the_geofence_is_checked_before_altitude_and_tilt() -> None:
    s = SafetySupervisor(P, HOME)
    v = s.check(0.0, 0.0, (HOME[0] + 40.0, HOME[1], HOME[2] - 25.0), math.radians(60))
    assert v.reason.startswith("geofence")
    v = s.check(0.0, 0.0, (HOME[0], HOME[1], HOME[2] - 25.0), math.radians(60))
    assert v.reason.startswith("altitude")
