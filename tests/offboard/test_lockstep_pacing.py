"""Lockstep pacing: one setpoint in flight per step, also after a late tick acknowledgement."""

from __future__ import annotations

import asyncio

import pytest

from quadinv_mav.offboard.clock import LockstepClock


class _SysTime:
    def __init__(self, t_ms: int) -> None:
        self.time_boot_ms = t_ms

    def get_type(self) -> str:
        return "SYSTEM_TIME"


def _ack_later(c: LockstepClock, delay_s: float, t_ms: int) -> None:
    asyncio.get_running_loop().call_later(delay_s, c.on_message, _SysTime(t_ms))


async def test_a_late_acknowledgement_and_the_resends_are_both_waited_for() -> None:
    c = LockstepClock()
    assert not await c.wait_grant(0.02)  # the first setpoint's tick is late: re-send
    assert c.resends_in_flight == 1
    _ack_later(c, 0.001, 4)  # the late one
    _ack_later(c, 0.03, 8)  # the re-sent one's, well after
    assert await c.wait_grant(1.0)
    # the step after this one sees the state after both quanta, nothing is in flight
    assert c.now() == pytest.approx(0.008) and c.acks == 2 and c.resends_in_flight == 0


async def test_two_acknowledgements_parsed_together_count_as_two_ticks() -> None:
    c = LockstepClock()
    assert not await c.wait_grant(0.02)
    loop = asyncio.get_running_loop()
    loop.call_soon(c.on_message, _SysTime(4))
    loop.call_soon(c.on_message, _SysTime(8))
    t0 = loop.time()
    assert await c.wait_grant(1.0) and c.now() == pytest.approx(0.008)
    assert loop.time() - t0 < 0.5  # no wait for a third tick


async def test_a_lost_setpoint_costs_one_timeout_and_leaves_nothing_in_flight() -> None:
    c = LockstepClock()
    assert not await c.wait_grant(0.02)  # lost
    _ack_later(c, 0.001, 4)  # only the re-send's tick comes
    assert await c.wait_grant(0.05)
    assert c.now() == pytest.approx(0.004) and c.resends_in_flight == 0
    _ack_later(c, 0.001, 8)  # back to one tick per setpoint
    assert await c.wait_grant(1.0) and c.now() == pytest.approx(0.008) and c.acks == 2


async def test_the_repeated_1_hz_system_time_is_not_a_grant() -> None:
    c = LockstepClock()
    _ack_later(c, 0.001, 4)
    assert await c.wait_grant(1.0)
    _ack_later(c, 0.001, 4)  # same time: not a tick
    assert not await c.wait_grant(0.05) and c.resends_in_flight == 1


@pytest.mark.io
@pytest.mark.slow
async def test_after_a_late_tick_the_setpoints_follow_the_state_they_were_computed_on() -> None:
    """The emulator's acknowledgements are held back 0.15 s of wall time once mid-mission
    (longer than the 0.1 s tick timeout, so a setpoint is re-sent) and then come in order;
    afterwards every control step must still be computed on the emulator's current time."""
    from offboard_sim import free_udp_port, mission

    from quadinv_mav.cli.demo import emulator_params
    from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
    from quadinv_mav.control.gains import gains_path, load_gains
    from quadinv_mav.control.limits import load_limits
    from quadinv_mav.mavlink.link import MavLink
    from quadinv_mav.offboard.flight import Flight, FlightConfig
    from sim_bridge.bridge import SimBridge, SimConfig

    port = free_udp_port()
    veh = load_vehicle(vehicle_path("sih_quadx"))
    cfg = SimConfig.from_vehicle_file("sih_quadx", api_port=0, api_target=("127.0.0.1", port),
                                      gcs_link=False, px4_params=emulator_params(veh.name))
    gp = gains_path("sih_quadx")
    hop = mission({"mission": {"name": "hop", "segment": [
        {"to_position_ned_m": [0.0, 0.0, -1.0], "duration_s": 2.0}, {"hover_s": 2.0}]}})
    fc = FlightConfig(vehicle=veh, gains=load_gains(gp), limits=load_limits(gp), mission=hop)
    clock = LockstepClock()
    loop = asyncio.get_running_loop()
    lag: list[float] = []  # emulator time - our step's time, at each control send
    held: list[object] | None = None
    ticks_in_mission = [0]
    async with SimBridge(cfg) as sim, MavLink(f"udpin://127.0.0.1:{port}", clock=clock) as link:
        flight = Flight(link, fc, clock)
        link.remove_listener(clock.on_message)

        def release() -> None:
            nonlocal held
            msgs, held = held or [], None
            for i, m in enumerate(msgs):  # in order, in separate loop iterations
                loop.call_later(0.002 * i, clock.on_message, m)

        def delayed_clock(msg: object) -> None:
            nonlocal held
            if held is not None:
                held.append(msg)
                return
            if flight.phase == "mission" and msg.get_type() == "SYSTEM_TIME":  # type: ignore[attr-defined]
                ticks_in_mission[0] += 1
                if ticks_in_mission[0] == 300:
                    held = [msg]
                    loop.call_later(0.15, release)
                    return
            clock.on_message(msg)

        link.add_listener(delayed_clock)
        send = flight._send

        def checked_send(sp, t, *, pace, fresh=False):  # type: ignore[no-untyped-def]
            send(sp, t, pace=pace, fresh=fresh)
            if pace and flight.phase == "mission":
                lag.append(sim.time_s - t)

        flight._send = checked_send  # type: ignore[method-assign]
        result = await flight.run()
    assert result.mission_completed and result.landed and ticks_in_mission[0] > 300
    assert len(lag) > 900
    assert max(abs(x) for x in lag) < 1e-6, sorted(set(round(x, 4) for x in lag))


async def test_resync_drains_a_setpoint_in_flight_that_an_idle_grant_hid() -> None:
    c = LockstepClock()
    _ack_later(c, 0.001, 4)
    assert await c.wait_grant(1.0)
    c.resync()  # armed now: a stray setpoint may still be in flight
    _ack_later(c, 0.001, 8)
    _ack_later(c, 0.02, 12)  # it was: its tick comes too and is waited for
    assert await c.wait_grant(1.0) and c.now() == pytest.approx(0.012)
    c.resync()
    _ack_later(c, 0.001, 16)  # nothing stray this time: one timeout, then on
    assert await c.wait_grant(0.05) and c.now() == pytest.approx(0.016)
    assert c.resends_in_flight == 0
