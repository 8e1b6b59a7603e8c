"""The default MQTT vehicle id is the vehicle's sysid (``sys<sysid>``), not our own."""

from __future__ import annotations

import pytest
from offboard_sim import free_udp_port, mission

from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.errors import FlightError
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.offboard.clock import LockstepClock
from quadinv_mav.offboard.flight import Flight, FlightConfig
from sim_bridge.bridge import SimBridge, SimConfig

pytestmark = pytest.mark.io


async def test_default_vehicle_id_is_the_discovered_vehicles_sysid_not_ours() -> None:
    port = free_udp_port()
    # instance 2 = sysid 3, two emulators would be sys1 and sys3
    cfg = SimConfig.from_vehicle_file("sih_quadx", instance=2, api_port=0,
                                      api_target=("127.0.0.1", port), gcs_link=False)
    fc = FlightConfig(vehicle=load_vehicle(vehicle_path("sih_quadx")),
                      gains=load_gains(gains_path("sih_quadx")), mission=mission("hover"))
    clock = LockstepClock()
    async with SimBridge(cfg), MavLink(f"udpin://127.0.0.1:{port}", clock=clock) as link:
        flight = Flight(link, fc, clock)
        with pytest.raises(FlightError, match="after discovery"):
            _ = flight.vehicle_id  # our own sysid (1) would collide with another vehicle's
        await flight.connect()
        assert flight.vehicle_id == "sys3" and link.sysid == 1
        assert Flight(link, fc, clock, vehicle_id="alpha").vehicle_id == "alpha"
