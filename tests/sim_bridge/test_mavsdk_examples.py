"""Acceptance: MAVSDK's canonical offboard and mission examples, unchanged in their MAVLink
use, against the emulator at its default parameters (no RC, no parameter set first), in both
Python flavours a user may have installed (docs/SIM_BRIDGE.md, "MAVSDK"):

- ``mavsdk`` >= 4 (the native binding, ``mavsdk.asyncio``: ``Mavsdk``, ``ActionAsync``, ...);
- ``mavsdk-grpc`` (the classic gRPC MAVSDK-Python, ``import mavsdk_grpc``: ``System()``, which
  runs its bundled ``mavsdk_server``).

MAVSDK runs on the wall clock, so the emulator runs in real time at SPEED x (MAVSDK's offboard
stream is 20 Hz of wall time: lockstep would give it 80 ms of simulated time per second). The
examples' sleeps are replaced by waits on telemetry (with timeouts), and at each target the
emulator's ground truth is checked: within 0.5 m (offboard); the mission's fly-through
waypoints as PX4 flies them (rounded inside NAV_ACC_RAD, see the mission test).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Any

import pytest
from testkit import free_udp_port

from sim_bridge import SimBridge, SimConfig
from sim_bridge.mission_nav import EARTH_R_M

pytestmark = [pytest.mark.io, pytest.mark.mavsdk, pytest.mark.slow]
SPEED = 2.0
HOME = (47.397742, 8.545594, 488.0)
# MAVSDK-Python's examples/mission.py: three waypoints at 25 m, 10 m/s, fly-through
MISSION_EXAMPLE = ((47.398039859999997, 8.5455725400000002),
                   (47.398036222362471, 8.5450146439425509),
                   (47.397825620791885, 8.5450092830163271))


@dataclass
class Flavour:
    """One MAVSDK Python API: its plugins and types, and its subscription names."""

    name: str
    action: Any
    offboard: Any
    telemetry: Any
    mission: Any
    types: Any  # module with PositionNedYaw, VelocityNedYaw, OffboardError
    mission_types: Any  # module with MissionItem, MissionPlan
    subscribe: Callable[[str], Any]


def ned(lat: float, lon: float) -> tuple[float, float]:
    """North, east (m) of a latitude/longitude from home, in the emulator's projection."""
    return (math.radians(lat - HOME[0]) * EARTH_R_M,
            math.radians(lon - HOME[1]) * EARTH_R_M * math.cos(math.radians(HOME[0])))


@contextlib.asynccontextmanager
async def native_flavour(port: int) -> AsyncIterator[Flavour]:
    mavsdk = pytest.importorskip("mavsdk.asyncio")
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins import mission, offboard
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    assert mavsdk is not None
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=10.0)
        assert system is not None, "MAVSDK did not discover the emulator"
        tel = TelemetryAsync(system)
        yield Flavour("mavsdk", ActionAsync(system), OffboardAsync(system), tel,
                      MissionAsync(system), offboard, mission,
                      lambda name: getattr(tel, f"subscribe_{name}")())


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.asynccontextmanager
async def grpc_flavour(port: int) -> AsyncIterator[Flavour]:
    grpc = pytest.importorskip("mavsdk_grpc")
    from mavsdk_grpc import mission, offboard
    drone = grpc.System(port=_free_tcp_port())
    await drone.connect(system_address=f"udpin://127.0.0.1:{port}")
    try:
        async with asyncio.timeout(15.0):
            async for state in drone.core.connection_state():
                if state.is_connected:
                    break
        yield Flavour("mavsdk-grpc", drone.action, drone.offboard, drone.telemetry,
                      drone.mission, offboard, mission,
                      lambda name: getattr(drone.telemetry, name)())
    finally:
        drone._stop_mavsdk_server()


FLAVOURS = {"mavsdk": native_flavour, "mavsdk-grpc": grpc_flavour}


@pytest.fixture(params=sorted(FLAVOURS))
async def drone(request: pytest.FixtureRequest) -> AsyncIterator[tuple[SimBridge, Flavour]]:
    port = free_udp_port()
    cfg = SimConfig.from_vehicle_file("sih_quadx", lockstep=False, speed=SPEED, api_port=0,
                                      api_target=("127.0.0.1", port), gcs_link=False)
    async with SimBridge(cfg) as sim, FLAVOURS[request.param](port) as d:
        yield sim, d


async def until(gen: Any, pred: Callable[[Any], bool], timeout_s: float) -> Any:
    async with asyncio.timeout(timeout_s):
        async for v in gen:
            if pred(v):
                return v
    return None


async def settle_at(sim: SimBridge, d: Flavour, target: tuple[float, float, float],
                    timeout_s: float) -> None:
    """Wait (on MAVSDK's telemetry) until the vehicle is at ``target`` NED and slow; then
    the emulator's ground truth must be within 0.5 m of it."""
    def there(pv: Any) -> bool:
        p, v = pv.position, pv.velocity
        return math.dist((p.north_m, p.east_m, p.down_m), target) < 0.3 and \
            math.hypot(v.north_m_s, v.east_m_s, v.down_m_s) < 0.3
    assert await until(d.subscribe("position_velocity_ned"), there, timeout_s) is not None
    assert math.dist(sim.truth.position_ned_m, target) < 0.5, (sim.truth, target)


async def test_offboard_example_velocity_then_position_setpoints_stop_land(drone) -> None:
    sim, d = drone
    t = d.types
    assert await until(d.subscribe("health_all_ok"), bool, 20.0)
    await d.action.arm()
    # the example's one initial setpoint, then start() at once
    await d.offboard.set_velocity_ned(t.VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    await d.offboard.start()
    assert sim.mode.name == "OFFBOARD"
    # "Go up 2 m/s"
    await d.offboard.set_velocity_ned(t.VelocityNedYaw(0.0, 0.0, -2.0, 0.0))
    up = await until(d.subscribe("position_velocity_ned"),
                     lambda pv: pv.position.down_m < -6.0, 20.0)
    assert up.velocity.down_m_s == pytest.approx(-2.0, abs=0.3)
    # "Go North 2 m/s, turn to face East"
    await d.offboard.set_velocity_ned(t.VelocityNedYaw(2.0, 0.0, 0.0, 90.0))
    north = await until(d.subscribe("position_velocity_ned"),
                        lambda pv: pv.position.north_m > 4.0, 20.0)
    assert north.velocity.north_m_s > 1.0 and abs(north.velocity.down_m_s) < 0.5
    # position NED setpoints (examples/offboard_position_ned.py)
    for target, yaw in (((0.0, 0.0, -10.0), 0.0), ((5.0, 0.0, -10.0), 90.0),
                        ((5.0, 10.0, -10.0), 90.0), ((0.0, 10.0, -5.0), 180.0)):
        await d.offboard.set_position_ned(t.PositionNedYaw(*target, yaw))
        await settle_at(sim, d, target, 40.0)
        assert math.degrees(sim.autopilot.yaw()) % 360.0 == pytest.approx(yaw % 360.0, abs=3.0)
    await d.offboard.stop()
    assert await until(d.subscribe("flight_mode"), lambda m: m.name == "HOLD", 5.0)
    assert sim.mode.name == "HOLD"
    await d.action.land()
    assert await until(d.subscribe("armed"), lambda a: not a, 40.0) is not None
    n, e, down = sim.truth.position_ned_m
    assert math.hypot(n - 0.0, e - 10.0) < 0.5 and down == pytest.approx(0.0, abs=0.05)
    assert sim.autopilot.commander.failsafe is None


async def test_mission_example_flies_three_waypoints_and_returns(drone) -> None:
    sim, d = drone
    mt = d.mission_types
    nan = float("nan")
    items = [mt.MissionItem(lat, lon, 25, 10, True, nan, nan, mt.MissionItem.CameraAction.NONE,
                            nan, nan, nan, nan, nan, mt.MissionItem.VehicleAction.NONE)
             for lat, lon in MISSION_EXAMPLE]
    await d.mission.set_return_to_launch_after_mission(True)
    await d.mission.upload_mission(mt.MissionPlan(items))
    assert sim.autopilot.commander.mission_valid
    assert await until(d.subscribe("health"),
                       lambda h: h.is_global_position_ok and h.is_home_position_ok, 20.0)
    await d.action.arm()
    await d.mission.start_mission()
    targets = [(*ned(lat, lon), -25.0) for lat, lon in MISSION_EXAMPLE]
    closest = [math.inf] * len(targets)
    progress: list[tuple[int, int]] = []
    in_air_seen = False
    run_quantum = sim.run_quantum

    def observed_quantum() -> None:  # the ground truth after every quantum
        run_quantum()
        p = sim.truth.position_ned_m
        for i, tg in enumerate(targets):
            closest[i] = min(closest[i], math.dist(p, tg))

    sim.run_quantum = observed_quantum  # type: ignore[method-assign]

    async def watch() -> None:
        async for p in d.mission.subscribe_mission_progress() if d.name == "mavsdk" \
                else d.mission.mission_progress():
            progress.append((p.current, p.total))

    watcher = asyncio.create_task(watch())
    try:
        async with asyncio.timeout(400.0 / SPEED):
            async for in_air in d.subscribe("in_air"):  # the example's observe_is_in_air
                in_air_seen = in_air_seen or in_air
                if in_air_seen and not in_air:
                    break
    finally:
        watcher.cancel()
    assert await d.mission.is_mission_finished()
    # PX4's rule (docs/SIM_BRIDGE.md, "Missions"): MAVSDK uploads each fly-through waypoint
    # with param2 (acceptance radius) 3 m, and PX4 takes a waypoint as reached once the
    # vehicle is within it; the corners are rounded inside it (1.08 and 0.78 m, the same in
    # lockstep: test_auto_mission_flight.py
    # test_fly_through_waypoints_are_rounded_inside_the_acceptance_radius_as_px4) and Return starts
    # 3 m before the last one (2.40 m): 0.5 m is not PX4's behaviour for this mission
    assert closest[0] == pytest.approx(1.08, abs=0.2), closest
    assert closest[1] == pytest.approx(0.78, abs=0.2), closest
    assert 2.0 < closest[2] < 3.0, closest
    assert progress and progress[-1][0] == progress[-1][1] == 3
    # Return landed it at home
    n, e, down = sim.truth.position_ned_m
    assert math.hypot(n, e) < 0.5 and down == pytest.approx(0.0, abs=0.05)
    assert await until(d.subscribe("armed"), lambda a: not a, 10.0) is not None
