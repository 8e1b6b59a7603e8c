"""End-to-end: the offboard loop flies sim_bridge over real UDP in lockstep."""

from __future__ import annotations

import numpy as np
import pytest
from offboard_sim import fly_lockstep, mission
from pymavlink.dialects.v20 import common as mavlink2

from quadinv_mav.errors import FlightError
from quadinv_mav.offboard.flight import Flight
from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.record import COLUMNS
from sim_bridge.bridge import SimBridge

pytestmark = [pytest.mark.io, pytest.mark.slow]

CM = 0.01


@pytest.mark.parametrize("output", ["rates", "actuators"])
async def test_paper_case1_on_the_paper_vehicle_tracks_within_1_cm(output: str) -> None:
    # tick_timeout_s 1 s: a tick acknowledgement later than the default 0.1 s of wall time (a
    # stall of this shared test host) makes the loop re-send, the re-sent setpoint holds for
    # one more quantum, and that is (rightly) one missed deadline; this test is not about that
    f = await fly_lockstep("paper", mission("paper_case1"), output=output,
                           params=OffboardParams(tick_timeout_s=1.0))
    r = f.result
    assert all(e <= 1 * CM for e in r.rms_pos_err_m), r.rms_pos_err_m
    assert r.mission_completed and r.landed and r.disarmed and not r.failsafe
    assert r.missed_deadlines == 0
    assert r.loop_rate_hz == pytest.approx(250.0, rel=0.01)
    assert f.sim.armed is False and f.sim.landed


def _scaled_case1(scale: float) -> dict[str, object]:
    return {"mission": {"name": f"paper_case1_x{scale:g}", "start_position_ned_m": [0, 0, 0],
                        "segment": [{"to_position_ned_m": [20 * scale, -5 * scale, -10 * scale],
                                     "duration_s": 20.0}, {"hover_s": 5.0}]}}


@pytest.mark.parametrize("output", ["rates", "actuators"])
async def test_case1_path_scaled_to_the_sih_quadx_tracks_within_2_cm(output: str) -> None:
    f = await fly_lockstep("sih_quadx", mission(_scaled_case1(0.5)), output=output)
    r = f.result
    assert all(e <= 2 * CM for e in r.rms_pos_err_m), r.rms_pos_err_m
    assert r.mission_completed and r.landed and r.disarmed


@pytest.mark.parametrize(("vehicle", "flight", "latency_ms", "rms_m"), [
    # with the latency prediction (offboard/predict.py), measured 2026-12-18: sih_quadx hover
    # 0.77 mm RMS (z) at 50 ms (43 mm without it); the paper's vehicle, which diverged from
    # about 20 ms without it (docs/OFFBOARD.md), 0.055 mm at 50 ms; bounds 3x
    ("sih_quadx", "hover", 50.0, 2.5e-3),
    ("paper", "paper_case1", 50.0, 0.2e-3)])
async def test_telemetry_arriving_late_still_flies_within_each_vehicles_margin(
        vehicle: str, flight: str, latency_ms: float, rms_m: float) -> None:
    """SIM_FI_LAT_MS delays every telemetry frame by that much simulated time: the controller
    works on state that old, deterministically."""
    f = await fly_lockstep(vehicle, mission(flight), extra_px4_params=(
        ("SIM_FI_LAT_MS", latency_ms),), params=OffboardParams(tick_timeout_s=1.0))
    r = f.result
    assert r.mission_completed and r.landed and r.disarmed and not r.failsafe
    assert all(e <= rms_m for e in r.rms_pos_err_m), r.rms_pos_err_m


async def test_every_flight_streams_setpoints_of_the_chosen_mode_and_records_both_ways() -> None:
    f = await fly_lockstep("sih_quadx", mission("hover"))
    out_ids = {b[7] | b[8] << 8 | b[9] << 16 for d, b in f.tlog if d == "out" and b[0] == 0xFD}
    in_ids = {b[7] | b[8] << 8 | b[9] << 16 for d, b in f.tlog if d == "in" and b[0] == 0xFD}
    assert mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET in out_ids
    assert mavlink2.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET not in out_ids
    assert mavlink2.MAVLINK_MSG_ID_HEARTBEAT in out_ids
    assert {mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
            mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION} <= in_ids
    rates = f.result.telemetry_rates_hz
    assert rates["LOCAL_POSITION_NED"] == pytest.approx(250.0, rel=0.02)
    assert f.result.landed and f.result.disarmed


async def test_offboard_is_accepted_without_a_prestream_as_on_px4() -> None:
    """offboardCheck.cpp: a setpoint younger than COM_OF_LOSS_T is enough (no 1 s stream)."""
    f = await fly_lockstep("sih_quadx", mission("hover"), params=OffboardParams(prestream_s=0.0))
    assert f.result.mission_completed and f.result.landed and f.result.disarmed


async def test_actuator_output_is_refused_on_px4_1_14() -> None:
    with pytest.raises(FlightError, match=r"not possible on PX4 1\.14\.3"):
        await fly_lockstep("sih_quadx", mission("hover"), output="actuators",
                           px4_version=(1, 14, 3))


async def test_telemetry_loss_holds_then_lands_within_its_bound() -> None:
    p = OffboardParams(telemetry_timeout_s=0.2, stale_land_after_s=1.0)
    start: list[float] = []

    def cut(flight: Flight, sim: SimBridge) -> None:
        if not start and flight.phase == "mission" and flight.clock.now() > 8.0:
            start.append(flight.clock.now() - flight._t_start)
            sim.params.set("SIM_FI_TLM_OFF", 3.0)

    f = await fly_lockstep("sih_quadx", mission("hover"), params=p, during=cut)
    ev = dict((what.split(":")[0], t) for t, what in f.result.events)
    assert start and "hold" in ev and "land" in ev
    tick = 1 / 250
    assert 0.2 <= ev["hold"] - start[0] <= 0.2 + 2 * tick
    assert 1.2 <= ev["land"] - start[0] <= 1.2 + 2 * tick
    assert f.result.failsafe.startswith("telemetry stale")
    assert not f.result.mission_completed
    assert f.result.landed and f.result.disarmed  # PX4 Land on its own estimate


async def test_a_land_request_mid_mission_lands_and_disarms() -> None:
    # what Ctrl-C does (the CLI's SIGINT handler calls request_land; see test_cli)
    def interrupt(flight: Flight, sim: SimBridge) -> None:
        if flight.phase == "mission" and flight.clock.now() - flight._t_start > 5.0:
            flight.request_land("Ctrl-C")

    f = await fly_lockstep("sih_quadx", mission("hover"), during=interrupt)
    assert f.result.failsafe == "Ctrl-C" and not f.result.mission_completed
    assert f.result.landed and f.result.disarmed
    assert f.sim.truth.position_ned_m[2] == pytest.approx(0.0, abs=0.05)


@pytest.mark.parametrize("output", ["rates", "actuators"])
async def test_paper_case3_disturbance_is_applied_by_the_emulator_from_mission_start(
        output: str) -> None:
    f = await fly_lockstep("paper", mission("paper_case3"), output=output)
    assert f.sim.params["SIM_DIST_CASE"] == 3
    r = f.result
    assert r.mission_completed and r.landed and r.disarmed and not r.failsafe
    assert any("disturbance case 3 on" in what for _t, what in r.events)
    assert r.rms_pos_err_m[2] > 1e-4  # the sin(5t) N force is felt in z
    assert all(e <= 1 * CM for e in r.rms_pos_err_m), r.rms_pos_err_m


# 2 s on the ground with the reference 0.3 m below it (the z integral winds down to its clamp
# and the observer learns the ground's reaction), then a climb to 2 m
_GROUND_THEN_CLIMB = {"mission": {
    "name": "ground_then_climb", "start_position_ned_m": [0.0, 0.0, 0.3],
    "segment": [{"hover_s": 2.0}, {"to_position_ned_m": [0.0, 0.0, -2.0], "duration_s": 5.0},
                {"hover_s": 3.0}]}}


async def test_the_controller_is_reset_at_lift_off() -> None:
    """What the integrators and the observer learnt on the ground is dropped at the tick the
    vehicle is 5 cm up: the thrust steps there by what the wound-up z integral held back.
    Measured at 562ea4e (2026-12-18): +1.805 N at that tick with the reset, -0.005 N (a smooth
    thrust) with ``ctl.reset()`` removed; the largest step while on the ground is 0.516 N."""
    f = await fly_lockstep("paper", mission(_GROUND_THEN_CLIMB),
                           params=OffboardParams(tick_timeout_s=1.0))
    assert [w for _t, w in f.result.events if w.startswith("lift-off")]
    a = f.flight.record.array()
    thrust, pos_d = a[:, COLUMNS.index("thrust_n")], a[:, COLUMNS.index("pos_d_m")]
    k = int(np.argmax(pos_d < -0.05))  # the first tick 5 cm above the ground (home z = 0)
    assert k > 400  # after the 2 s on the ground at 250 Hz
    step = thrust[k] - thrust[k - 1]
    ground = float(np.max(np.abs(np.diff(thrust[:k]))))
    assert step > 0.5 * 1.805 and step > 1.5 * ground, (step, ground)
    assert f.result.landed and f.result.disarmed


async def test_a_loop_slower_than_the_lockstep_quantum_holds_its_setpoint_between_steps() -> None:
    f = await fly_lockstep("sih_quadx", mission("hover"), params=OffboardParams(rate_hz=125.0))
    r = f.result
    assert r.loop_rate_hz == pytest.approx(125.0, rel=0.01)
    assert r.missed_deadlines == 0
    assert r.setpoints_sent > 1.9 * len(f.flight.record.rows)  # every quantum still granted
    assert all(e <= 2 * CM for e in r.rms_pos_err_m) and r.landed and r.disarmed


@pytest.mark.parametrize("fault", [("SIM_FI_LOSS", 0.2), ("SIM_FI_IN_LOSS", 0.02)])
async def test_a_lossy_link_still_flies_hover_within_2_cm(fault: tuple[str, float]) -> None:
    # 20 % of the telemetry lost, or 2 % of our setpoints: re-sent after tick_timeout_s
    f = await fly_lockstep("sih_quadx", mission("hover"), extra_px4_params=(fault,))
    r = f.result
    assert r.mission_completed and r.landed and r.disarmed and not r.failsafe
    assert all(e <= 2 * CM for e in r.rms_pos_err_m), r.rms_pos_err_m


async def test_a_rate_above_the_lockstep_quantum_rate_is_refused_before_arming() -> None:
    with pytest.raises(FlightError, match=r"--rate 500 Hz is faster than the emulator's "
                                          r"lockstep rate \(250 Hz"):
        await fly_lockstep("sih_quadx", mission("hover"), params=OffboardParams(rate_hz=500.0))


async def test_a_second_flight_on_a_running_emulator_times_itself_from_its_own_stream() -> None:
    # lockstep time is unknown until the first tick of our stream: the flight's times (events,
    # record, duration) count from there, not from the emulator's boot
    from offboard_sim import free_udp_port

    from quadinv_mav.cli.demo import emulator_params
    from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
    from quadinv_mav.control.gains import gains_path, load_gains
    from quadinv_mav.control.limits import load_limits
    from quadinv_mav.mavlink.link import MavLink
    from quadinv_mav.offboard.clock import LockstepClock
    from quadinv_mav.offboard.flight import FlightConfig
    from sim_bridge.bridge import SimConfig

    short = mission({"mission": {"name": "short", "segment": [
        {"to_position_ned_m": [0.0, 0.0, -1.0], "duration_s": 2.0}, {"hover_s": 1.0},
        {"land": True, "speed_m_s": 1.0}]}})
    port = free_udp_port()
    cfg = SimConfig.from_vehicle_file("sih_quadx", api_port=0, api_target=("127.0.0.1", port),
                                      gcs_link=False, lockstep=True,
                                      px4_params=emulator_params("sih_quadx"))
    gp = gains_path("sih_quadx")
    fc = FlightConfig(vehicle=load_vehicle(vehicle_path("sih_quadx")), gains=load_gains(gp),
                      limits=load_limits(gp), mission=short)
    results = []
    async with SimBridge(cfg) as sim:
        for _ in range(2):
            clock = LockstepClock()
            async with MavLink(f"udpin://127.0.0.1:{port}", clock=clock) as link:
                results.append(await Flight(link, fc, clock).run())
        assert sim.time_s > results[0].duration_s + results[1].duration_s - 1.0
    for r in results:
        assert r.mission_completed and r.landed and r.disarmed
        # every simulated second of the flight carries our 250 Hz stream
        assert r.duration_s == pytest.approx(r.setpoints_sent / 250.0, rel=0.05)
        lift = [t for t, what in r.events if what.startswith("lift-off")]
        assert lift and 1.2 <= lift[0] <= 4.0  # after the 1.2 s pre-stream
    assert results[1].duration_s == pytest.approx(results[0].duration_s, abs=0.5)


async def test_the_autopilot_leaving_offboard_mid_mission_ends_it_with_a_landing() -> None:
    # a GCS (or a PX4 failsafe) switches to Hold: seen at the next heartbeat, we land
    from sim_bridge.modes import Mode

    switched: list[float] = []

    def switch(flight: Flight, sim: SimBridge) -> None:
        if not switched and flight.phase == "mission" and flight.clock.now() \
                - flight._t_start > 6.0:
            switched.append(flight.clock.now() - flight._t_start)
            sim.autopilot.commander.set_mode(sim.time_s, Mode.HOLD)

    f = await fly_lockstep("sih_quadx", mission("hover"), during=switch)
    r = f.result
    assert switched and r.failsafe.startswith("the autopilot left OFFBOARD (mode HOLD)")
    land = [t for t, what in r.events if what.startswith("land:")]
    assert land and 0.0 < land[0] - switched[0] <= 1.0 + 2 / 250  # the 1 Hz heartbeat
    assert not r.mission_completed and r.landed and r.disarmed


async def test_a_lockstep_emulator_that_dies_mid_mission_ends_the_flight_with_an_error() -> None:
    # its simulated time stops for ever: no staleness can be seen on it, the wall-time
    # silence of the tick acknowledgements ends the flight (and its landing wait)
    gone: list[bool] = []

    def kill(flight: Flight, sim: SimBridge) -> None:
        if not gone and flight.phase == "mission" and flight.clock.now() - flight._t_start > 5:
            gone.append(True)
            assert sim.api.transport is not None
            sim.api.transport.close()  # the emulator's API socket: nothing in, nothing out

    with pytest.raises(FlightError, match=r"lockstep: no tick acknowledgement for 1 s of wall "
                                          r"time: the emulator stopped"):
        await fly_lockstep("sih_quadx", mission("hover"), during=kill,
                           params=OffboardParams(lockstep_silence_s=1.0))
    assert gone
