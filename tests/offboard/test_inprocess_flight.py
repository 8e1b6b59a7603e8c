"""In-process flights (quadinv_mav/cli/inprocess_flight.py) against the same flight over MAVLink
in strict lockstep: the same record bit for bit, with and without a link fault."""

from __future__ import annotations

import numpy as np
from offboard_sim import fly_lockstep, mission

from quadinv_mav.cli.demo import emulator_params
from quadinv_mav.cli.inprocess_flight import InProcessFlight
from quadinv_mav.cli.inprocess_link import InProcessLink
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.offboard.flight import FlightConfig, FlightResult
from quadinv_mav.offboard.params import OffboardParams
from sim_bridge.bridge import SimConfig


def fly_inprocess(vehicle: str, mission_name: str,
                  extra: tuple[tuple[str, float], ...] = (),
                  params: OffboardParams | None = None
                  ) -> tuple[InProcessFlight, FlightResult, InProcessLink]:
    veh = load_vehicle(vehicle_path(vehicle))
    gp = gains_path(vehicle)
    fc = FlightConfig(vehicle=veh, gains=load_gains(gp), limits=load_limits(gp),
                      mission=mission(mission_name), params=params or OffboardParams())
    cfg = SimConfig.from_vehicle_file(vehicle, api_port=0, gcs_link=False, lockstep=True,
                                      px4_version=(1, 14, 3),
                                      px4_params=emulator_params(veh.name) + extra)
    link = InProcessLink(cfg)
    flight = InProcessFlight(link, fc)
    return flight, flight.run(), link


def mission_events(events: list[tuple[float, str]]) -> list[tuple[int, str]]:
    """(whole ms from the mission's start, text) of the events from the arming phase on."""
    t0 = next(t for t, e in events if e == "phase mission")
    t_arming = next(t for t, e in events if e == "phase arming")
    return [(round((t - t0) * 1e3), e) for t, e in events if t >= t_arming]


async def test_an_inprocess_flight_gives_the_udp_lockstep_record_bit_for_bit() -> None:
    # paper_case3: the mission flies, the emulator's disturbance is switched on at the
    # mission's start (a parameter set with the stream held) and PX4 takes AUTO.LAND
    ours, res, _ = fly_inprocess("paper", "paper_case3")
    udp = await fly_lockstep("paper", mission("paper_case3"))
    a, b = ours.record.array(), udp.flight.record.array()
    # Known difference (2026-12-18, since AUTO.LAND's held stream is released once it is
    # sent): over UDP the control loop computes one more tick after the mission's end (our
    # landing's first, in_mission 0) before the COMMAND_ACK is taken; in process the ACK
    # comes first. Every mission row is the same; the hand-over's order is still to align.
    assert len(b) - len(a) in (0, 1) and len(a) > 6000
    assert len(a) == len(b) or b[-1, 1] == 0.0
    # column 0: the simulated time the flight began
    assert np.array_equal(a[:, 1:], b[:len(a), 1:], equal_nan=True)
    assert res.mission_completed and udp.result.mission_completed
    assert res.rms_pos_err_m == udp.result.rms_pos_err_m
    # the sequence reaches the same states at the same mission-relative quanta, from the
    # request for Offboard on (the very last event, "phase done", ends a wait whose length
    # over UDP depends on task scheduling)
    ev_a, ev_b = mission_events(ours.events)[:-1], mission_events(udp.flight.events)[:-1]
    assert ev_a == ev_b
    assert ev_a[:3] == [(-8, "phase arming"), (-4, "armed"), (0, "phase mission")]
    assert [e for _, e in ev_a[3:]] == ["emulator disturbance case 3 on",
                                        "lift-off: controller integrators reset",
                                        "land: mission complete", "AUTO.LAND accepted"]
    assert ev_a[-1][0] - ev_a[-2][0] == 4  # AUTO.LAND at the quantum after the decision


async def test_an_inprocess_flight_under_telemetry_latency_flies_as_over_udp() -> None:
    # 12 ms of latency on everything the emulator sends
    lat = (("SIM_FI_LAT_MS", 12.0),)
    # with the latency prediction (offboard/predict.py, on whole microseconds: the same from
    # any start instant)
    p = OffboardParams()
    ours, res, _ = fly_inprocess("paper", "hover", lat, p)
    udp = await fly_lockstep("paper", mission("hover"), extra_px4_params=lat, params=p)
    a, b = ours.record.array(), udp.flight.record.array()
    # our descent ends on the ground waiting for the disarm, whose quantum over UDP depends
    # on wall-clock scheduling under load (at load 12 two UDP flights differed in their last
    # 9 of 5,631 rows, and had 5,630-5,632): the rows up to 0.2 s before the end are the same
    n = min(len(a), len(b)) - 50
    assert n > 4500 and abs(len(a) - len(b)) <= 5
    assert np.array_equal(a[:n, 1:], b[:n, 1:], equal_nan=True)
    texts = [e for _, e in mission_events(ours.events)]
    # the land segment ends on our own touchdown (offboard/ground.py): no AUTO.LAND to wait for
    assert "AUTO.LAND accepted" not in texts and any(e.startswith("touchdown") for e in texts)
    assert texts == [e for _, e in mission_events(udp.flight.events)]
    assert res.mission_completed and res.disarmed


def test_an_inprocess_flight_under_telemetry_loss_repeats_exactly() -> None:
    # over UDP the loss pattern depends on how many packets the emulator sent while it idled
    # before the client came (wall time); in process the flight begins at the same instant
    loss = (("SIM_FI_LOSS", 0.1),)
    f1, r1, link = fly_inprocess("sih_quadx", "hover", loss)
    f2, _, _ = fly_inprocess("sih_quadx", "hover", loss)
    clean, r0, _ = fly_inprocess("sih_quadx", "hover")
    a = f1.record.array()
    assert np.array_equal(a, f2.record.array(), equal_nan=True)  # column 0 included
    assert link.sim.faults.dropped > 500
    assert r1.mission_completed and r0.mission_completed
    # the lost samples change the flight (the tracker flies on older state), not its outcome
    assert not np.array_equal(a[:, 5:8], clean.record.array()[:, 5:8])
    assert max(r1.rms_pos_err_m) < 0.05
