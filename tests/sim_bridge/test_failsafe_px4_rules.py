"""PX4's commander rules, driven by pymavlink over UDP in lockstep (docs/SIM_BRIDGE.md,
"Failsafes: PX4's rules"): each test names the behaviour of one row of the table.

Simulated time advances only by setpoints once armed (lockstep); ``idle`` runs quanta with no
setpoint at all (``SimBridge.run_quantum``), the deterministic way to let a setpoint age.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from typing import Any

import pytest
from simclient import LockstepClient, mavlink, start

from sim_bridge import SimBridge

pytestmark = pytest.mark.io

QUANTA_PER_S = 250


@pytest.fixture
async def stock() -> AsyncIterator[tuple[SimBridge, LockstepClient]]:
    """The emulator at its defaults (stock PX4 SITL: NAV_RCL_ACT 2, COM_RCL_EXCEPT 0, no RC)."""
    sim, client, tr = await start(px4_params=())
    try:
        yield sim, client
    finally:
        await sim.aclose()
        tr.close()


async def with_params(*params: tuple[str, float]) -> tuple[SimBridge, LockstepClient, Any]:
    return await start(px4_params=params)


def idle(sim: SimBridge, seconds: float) -> None:
    """Advance simulated time with no setpoint (the vehicle's setpoints age)."""
    for _ in range(round(seconds * QUANTA_PER_S)):
        sim.run_quantum()
    sim.flush()  # the next command's round trip brings what was sent meanwhile


def texts(client: LockstepClient) -> list[str]:
    return [m.text for m in client.log if m.get_type() == "STATUSTEXT"]


async def arm(client: LockstepClient) -> None:
    assert (await client.command(400, 1)).result == mavlink.MAV_RESULT_ACCEPTED


# --- manual control absent at arming -----------------------------------------------------------

async def test_rc_absent_at_arming_is_not_a_failsafe_in_offboard(stock) -> None:
    sim, client = stock
    await client.rates(thrust=0.6)
    await arm(client)
    assert (await client.command(176, 1, 6, 0)).result == mavlink.MAV_RESULT_ACCEPTED
    await client.rates(thrust=0.6, n=3 * QUANTA_PER_S)  # 6x COM_RC_LOSS_T, no MANUAL_CONTROL
    assert sim.mode.name == "OFFBOARD" and sim.armed
    assert sim.truth.position_ned_m[2] < -1.0  # it flew on the client's setpoints
    assert not [t for t in texts(client) if "Failsafe" in t]


async def test_rc_absent_at_arming_is_not_a_failsafe_in_hold(stock) -> None:
    sim, client = stock
    await arm(client)  # MAVProxy's `arm throttle` in Hold, no RC
    await client.rates(n=3 * QUANTA_PER_S)
    assert sim.mode.name == "HOLD" and sim.armed
    assert not [t for t in texts(client) if "Failsafe" in t]
    assert sim.truth.position_ned_m[2] > -0.05  # no climb: Hold on the ground stays there


# --- offboard availability --------------------------------------------------------------------

async def test_offboard_is_available_after_one_setpoint(stock) -> None:
    """MAVSDK's canonical flow: one set_velocity_ned, then offboard.start()."""
    sim, client = stock
    await arm(client)
    await client.position((0.0, 0.0, 0.0))  # the one setpoint
    assert (await client.command(176, 1, 6, 0)).result == mavlink.MAV_RESULT_ACCEPTED
    assert sim.mode.name == "OFFBOARD"


async def test_offboard_is_refused_without_any_setpoint(stock) -> None:
    sim, client = stock
    await arm(client)
    ack = await client.command(176, 1, 6, 0)
    assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert "Switching to Offboard is currently not available" in texts(client)
    assert sim.mode.name == "HOLD"


@pytest.mark.parametrize("loss_t", [0.5, 3.0])
async def test_offboard_is_available_while_the_setpoint_is_younger_than_com_of_loss_t(
        loss_t: float) -> None:
    sim, client, tr = await with_params(("COM_OF_LOSS_T", loss_t))
    try:
        await arm(client)
        await client.position((0.0, 0.0, 0.0))
        idle(sim, loss_t - 0.1)  # still recent
        assert (await client.command(176, 1, 6, 0)).result == mavlink.MAV_RESULT_ACCEPTED
        assert (await client.command(176, 1, 4, 3)).result == mavlink.MAV_RESULT_ACCEPTED  # Hold
        idle(sim, 0.2)  # now older than COM_OF_LOSS_T
        ack = await client.command(176, 1, 6, 0)
        assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert sim.mode.name == "HOLD"
    finally:
        await sim.aclose()
        tr.close()


# --- Return on the ground; auto-disarm ---------------------------------------------------------

async def test_return_is_not_started_on_the_ground(stock) -> None:
    sim, client = stock
    await arm(client)
    assert (await client.command(20)).result == mavlink.MAV_RESULT_ACCEPTED  # NAV_RTL
    assert sim.mode.name == "RTL"
    await client.rates(n=3 * QUANTA_PER_S)
    assert sim.truth.position_ned_m[2] > -0.05 and sim.landed  # no takeoff


@pytest.mark.parametrize("prflt_s", [10.0, 4.0])
async def test_armed_vehicle_that_never_took_off_disarms_after_com_disarm_prflt(
        prflt_s: float) -> None:
    sim, client, tr = await with_params(("COM_DISARM_PRFLT", prflt_s))
    try:
        await arm(client)
        t0 = sim.time_s
        while sim.armed and sim.time_s - t0 < 20.0:
            await client.rates()
        assert not sim.armed
        assert sim.time_s - t0 == pytest.approx(prflt_s, abs=0.01)
        assert "Disarmed by auto preflight disarming" in texts(client)
    finally:
        await sim.aclose()
        tr.close()


@pytest.mark.parametrize("land_s", [2.0, 5.0])
async def test_landed_vehicle_disarms_after_com_disarm_land(land_s: float) -> None:
    sim, client, tr = await with_params(("COM_DISARM_LAND", land_s))
    try:
        await client.rates(thrust=0.7)
        await arm(client)
        assert (await client.command(176, 1, 6, 0)).result == mavlink.MAV_RESULT_ACCEPTED
        await client.rates(thrust=0.7, n=QUANTA_PER_S // 2)  # hop up
        assert not sim.landed
        while not sim.landed:  # motors off: falls back and lands
            await client.rates(thrust=0.0)
        t_land = sim.time_s
        assert "Landing detected" in texts(client)
        while sim.armed and sim.time_s - t_land < 20.0:
            await client.rates(thrust=0.0)
        assert sim.time_s - t_land == pytest.approx(land_s, abs=0.01)
        assert "Disarmed by landing" in texts(client)
    finally:
        await sim.aclose()
        tr.close()
