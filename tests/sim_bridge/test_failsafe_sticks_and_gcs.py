"""PX4's ground-station link and stick takeover, over pymavlink in lockstep (docs/SIM_BRIDGE.md,
"Failsafes: PX4's rules"): only a MAV_TYPE_GCS heartbeat is the data link, NAV_DLL_ACT > 0
refuses arming without one, and moving sticks (MANUAL_CONTROL) in an auto mode or offboard
switch to Position ("Pilot took over using sticks"), also during a failsafe where its action
allows a takeover Always."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from simclient import LockstepClient, mavlink, start

from sim_bridge import SimBridge

pytestmark = pytest.mark.io

HOVER = (0.0, 0.0, -2.0)
CENTRED = (0, 0, 500, 0)  # MANUAL_CONTROL x (pitch), y (roll), z (throttle 0..1000), r (yaw)
GCS, ONBOARD = 6, 18  # MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER (quadinv-mav's own heartbeat)


class Flight:
    """The emulator and a pymavlink client; each step sends what is switched on, then one
    position setpoint (one lockstep quantum)."""

    def __init__(self, sim: SimBridge, client: LockstepClient, tr: Any) -> None:
        self.sim, self.client, self.tr = sim, client, tr
        self.sticks: tuple[int, int, int, int] | None = None
        self.heartbeat: int | None = None  # the MAV_TYPE sent every step

    async def step(self, n: int = 1, pos: tuple[float, float, float] = HOVER) -> None:
        for _ in range(n):
            if self.sticks is not None:
                self.client.send(mavlink.MAVLink_manual_control_message(1, *self.sticks, 0))
            if self.heartbeat is not None:
                self.client.send(mavlink.MAVLink_heartbeat_message(self.heartbeat, 8, 0, 0, 4, 3))
            await self.client.position(pos)

    async def until(self, cond: Callable[[], bool], limit_s: float,
                    pos: tuple[float, float, float] = HOVER) -> float:
        t0 = self.sim.time_s
        while not cond():
            assert self.sim.time_s - t0 < limit_s, f"not within {limit_s} s"
            await self.step(pos=pos)
        return self.sim.time_s

    def texts(self) -> list[str]:
        """The STATUSTEXTs received, chunks joined (by id)."""
        out: dict[int, str] = {}
        for m in self.client.log:
            if m.get_type() == "STATUSTEXT":
                out[m.id] = out.get(m.id, "") + m.text
        return list(out.values())

    async def command(self, *args: float) -> int:
        return int((await self.client.command(*args)).result)

    async def close(self) -> None:
        await self.sim.aclose()
        self.tr.close()


async def flight(*params: tuple[str, float], sticks: bool = True,
                 heartbeat: int | None = None) -> Flight:
    f = Flight(*await start(px4_params=params))
    f.sticks = CENTRED if sticks else None
    f.heartbeat = heartbeat
    await f.step()
    return f


async def airborne(*params: tuple[str, float], sticks: bool = True,
                   heartbeat: int | None = None) -> Flight:
    """Armed in offboard, hovering at 2 m (3 s), RC sticks centred."""
    f = await flight(*params, sticks=sticks, heartbeat=heartbeat)
    assert await f.command(400, 1) == 0
    assert await f.command(176, 1, 6, 0) == 0
    await f.step(750)
    assert f.sim.truth.position_ned_m[2] == pytest.approx(-2.0, abs=0.3)
    return f


def mode(f: Flight) -> str:
    return f.sim.mode.name


# --- the data link: MAV_TYPE_GCS heartbeats only -----------------------------------------------

async def test_an_onboard_controller_heartbeat_is_not_a_gcs_link() -> None:
    f = await flight(heartbeat=ONBOARD)
    try:
        await f.step(10)
        cmd = f.sim.autopilot.commander
        assert cmd.gcs_connection_lost(f.sim.time_s)
        f.heartbeat = GCS
        await f.step()
        assert not cmd.gcs_connection_lost(f.sim.time_s)
    finally:
        await f.close()


async def test_nav_dll_act_refuses_arming_without_a_gcs_link() -> None:
    f = await flight(("NAV_DLL_ACT", 2), heartbeat=ONBOARD)
    try:
        assert await f.command(400, 1) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert not f.sim.armed
        await f.step()  # the texts' round trip
        assert "Preflight Fail: No connection to the ground control station" in f.texts()
        assert "Arming denied: Resolve system health failures first" in f.texts()
        f.heartbeat = GCS  # a ground station connects: arming is allowed
        await f.step()
        assert await f.command(400, 1) == 0 and f.sim.armed
    finally:
        await f.close()


async def test_arming_without_a_gcs_link_is_allowed_when_nav_dll_act_is_0() -> None:
    f = await flight(heartbeat=ONBOARD)  # stock NAV_DLL_ACT 0
    try:
        assert await f.command(400, 1) == 0 and f.sim.armed
        assert "Preflight Fail: No connection to the ground control station" not in f.texts()
    finally:
        await f.close()


async def test_onboard_controller_heartbeats_do_not_keep_the_data_link() -> None:
    f = await airborne(("NAV_DLL_ACT", 3), ("COM_DL_LOSS_T", 5), ("COM_FAIL_ACT_T", 0.0),
                       heartbeat=GCS)
    try:
        f.heartbeat = ONBOARD  # the GCS goes, the companion's heartbeat goes on
        t_last = f.sim.time_s - 0.004
        t = await f.until(lambda: mode(f) == "LAND", 6.0)
        assert t - t_last == pytest.approx(5.0, abs=0.008)
        assert f.sim.autopilot.commander.failsafe == "Data link lost"
    finally:
        await f.close()


# --- stick takeover (COM_RC_OVERRIDE, COM_RC_STICK_OV) -----------------------------------------

async def test_moving_sticks_in_hold_switch_to_position() -> None:
    f = await airborne()
    try:
        assert await f.command(176, 1, 4, 3) == 0  # Hold
        await f.step(50)
        assert mode(f) == "HOLD"
        f.sticks = (0, 400, 500, 0)  # roll stick to 40 % at once
        await f.step()
        assert mode(f) == "POSCTL"
        await f.step()
        assert "Pilot took over using sticks" in f.texts()
    finally:
        await f.close()


async def test_sticks_moved_slower_than_com_rc_stick_ov_do_not_take_over() -> None:
    f = await airborne()
    try:
        assert await f.command(176, 1, 4, 3) == 0
        for i in range(1, 501):  # roll 0 -> 40 % in 2 s: 0.2 /s, under 0.3 /s (30 %)
            f.sticks = (0, round(0.8 * i), 500, 0)
            await f.step()
        f.sticks = (0, 400, 500, 0)
        await f.step(100)  # held off centre: not moving
        assert mode(f) == "HOLD" and "Pilot took over using sticks" not in f.texts()
    finally:
        await f.close()


@pytest.mark.parametrize(("override", "expected"), [(1, "OFFBOARD"), (3, "POSCTL")])
async def test_moving_sticks_in_offboard_take_over_only_with_com_rc_override_bit_1(
        override: int, expected: str) -> None:
    f = await airborne(("COM_RC_OVERRIDE", override))
    try:
        f.sticks = (-500, 0, 500, 0)  # pitch stick
        await f.step(10)
        assert mode(f) == expected
    finally:
        await f.close()


async def test_moving_sticks_in_position_mode_are_no_takeover() -> None:
    f = await airborne(("COM_RC_OVERRIDE", 3))
    try:
        assert await f.command(176, 1, 3, 0) == 0  # Position
        f.sticks = (0, 0, 500, 600)  # yaw stick
        await f.step(10)
        assert mode(f) == "POSCTL" and "Pilot took over using sticks" not in f.texts()
    finally:
        await f.close()


async def move_sticks(f: Flight, pos: tuple[float, float, float]) -> None:
    """A quick roll stick movement and back to centre (0.1 s)."""
    f.sticks = (0, -500, 500, 0)
    await f.step(10, pos=pos)
    f.sticks = CENTRED
    await f.step(15, pos=pos)


FAR = (8.0, 0.0, -2.0)  # beyond GF_MAX_HOR_DIST 5 m


async def test_moving_sticks_during_a_failsafe_return_take_over_once_the_hold_delay_ended(
        ) -> None:
    f = await airborne(("GF_MAX_HOR_DIST", 5.0), ("GF_ACTION", 3))  # Return, 5 s Hold delay
    try:
        await f.until(lambda: f.sim.autopilot.commander.failsafe is not None, 15.0, pos=FAR)
        assert mode(f) == "HOLD"
        await move_sticks(f, FAR)  # during the delay only a mode switch takes over
        assert mode(f) == "HOLD"
        await f.until(lambda: mode(f) == "RTL", 6.0, pos=FAR)
        await move_sticks(f, FAR)
        assert mode(f) == "POSCTL" and "Pilot took over using sticks" in f.texts()
        await f.step(250 * 2, pos=FAR)  # still beyond the fence: the user keeps control
        assert mode(f) == "POSCTL" and f.sim.autopilot.commander.failsafe is None
    finally:
        await f.close()


@pytest.mark.parametrize(("params", "flying"), [
    ((("GF_ACTION", 3), ("COM_FAIL_ACT_T", 0.0)), "RTL"),  # no delay: Auto -> mode switch only
    ((("GF_ACTION", 2),), "HOLD")])  # geofence Hold: mode switch only (fromGfActParam)
async def test_moving_sticks_do_not_end_a_failsafe_that_allows_only_a_mode_switch(
        params: tuple[tuple[str, float], ...], flying: str) -> None:
    f = await airborne(("GF_MAX_HOR_DIST", 5.0), *params)
    try:
        await f.until(lambda: mode(f) == flying, 15.0, pos=FAR)
        await move_sticks(f, FAR)
        assert mode(f) == flying and "Pilot took over using sticks" not in f.texts()
    finally:
        await f.close()


@pytest.mark.parametrize("rc_in_mode", [0, 4])
async def test_com_rc_in_mode_0_or_4_ignores_mavlink_manual_control(rc_in_mode: int) -> None:
    f = await airborne(("COM_RC_IN_MODE", rc_in_mode))
    try:
        assert await f.command(176, 1, 4, 3) == 0  # Hold
        await move_sticks(f, HOVER)
        assert mode(f) == "HOLD"
        assert f.sim.autopilot.commander.last_manual_control_s == float("-inf")
    finally:
        await f.close()
