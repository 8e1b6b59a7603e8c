"""The figure-eight and waypoint-spline missions fly in lockstep on the SIH quadx."""

from __future__ import annotations

import math

import pytest
from offboard_sim import fly_lockstep, mission

pytestmark = [pytest.mark.io, pytest.mark.slow]


@pytest.mark.parametrize(("name", "bound_m"), [
    # measured (2026-12-18, ideal estimate): figure_eight 0.0020 m, waypoints 0.0029 m (3D RMS);
    # bounds 3x those
    ("figure_eight", 0.006), ("waypoints", 0.009),
])
async def test_curved_missions_track_their_feed_forward(name: str, bound_m: float) -> None:
    f = await fly_lockstep("sih_quadx", mission(name))
    r = f.result
    assert r.mission_completed and r.landed and r.disarmed and not r.failsafe
    assert math.sqrt(sum(v * v for v in r.rms_pos_err_m)) <= bound_m, r.rms_pos_err_m
