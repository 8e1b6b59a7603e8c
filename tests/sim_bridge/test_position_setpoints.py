"""Offboard SET_POSITION_TARGET_LOCAL_NED through the emulator's position controller, in
lockstep: position, velocity and acceleration setpoints with the type masks PX4 accepts, the
BODY_NED frame, and the refusals of PX4's
MavlinkReceiver::handle_message_set_position_target_local_ned."""

from __future__ import annotations

import math
from collections.abc import AsyncIterator

import pytest
from simclient import LockstepClient, mavlink, start

from sim_bridge import SimBridge

pytestmark = [pytest.mark.io]
IGNORE_POS, IGNORE_VEL, IGNORE_ACC, FORCE, IGNORE_YAW, IGNORE_YAW_RATE = \
    0x7, 0x38, 0x1C0, 0x200, 0x400, 0x800
LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED = 1, 7, 8


async def send(c: LockstepClient, mask: int, pos: tuple[float, float, float] = (0, 0, 0),
               vel: tuple[float, float, float] = (0, 0, 0),
               acc: tuple[float, float, float] = (0, 0, 0), yaw: float = 0.0,
               frame: int = LOCAL_NED, n: int = 1) -> None:
    for _ in range(n):
        c.tick.clear()
        c.send(mavlink.MAVLink_set_position_target_local_ned_message(
            c.time_ms, 1, 1, frame, mask, *pos, *vel, *acc, yaw, 0.0))
        await c.tick.wait()


@pytest.fixture
async def offboard() -> AsyncIterator[tuple[SimBridge, LockstepClient]]:
    """Armed in Offboard, hovering at 5 m on position setpoints."""
    sim, c, tr = await start()
    try:
        hover = IGNORE_VEL | IGNORE_ACC | IGNORE_YAW_RATE
        await send(c, hover, pos=(0, 0, -5), n=260)
        assert (await c.command(400, 1)).result == 0
        await send(c, hover, pos=(0, 0, -5))
        assert (await c.command(176, 1, 6, 0)).result == 0
        await send(c, hover, pos=(0, 0, -5), n=250 * 8)
        assert sim.truth.position_ned_m == pytest.approx((0, 0, -5), abs=0.05)
        yield sim, c
    finally:
        await sim.aclose()
        tr.close()


async def test_position_setpoint_is_reached_with_the_commanded_yaw(offboard) -> None:
    sim, c = offboard
    await send(c, IGNORE_VEL | IGNORE_ACC | IGNORE_YAW_RATE, pos=(4, -3, -6), yaw=math.pi / 2,
               n=250 * 12)
    assert sim.truth.position_ned_m == pytest.approx((4, -3, -6), abs=0.1)
    assert sim.autopilot.yaw() == pytest.approx(math.pi / 2, abs=0.02)


async def test_velocity_setpoint_holds_the_speed_and_altitude_is_free(offboard) -> None:
    sim, c = offboard
    await send(c, IGNORE_POS | IGNORE_ACC | IGNORE_YAW_RATE, vel=(2.0, 0.0, -1.0), n=250 * 2)
    # SIH's linear drag (1 N s/m on 1 kg) is taken up by the velocity integrator
    # (MPC_XY_VEL_I_ACC 0.4): 2 s in, 2 m/s is not there yet, 12 s in it is
    assert 1.2 < sim.truth.velocity_ned_m_s[0] < 1.9
    await send(c, IGNORE_POS | IGNORE_ACC | IGNORE_YAW_RATE, vel=(2.0, 0.0, -1.0), n=250 * 10)
    v = sim.truth.velocity_ned_m_s
    assert v == pytest.approx((2.0, 0.0, -1.0), abs=0.1)
    assert sim.truth.position_ned_m[2] < -15.0  # climbed at 1 m/s from 5 m


async def test_velocity_feed_forward_shortens_the_lag_behind_a_moving_point(offboard) -> None:
    """MAVSDK's set_position_velocity_ned: position and velocity, velocity as feed-forward.
    A point moving north at 1.5 m/s, 6 s; the lag at the end, with and without it."""
    sim, c = offboard
    lags = []
    for mask in (IGNORE_ACC | IGNORE_YAW_RATE, IGNORE_VEL | IGNORE_ACC | IGNORE_YAW_RATE):
        x0 = sim.truth.position_ned_m[0]
        for k in range(1, 250 * 6 + 1):
            await send(c, mask, pos=(x0 + 1.5 * k / 250.0, 0, -5), vel=(1.5, 0, 0))
        lags.append(x0 + 1.5 * 6.0 - sim.truth.position_ned_m[0])
        await send(c, IGNORE_VEL | IGNORE_ACC | IGNORE_YAW_RATE,
                   pos=(x0 + 9.0, 0, -5), n=250 * 6)  # stop there
    with_ff, without_ff = lags
    assert 0.0 < with_ff < 0.6 and without_ff > 1.4  # P alone: 1.5 m/s / MPC_XY_P 0.95 + drag


async def test_acceleration_setpoint_accelerates_the_vehicle(offboard) -> None:
    sim, c = offboard
    await send(c, IGNORE_POS | IGNORE_VEL | IGNORE_YAW_RATE, acc=(0.0, 1.5, 0.0), n=250 * 2)
    v = sim.truth.velocity_ned_m_s
    # pure acceleration (no velocity loop on a free axis) against SIH's linear drag,
    # time constant m / SIH_KDV = 1 s: v = 1.5 (1 - e^-2) = 1.30 m/s
    tau = sim.params["SIH_MASS"] / sim.params["SIH_KDV"]
    assert v[1] == pytest.approx(1.5 * tau * (1 - math.exp(-2.0 / tau)), abs=0.1)
    assert abs(v[0]) < 0.05 and abs(v[2]) < 0.2


async def test_body_ned_velocity_is_rotated_by_the_heading(offboard) -> None:
    sim, c = offboard
    await send(c, IGNORE_VEL | IGNORE_ACC | IGNORE_YAW_RATE, pos=(0, 0, -5), yaw=math.pi / 2,
               n=250 * 5)  # face east
    await send(c, IGNORE_POS | IGNORE_ACC | IGNORE_YAW | IGNORE_YAW_RATE, vel=(1.0, 0.0, 0.0),
               frame=BODY_NED, n=250 * 12)  # (the integrator takes up the drag)
    v = sim.truth.velocity_ned_m_s
    assert v[1] == pytest.approx(1.0, abs=0.1) and abs(v[0]) < 0.1  # forward = east


@pytest.mark.parametrize(("mask", "frame", "why"), [
    (IGNORE_POS | IGNORE_VEL | FORCE, LOCAL_NED, "force not supported"),
    (IGNORE_POS | IGNORE_VEL | IGNORE_ACC, LOCAL_NED, "invalid"),
    (IGNORE_VEL | IGNORE_ACC, LOCAL_OFFSET_NED, "coordinate frame 7 unsupported"),
])
async def test_refused_setpoints_leave_the_previous_one_in_force(offboard, mask: int,
                                                                 frame: int, why: str) -> None:
    sim, c = offboard
    await send(c, mask, pos=(10, 10, -10), acc=(5, 5, 0), frame=frame, n=250 * 2)
    assert sim.truth.position_ned_m == pytest.approx((0, 0, -5), abs=0.05)
    texts = [m.text for m in c.log if m.get_type() == "STATUSTEXT"]
    assert f"SET_POSITION_TARGET_LOCAL_NED {why}"[:50] in texts  # (its first 50 characters)


@pytest.mark.parametrize(("frame", "alt", "expect_down"), [(5, 488.0 + 7.0, -7.0), (6, 6.0, -6.0),
                                                          (3, 6.0, None)])
async def test_global_int_altitude_frames_as_px4(offboard, frame: int, alt: float,
                                                 expect_down: float | None) -> None:
    """GLOBAL_INT altitude AMSL, GLOBAL_RELATIVE_ALT_INT above home; GLOBAL_RELATIVE_ALT
    (the float frame) is refused: "invalid coordinate frame"."""
    sim, c = offboard
    lat0, lon0, _ = sim.config.home
    lat = round((lat0 + math.degrees(2.0 / 6371000.0)) * 1e7)
    for _ in range(250 * 8):
        c.tick.clear()
        c.send(mavlink.MAVLink_set_position_target_global_int_message(
            c.time_ms, 1, 1, frame, IGNORE_VEL | IGNORE_ACC | IGNORE_YAW_RATE, lat,
            round(lon0 * 1e7), alt, 0, 0, 0, 0, 0, 0, 0, 0))
        await c.tick.wait()
    if expect_down is None:
        assert sim.truth.position_ned_m == pytest.approx((0, 0, -5), abs=0.05)
        texts = [m.text for m in c.log if m.get_type() == "STATUSTEXT"]
        assert "SET_POSITION_TARGET_GLOBAL_INT invalid coordinate frame 3"[:50] in texts
    else:
        assert sim.truth.position_ned_m == pytest.approx((2.0, 0, expect_down), abs=0.2)
