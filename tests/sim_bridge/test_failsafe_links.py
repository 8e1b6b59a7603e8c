"""PX4's link-loss failsafes (manual control, data link, offboard) over pymavlink in lockstep:
the mode change and the STATUSTEXT, their timing from COM_RC_LOSS_T / COM_DL_LOSS_T /
COM_OF_LOSS_T and the COM_FAIL_ACT_T hold delay, the exceptions and the user takeover."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from simclient import LockstepClient, mavlink, start

from sim_bridge import SimBridge

pytestmark = pytest.mark.io

Q = 0.004  # one lockstep quantum (s)
HOVER = (0.0, 0.0, -2.0)


class Flight:
    """An emulator and a pymavlink client hovering in offboard on position setpoints."""

    def __init__(self, sim: SimBridge, client: LockstepClient, tr: Any) -> None:
        self.sim, self.client, self.tr = sim, client, tr
        self.rc = False
        self.gcs = False

    async def step(self, n: int = 1, pos: tuple[float, float, float] = HOVER) -> None:
        for _ in range(n):
            if self.rc:
                self.client.send(mavlink.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
            if self.gcs:
                self.client.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            await self.client.position(pos)

    async def until(self, cond: Callable[[], bool], limit_s: float,
                    pos: tuple[float, float, float] = HOVER) -> float:
        """Fly until ``cond``; returns the simulated time it became true."""
        t0 = self.sim.time_s
        while not cond():
            assert self.sim.time_s - t0 < limit_s, f"not within {limit_s} s"
            await self.step(pos=pos)
        return self.sim.time_s

    def texts(self) -> list[str]:
        return [m.text for m in self.client.log if m.get_type() == "STATUSTEXT"]

    async def command(self, *args: float) -> int:
        return int((await self.client.command(*args)).result)

    async def close(self) -> None:
        await self.sim.aclose()
        self.tr.close()


async def airborne(*params: tuple[str, float], rc: bool = False, gcs: bool = False) -> Flight:
    """Armed in offboard, hovering at 2 m (about 3 s), with RC / a GCS heartbeat if asked."""
    f = Flight(*await start(px4_params=params))
    f.rc, f.gcs = rc, gcs
    await f.step()
    assert await f.command(400, 1) == 0
    assert await f.command(176, 1, 6, 0) == 0
    await f.step(750)
    assert f.sim.truth.position_ned_m[2] == pytest.approx(-2.0, abs=0.3)
    return f


def mode(f: Flight) -> str:
    return f.sim.mode.name


# --- manual control (RC) loss ----------------------------------------------------------------

@pytest.mark.parametrize("loss_t", [0.5, 2.0])
async def test_rc_lost_after_regain_holds_then_returns_after_com_fail_act_t(loss_t: float) -> None:
    f = await airborne(("COM_RC_LOSS_T", loss_t), rc=True)  # stock NAV_RCL_ACT 2, 5 s delay
    try:
        f.rc = False
        t_last = f.sim.time_s - Q  # the last MANUAL_CONTROL went with the last setpoint
        t_hold = await f.until(lambda: mode(f) == "HOLD", 5.0)
        assert t_hold - t_last == pytest.approx(loss_t, abs=2 * Q)
        assert "Failsafe activated: entering Hold for 5 seconds" in f.texts()
        assert f.sim.autopilot.commander.failsafe == "Manual control lost"
        t_rtl = await f.until(lambda: mode(f) == "RTL", 10.0)
        assert t_rtl - t_hold == pytest.approx(5.0, abs=2 * Q)  # COM_FAIL_ACT_T
        assert f.texts().count("Failsafe activated") == 1
    finally:
        await f.close()


@pytest.mark.parametrize(("act", "expected"), [(1, "HOLD"), (3, "LAND"), (6, "disarmed")])
async def test_nav_rcl_act_selects_the_rc_loss_action(act: int, expected: str) -> None:
    f = await airborne(("NAV_RCL_ACT", act), ("COM_FAIL_ACT_T", 0.0), rc=True)
    try:
        f.rc = False
        await f.until(lambda: mode(f) != "OFFBOARD" or not f.sim.armed, 2.0)
        assert (mode(f) if f.sim.armed else "disarmed") == expected
        assert "Failsafe activated" in f.texts()  # COM_FAIL_ACT_T 0: no Hold first
        if expected == "disarmed":
            assert "Disarmed by failsafe" in f.texts()
    finally:
        await f.close()


async def test_rc_loss_with_nav_rcl_act_disabled_is_not_a_failsafe() -> None:
    f = await airborne(("NAV_RCL_ACT", 0), rc=True)
    try:
        f.rc = False
        await f.step(500)
        assert mode(f) == "OFFBOARD" and not [t for t in f.texts() if "Failsafe" in t]
    finally:
        await f.close()


async def test_com_rc_in_mode_4_disables_the_rc_loss_failsafe() -> None:
    f = await airborne(("COM_RC_IN_MODE", 4), ("COM_FAIL_ACT_T", 0.0), rc=True)
    try:
        f.rc = False
        await f.step(500)
        assert mode(f) == "OFFBOARD" and "Failsafe activated" not in f.texts()
    finally:
        await f.close()


@pytest.mark.parametrize(("except_bits", "flight_mode", "failsafe"), [
    (4, "OFFBOARD", False), (2, "OFFBOARD", True), (2, "HOLD", False), (4, "HOLD", True)])
async def test_com_rcl_except_bits_ignore_rc_loss_in_their_modes(
        except_bits: int, flight_mode: str, failsafe: bool) -> None:
    f = await airborne(("COM_RCL_EXCEPT", except_bits), ("COM_FAIL_ACT_T", 0.0), rc=True)
    try:
        if flight_mode == "HOLD":
            assert await f.command(176, 1, 4, 3) == 0
        f.rc = False
        await f.step(500)  # 2 s, 4x COM_RC_LOSS_T
        assert (mode(f) == "RTL") is failsafe
        assert ("Failsafe activated" in f.texts()) is failsafe
    finally:
        await f.close()


async def test_mode_switch_during_the_hold_delay_is_a_user_takeover() -> None:
    f = await airborne(rc=True)
    try:
        f.rc = False
        await f.until(lambda: mode(f) == "HOLD", 2.0)
        assert await f.command(176, 1, 3, 0) == 0  # Position
        assert mode(f) == "POSCTL"
        await f.step(250 * 7)  # beyond the 5 s delay: no Return
        assert mode(f) == "POSCTL" and f.sim.autopilot.commander.failsafe is None
    finally:
        await f.close()


async def test_regained_rc_keeps_return_until_a_mode_change() -> None:
    f = await airborne(("COM_FAIL_ACT_T", 0.0), rc=True)
    try:
        f.rc = False
        await f.until(lambda: mode(f) == "RTL", 2.0)
        f.rc = True  # regained: the action stays (ClearCondition OnModeChangeOrDisarm)
        await f.step(250)
        assert mode(f) == "RTL"
        assert await f.command(176, 1, 4, 3) == 0
        assert mode(f) == "HOLD"
        await f.step(250)
        assert mode(f) == "HOLD"
    finally:
        await f.close()


@pytest.mark.parametrize(("command", "flying"), [(20, "RTL"), (21, "LAND")])
async def test_rc_loss_while_returning_or_landing_starts_no_return(command: int,
                                                                   flying: str) -> None:
    f = await airborne(rc=True)  # NAV_RCL_ACT 2, COM_FAIL_ACT_T 5
    try:
        assert await f.command(command) == 0
        f.rc = False
        await f.step(250 * 6)  # beyond COM_RC_LOSS_T and the 5 s delay
        assert mode(f) == flying and "Failsafe activated" not in " ".join(f.texts())
    finally:
        await f.close()


# --- data link loss ---------------------------------------------------------------------------

@pytest.mark.parametrize("loss_t", [5, 8])
async def test_data_link_loss_takes_nav_dll_act_after_com_dl_loss_t(loss_t: int) -> None:
    f = await airborne(("NAV_DLL_ACT", 3), ("COM_DL_LOSS_T", loss_t), ("COM_FAIL_ACT_T", 0.0),
                       gcs=True)
    try:
        f.gcs = False
        t_last = f.sim.time_s - Q
        t = await f.until(lambda: mode(f) == "LAND", loss_t + 1.0)
        assert t - t_last == pytest.approx(loss_t, abs=2 * Q)
        assert f.sim.autopilot.commander.failsafe == "Data link lost"
        assert "Failsafe activated" in f.texts()
    finally:
        await f.close()


async def test_data_link_loss_is_ignored_while_landing() -> None:
    f = await airborne(("NAV_DLL_ACT", 2), ("COM_FAIL_ACT_T", 0.0), gcs=True)
    try:
        assert await f.command(21) == 0  # NAV_LAND
        f.gcs = False
        await f.step(250 * 12)
        assert mode(f) == "LAND" and not [t for t in f.texts() if "Failsafe" in t]
    finally:
        await f.close()


# --- offboard loss ----------------------------------------------------------------------------

async def idle(f: Flight, seconds: float) -> None:
    """No setpoint for ``seconds`` (quanta run in process), then a command round trip so that
    what the emulator sent meanwhile has arrived."""
    for _ in range(round(seconds / Q)):
        f.sim.run_quantum()
    f.sim.flush()
    await f.command(520)  # REQUEST_AUTOPILOT_CAPABILITIES: answered without advancing time


@pytest.mark.parametrize("loss_t", [0.5, 3.0])
async def test_offboard_loss_after_com_of_loss_t_takes_com_obl_rc_act(loss_t: float) -> None:
    f = await airborne(("COM_OF_LOSS_T", loss_t), ("COM_OBL_RC_ACT", 4))  # Land
    try:
        await idle(f, loss_t - 2 * Q)
        assert mode(f) == "OFFBOARD"
        await idle(f, 3 * Q)
        assert mode(f) == "LAND" and f.sim.autopilot.commander.failsafe == "Offboard signal lost"
        assert "Failsafe activated" in f.texts()  # no hold delay for a mode fallback
    finally:
        await f.close()


@pytest.mark.parametrize(("obl", "expected"), [(0, "RTL"), (5, "HOLD"), (7, "disarmed")])
async def test_offboard_loss_without_rc_falls_back_as_px4(obl: int, expected: str) -> None:
    """COM_OBL_RC_ACT 0 (Position) needs manual control: NAV_RCL_ACT's Return instead."""
    f = await airborne(("COM_OBL_RC_ACT", obl))
    try:
        await idle(f, 1.1)
        assert (mode(f) if f.sim.armed else "disarmed") == expected
    finally:
        await f.close()


async def test_offboard_resumes_when_setpoints_return() -> None:
    """The mode fallback clears with its condition: the user's Offboard comes back."""
    f = await airborne(("COM_OBL_RC_ACT", 5))
    try:
        await idle(f, 1.1)
        assert mode(f) == "HOLD"
        await f.step()
        assert mode(f) == "OFFBOARD" and f.sim.autopilot.commander.failsafe is None
    finally:
        await f.close()
