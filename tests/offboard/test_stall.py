"""A stalled control step on the wall clock: the watchdog thread keeps the stream going, the gap
is counted and logged."""

from __future__ import annotations

import logging
import time

import pytest
from offboard_sim import free_udp_port, mission

from quadinv_mav.cli.demo import emulator_params
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.controller import DynamicInversionController
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.offboard import flight as flight_module
from quadinv_mav.offboard.clock import WallClock
from quadinv_mav.offboard.flight import Flight, FlightConfig
from quadinv_mav.offboard.params import OffboardParams
from sim_bridge.bridge import SimBridge, SimConfig

pytestmark = [pytest.mark.io, pytest.mark.slow]

SHORT = {"mission": {"name": "short", "segment": [
    {"to_position_ned_m": [0.0, 0.0, -1.0], "duration_s": 2.0}, {"hover_s": 1.5},
    {"land": True, "speed_m_s": 1.0}]}}


async def test_a_stalled_controller_step_is_counted_and_the_flight_still_lands(
        monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    calls = [0]

    class StallingController:
        """The real controller, with one 60 ms stall (the compiled class cannot be patched)."""

        def __init__(self, *args: object) -> None:
            self._ctl = DynamicInversionController(*args)  # type: ignore[arg-type]

        def update(self, t_s, state, ref):  # type: ignore[no-untyped-def]
            calls[0] += 1
            if calls[0] == 300:  # 1.2 s into the mission: a 60 ms stall (15 periods)
                time.sleep(0.060)
            return self._ctl.update(t_s, state, ref)

        def __getattr__(self, name: str) -> object:
            return getattr(self._ctl, name)

    monkeypatch.setattr(flight_module, "DynamicInversionController", StallingController)
    port = free_udp_port()
    cfg = SimConfig.from_vehicle_file("sih_quadx", api_port=0, api_target=("127.0.0.1", port),
                                      gcs_link=False, lockstep=False,
                                      px4_params=emulator_params("sih_quadx"))
    veh = load_vehicle(vehicle_path("sih_quadx"))
    gp = gains_path("sih_quadx")
    fc = FlightConfig(vehicle=veh, gains=load_gains(gp), limits=load_limits(gp),
                      mission=mission(SHORT), params=OffboardParams())
    clock = WallClock()
    caplog.set_level(logging.WARNING, logger="quadinv_mav.offboard")
    async with SimBridge(cfg), MavLink(f"udpin://127.0.0.1:{port}", clock=clock) as link:
        res = await Flight(link, fc, clock).run()
    assert calls[0] > 300
    assert res.missed_deadlines >= 10  # the 60 ms gap alone is 14 periods
    assert any("missed deadlines" in r.message for r in caplog.records)
    # the watchdog thread sent hold setpoints through the stall, once per period after 12 ms
    # (12 at best; thread wake-ups are late on a loaded host), and not all flight long
    assert 5 <= res.watchdog_sends <= 200, res.watchdog_sends
    assert any("watchdog thread keeps the setpoint stream alive" in r.message
               for r in caplog.records)
    assert res.mission_completed and res.landed and res.disarmed
