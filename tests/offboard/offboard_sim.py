"""Flying against the bundled emulator in lockstep over real UDP (no wall-clock sleeps)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from testkit import free_udp_port

from quadinv_mav.cli.demo import emulator_params
from quadinv_mav.cli.fly import lockstep_stamp
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.control.mission import Mission, load_mission, mission_from_mapping, mission_path
from quadinv_mav.logs.tlog import LINK_OUTGOING, LINK_VEHICLE, TlogWriter
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.offboard.clock import LockstepClock
from quadinv_mav.offboard.flight import Flight, FlightConfig, FlightResult
from quadinv_mav.offboard.params import OffboardParams
from sim_bridge.bridge import SimBridge, SimConfig


def mission(name_or_mapping: str | Mapping[str, Any]) -> Mission:
    if isinstance(name_or_mapping, str):
        return load_mission(mission_path(name_or_mapping))
    return mission_from_mapping(name_or_mapping)


@dataclass
class Flown:
    result: FlightResult
    flight: Flight
    sim: SimBridge
    tlog: list[tuple[str, bytes]] = field(default_factory=list)


async def fly_lockstep(vehicle: str, mission_: Mission, *, output: str = "rates",
                       params: OffboardParams | None = None,
                       px4_version: tuple[int, int, int] | None = None,
                       extra_px4_params: tuple[tuple[str, float], ...] = (),
                       preflight_force: bool = False,
                       during: Callable[[Flight, SimBridge], Any] | None = None,
                       tlog_path: Path | None = None, gains: str | None = None,
                       sim_vehicle: str | None = None) -> Flown:
    """Start sim_bridge (lockstep, free port) and fly ``mission_`` with the real flight code
    (``tlog_path``: also record the flight there as `fly` does, on the simulated clock;
    ``gains``: the gains file, default the vehicle's; ``sim_vehicle``: the vehicle the emulator
    flies, default ``vehicle``)."""
    port = free_udp_port()
    veh = load_vehicle(vehicle_path(vehicle))
    version = px4_version or ((1, 13, 3) if output == "actuators" else (1, 14, 3))
    cfg = SimConfig.from_vehicle_file(sim_vehicle or vehicle, api_port=0,
                                      api_target=("127.0.0.1", port),
                                      gcs_link=False, lockstep=True, px4_version=version,
                                      px4_params=emulator_params(veh.name) + extra_px4_params)
    gp = gains_path(gains or vehicle)
    fc = FlightConfig(vehicle=veh, gains=load_gains(gp), limits=load_limits(gp),
                      mission=mission_, params=params or OffboardParams(), output=output,
                      preflight_force=preflight_force)
    clock = LockstepClock()
    frames: list[tuple[str, bytes]] = []
    stamp = lockstep_stamp(clock)
    writer = TlogWriter(tlog_path) if tlog_path is not None else None

    def tap(direction: str, frame: bytes) -> None:
        frames.append((direction, frame))
        if writer is not None:
            writer.write(frame, stamp(), LINK_OUTGOING if direction == "out" else LINK_VEHICLE)

    async with SimBridge(cfg) as sim, MavLink(f"udpin://127.0.0.1:{port}", clock=clock,
                                              tap=tap) as link:
        flight = Flight(link, fc, clock)
        if during is not None:
            link.add_listener(lambda m: during(flight, sim))
        result = await flight.run()
    if writer is not None:
        writer.close()
    return Flown(result, flight, sim, frames)
