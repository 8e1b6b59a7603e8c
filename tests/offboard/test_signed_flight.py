"""A flight over a signed link: the real Flight against a --require-signing emulator in
lockstep, and the same flight refused cleanly when the keys differ."""

from __future__ import annotations

import pytest
from testkit import free_udp_port

from quadinv_mav.cli.demo import emulator_params
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.control.mission import mission_from_mapping
from quadinv_mav.errors import LinkError
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.mavlink.signing import SigningKey, SigningState
from quadinv_mav.offboard.clock import LockstepClock
from quadinv_mav.offboard.flight import Flight, FlightConfig
from sim_bridge.bridge import SimBridge, SimConfig

pytestmark = pytest.mark.io

KEY = SigningKey(bytes.fromhex("5a" * 16 + "c3" * 16))
HOP = {"name": "hop", "segment": [{"to_position_ned_m": [0.0, 0.0, -1.0], "duration_s": 2.0},
                                  {"hover_s": 1.0}, {"land": True, "speed_m_s": 0.5}]}


def _configs(port: int, sim_key: SigningKey | None) -> tuple[SimConfig, FlightConfig]:
    """The emulator grants itself time only after 0.5 s without a setpoint (default 20 ms):
    a stall of this shared host mid-pre-stream then cannot slip in quanta without ticks, which
    the flight would read as a slower lockstep rate ("--rate 250 Hz is faster than ...")."""
    veh = load_vehicle(vehicle_path("sih_quadx"))
    sim = SimConfig.from_vehicle_file("sih_quadx", api_port=0, api_target=("127.0.0.1", port),
                                      gcs_link=False, lockstep=True,
                                      px4_params=emulator_params(veh.name),
                                      signing_key=sim_key, require_signing=True,
                                      idle_grant_s=0.5)
    gp = gains_path("sih_quadx")
    fc = FlightConfig(vehicle=veh, gains=load_gains(gp), limits=load_limits(gp),
                      mission=mission_from_mapping(HOP), discover_timeout_s=1.0)
    return sim, fc


async def test_a_signed_flight_completes() -> None:
    port = free_udp_port()
    sim_cfg, fc = _configs(port, KEY)
    clock = LockstepClock()
    frames: list[tuple[str, bytes]] = []
    async with SimBridge(sim_cfg) as sim, MavLink(
            f"udpin://127.0.0.1:{port}", clock=clock, signing=SigningState(KEY),
            tap=lambda d, b: frames.append((d, b))) as link:
        result = await Flight(link, fc, clock).run()
    assert result.mission_completed and result.landed and result.disarmed, result.failsafe
    assert max(result.max_pos_err_m) < 0.05
    assert sim.signing.rejected == {} and link.rx_rejected == {}
    assert sim.signing.accepted_signed >= result.setpoints_sent > 750
    assert sim.signing.accepted_unsigned == 0
    # the tlog tap saw every frame signed, both ways, as it went over the wire
    assert len(frames) > 2000
    assert all(f[0] == 0xFD and f[2] & 1 for _, f in frames)


async def test_a_flight_with_the_wrong_key_stops_at_discovery_and_says_why() -> None:
    port = free_udp_port()
    sim_cfg, fc = _configs(port, KEY)
    clock = LockstepClock()
    wrong = SigningState(SigningKey(bytes(32 * [7])))
    async with SimBridge(sim_cfg) as sim, MavLink(f"udpin://127.0.0.1:{port}", clock=clock,
                                                  signing=wrong) as link:
        with pytest.raises(LinkError, match=r"no autopilot heartbeat.*rejected by signing: "
                                            r"\d+ bad signature \(is the key the autopilot's"):
            await Flight(link, fc, clock).run()
    assert not sim.armed and sim.signing.accepted_signed == 0
    assert link.rx_rejected["bad_signature"] > 0 and link.rx_count == {}  # nothing got through
