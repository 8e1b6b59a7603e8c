"""Low battery (PX4 SITL's battery_simulator, COM_LOW_BAT_ACT) and geofence (GF_ACTION,
GF_MAX_HOR_DIST, GF_MAX_VER_DIST) failsafes over pymavlink in lockstep."""

from __future__ import annotations

import pytest
from test_failsafe_links import airborne, mode

pytestmark = pytest.mark.io

DRAIN = 20.0  # SIM_BAT_DRAIN for these tests: full to empty in 20 s of armed time


def drained(*extra: tuple[str, float]) -> tuple[tuple[str, float], ...]:
    return (("SIM_BAT_DRAIN", DRAIN), ("SIM_BAT_MIN_PCT", 0.0), *extra)


async def test_stock_sitl_battery_never_runs_low() -> None:
    f = await airborne(("SIM_BAT_DRAIN", 5.0))  # SIM_BAT_MIN_PCT 50: the floor
    try:
        await f.step(250 * 8)
        assert f.sim.battery()[2] == 50 and mode(f) == "OFFBOARD"
        assert f.client.last["SYS_STATUS"].battery_remaining == 50
    finally:
        await f.close()


async def test_low_battery_warns_then_com_low_bat_act_lands_at_critical() -> None:
    f = await airborne(*drained(("COM_LOW_BAT_ACT", 2), ("COM_FAIL_ACT_T", 0.0)))
    try:
        t_arm = f.sim.autopilot.commander.arm_time_s
        t_low = await f.until(lambda: "Low battery level, return advised" in f.texts(), DRAIN)
        assert t_low - t_arm == pytest.approx(DRAIN * (1 - 0.15), abs=0.02)  # BAT_LOW_THR
        assert mode(f) == "OFFBOARD"  # a warning only
        t_land = await f.until(lambda: mode(f) == "LAND", DRAIN)
        assert t_land - t_arm == pytest.approx(DRAIN * (1 - 0.07), abs=0.02)  # BAT_CRIT_THR
        assert "Failsafe activated" in f.texts()
        assert f.sim.autopilot.commander.failsafe == "Critical battery"
    finally:
        await f.close()


async def test_com_low_bat_act_warning_only_keeps_flying() -> None:
    f = await airborne(*drained(("COM_LOW_BAT_ACT", 0)))
    try:
        await f.until(lambda: "Emergency battery level, land immediately" in f.texts(), DRAIN)
        assert "Critical battery level, land now" in f.texts()
        assert mode(f) == "OFFBOARD" and "Failsafe activated" not in f.texts()
    finally:
        await f.close()


async def test_low_battery_return_waits_com_fail_act_t_in_hold() -> None:
    f = await airborne(*drained(("COM_LOW_BAT_ACT", 1), ("COM_FAIL_ACT_T", 2.0)))
    try:
        t_hold = await f.until(lambda: mode(f) == "HOLD", DRAIN)
        assert "Failsafe activated: entering Hold for 2 seconds" in f.texts()
        t_rtl = await f.until(lambda: mode(f) == "RTL", 5.0)
        assert t_rtl - t_hold == pytest.approx(2.0, abs=0.01)
    finally:
        await f.close()


@pytest.mark.parametrize("limit_m", [5.0, 8.0])
async def test_geofence_distance_breach_holds(limit_m: float) -> None:
    f = await airborne(("GF_MAX_HOR_DIST", limit_m))  # GF_ACTION 2 (Hold), the default
    try:
        target = (limit_m + 5.0, 0.0, -2.0)
        await f.until(lambda: mode(f) == "HOLD", 20.0, pos=target)
        x = f.sim.truth.position_ned_m[0]
        assert limit_m < x < limit_m + 0.2  # at the fence, not at the target
        assert f"Maximum distance from home reached ({limit_m:.5f})" in f.texts()
        assert "Failsafe activated" in f.texts()
        assert f.sim.autopilot.commander.failsafe == "Geofence breached"
        assert await f.command(176, 1, 6, 0) == 0  # the user may switch away (mode switch)
        assert mode(f) == "OFFBOARD"
    finally:
        await f.close()


async def test_geofence_altitude_breach_takes_gf_action_land() -> None:
    f = await airborne(("GF_MAX_VER_DIST", 4.0), ("GF_ACTION", 5), ("COM_FAIL_ACT_T", 0.0))
    try:
        await f.until(lambda: mode(f) == "LAND", 20.0, pos=(0.0, 0.0, -8.0))
        assert 4.0 < -f.sim.truth.position_ned_m[2] < 4.3
        assert "Maximum altitude above home reached (4.00000)" in f.texts()
    finally:
        await f.close()


async def test_geofence_off_by_default() -> None:
    f = await airborne()
    try:
        await f.until(lambda: f.sim.truth.position_ned_m[0] > 30.0, 30.0, pos=(40.0, 0.0, -2.0))
        assert mode(f) == "OFFBOARD"
    finally:
        await f.close()
