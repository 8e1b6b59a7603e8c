"""The emulated PX4 rate loop (no network): step response and bandwidth per vehicle."""

from __future__ import annotations

import pytest

from sim_bridge.rate_step import closed_loop_bandwidth, step_response


def test_sih_quadx_roll_rate_step_is_tracked_like_px4s_rate_loop() -> None:
    r = step_response("sih_quadx", 0.5)
    # PX4 SIH: MC_ROLLRATE_P 0.15 / D 0.003 with 50 ms motors -> tau 60-100 ms, little overshoot
    assert 0.06 <= r.tau_s <= 0.11
    assert r.overshoot < 0.15
    assert r.rate_rad_s[-1] == pytest.approx(0.5, rel=0.05)


def test_sih_quadx_rate_loop_bandwidth_is_px4_like() -> None:
    assert 12.0 <= closed_loop_bandwidth("sih_quadx", 0.5) <= 22.0


def test_paper_vehicle_rate_loop_is_fast_and_well_damped() -> None:
    r = step_response("paper", 0.01)
    assert r.tau_s <= 0.03
    assert r.overshoot < 0.05
    assert r.rate_rad_s[-1] == pytest.approx(0.01, rel=0.02)


def test_large_rate_step_on_paper_vehicle_is_limited_by_motor_saturation() -> None:
    # at hover each rotor gives 0.245 of its maximum: a 0.5 rad/s step saturates the mixer
    r = step_response("paper", 0.5)
    assert r.tau_s > 0.2
    assert max(r.rate_rad_s) <= 0.5 * 1.05
