"""Acceptance: the real MAVSDK C++ core (mavsdk 4.1 `mavsdk.asyncio`) flies the emulator.

MAVSDK runs on the wall clock, so the emulator runs in real time; MAVSDK tolerates a faster
clock (these tests also passed at speed 3), SPEED = 2 keeps them short without starving a
loaded host. Every wait is on an event with a timeout, never a fixed sleep.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Any

import pytest
from testkit import free_udp_port

from sim_bridge import SimBridge, SimConfig

mavsdk = pytest.importorskip("mavsdk.asyncio", reason="MAVSDK (mavsdk.asyncio) is not installed")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import (  # noqa: E402
    AttitudeRate,
    OffboardAsync,
    OffboardError,
)
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync  # noqa: E402

pytestmark = [pytest.mark.io, pytest.mark.mavsdk, pytest.mark.slow]
SPEED = 2.0


class Drone:
    def __init__(self, system: Any) -> None:
        self.system = system
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.telemetry = TelemetryAsync(system)
        self.param = ParamAsync(system)

    async def until(self, gen: Any, pred: Any, timeout_s: float) -> Any:
        async with asyncio.timeout(timeout_s):
            async for v in gen:
                if pred(v):
                    return v
        return None


@pytest.fixture
async def drone() -> AsyncIterator[tuple[SimBridge, Drone]]:
    port = free_udp_port()
    cfg = SimConfig.from_vehicle_file("sih_quadx", lockstep=False, speed=SPEED, api_port=0,
                                      api_target=("127.0.0.1", port), gcs_link=False)
    async with SimBridge(cfg) as sim:
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await m.first_autopilot(timeout_s=10.0)
            assert system is not None, "MAVSDK did not discover the emulator"
            yield sim, Drone(system)


async def test_mavsdk_flies_arm_offboard_climb_hold_land_disarm(drone) -> None:
    sim, d = drone
    assert await d.until(d.telemetry.subscribe_health_all_ok(), bool, 15.0)
    # SITL has no RC: allow offboard and hold without it, as a PX4 user must
    await d.param.set_param_int("NAV_RCL_ACT", 0)
    assert sim.params["NAV_RCL_ACT"] == 0
    await d.action.arm()
    assert await d.until(d.telemetry.subscribe_armed(), bool, 5.0)
    hover = sim.params["MPC_THR_HOVER"]
    await d.offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, hover + 0.15))
    # PX4 >= 1.14 needs > 1 s of setpoints: wait for the stream to be accepted
    async with asyncio.timeout(10.0):
        while True:
            try:
                await d.offboard.start()
                break
            except OffboardError:
                await d.until(d.telemetry.subscribe_position(), lambda p: True, 2.0)
    assert await d.until(d.telemetry.subscribe_flight_mode(),
                         lambda m: m == FlightMode.OFFBOARD, 5.0)
    # climb to 3 m by thrust setpoints (a small altitude hold law on MAVSDK's position)
    target = 3.0
    async with asyncio.timeout(30.0):
        async for pv in d.telemetry.subscribe_position_velocity_ned():
            alt = -pv.position.down_m
            vz = pv.velocity.down_m_s
            thrust = min(0.9, max(0.2, hover + 0.12 * (target - alt) + 0.15 * vz))
            await d.offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, thrust))
            if abs(alt - target) < 0.3 and abs(vz) < 0.3:
                break
    assert sim.truth.position_ned_m[2] == pytest.approx(-target, abs=0.5)
    await d.offboard.stop()  # -> Hold
    assert await d.until(d.telemetry.subscribe_flight_mode(),
                         lambda m: m == FlightMode.HOLD, 5.0)
    await d.action.land()
    assert await d.until(d.telemetry.subscribe_landed_state(),
                         lambda s: s == LandedState.ON_GROUND, 30.0)
    assert await d.until(d.telemetry.subscribe_armed(), lambda a: not a, 10.0) is not None
    assert sim.truth.position_ned_m[2] == pytest.approx(0.0, abs=0.05)


async def test_mavsdk_one_setpoint_then_offboard_start_is_accepted_at_stock_defaults(
        drone) -> None:
    """MAVSDK's canonical flow, as on PX4 (offboardCheck.cpp: the latest setpoint is recent);
    no RC at arming, so no "Manual control lost" failsafe at NAV_RCL_ACT 2 either."""
    sim, d = drone
    await d.action.arm()
    await d.offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.6))
    await d.offboard.start()
    assert await d.until(d.telemetry.subscribe_flight_mode(),
                         lambda m: m == FlightMode.OFFBOARD, 5.0)
    t0 = sim.time_s
    await d.until(d.telemetry.subscribe_position(), lambda p: sim.time_s - t0 > 2.0, 10.0)
    assert sim.mode.name == "OFFBOARD" and sim.autopilot.commander.failsafe is None
    assert sim.truth.position_ned_m[2] < -0.5  # it climbs on the client's thrust


async def test_mavsdk_setpoint_loss_triggers_the_configured_failsafe(drone) -> None:
    sim, d = drone
    await d.param.set_param_int("NAV_RCL_ACT", 0)
    await d.param.set_param_int("COM_OBL_RC_ACT", 4)  # Land
    await d.action.arm()
    await d.offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.6))
    async with asyncio.timeout(10.0):
        while True:
            try:
                await d.offboard.start()
                break
            except OffboardError:
                await d.until(d.telemetry.subscribe_position(), lambda p: True, 2.0)
    # the external fault-injection hook: drop every incoming packet's setpoint effect
    await d.param.set_param_float("SIM_FI_IN_LOSS", 1.0)
    assert await d.until(d.telemetry.subscribe_flight_mode(),
                         lambda m: m == FlightMode.LAND, 10.0)
    assert sim.autopilot.commander.failsafe == "Offboard signal lost"
