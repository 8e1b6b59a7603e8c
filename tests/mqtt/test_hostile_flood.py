"""Isolation: a hostile MQTT flood during a lockstep flight changes nothing in the flight.

The same lockstep flight (sim_bridge, ``offboard.Flight``, the MqttAdapter as sink and intake
on a real mosquitto) is flown twice in this test: once while another process publishes
``FLOOD_N`` hostile command payloads (``quadinv_mav.mqtt.flood``: 200 kB bodies, missions of
3000-5000 waypoints, garbage, NaN, nesting, commands the flight refuses, over eleven client
topics) and once without. Over the same window of simulated time both flights have the same
tracking errors and the same missed deadlines, no event, and every payload got its ack.
The flood's publisher and the broker run at +10 niceness: they stand for other machines.
Waits are on messages and on the flood process, not on wall-clock sleeps.
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mqtt_testkit import Broker, observer
from testkit import free_udp_port

from quadinv_mav.cli.demo import emulator_params
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.control.mission import mission_from_mapping
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.mqtt.adapter import MqttAdapter, MqttSummary
from quadinv_mav.offboard.clock import LockstepClock
from quadinv_mav.offboard.flight import Flight, FlightConfig, FlightResult

pytestmark = [pytest.mark.io, pytest.mark.mqtt, pytest.mark.slow]

sim_bridge = pytest.importorskip("sim_bridge")

FLOOD_N = 10_000
ATTACKER_NICE = 10
"""Niceness added to the flood's publisher and the broker: on a vehicle they are other
machines; here they would otherwise take CPU time from the flight that no MQTT client of it
costs (docs/BENCHMARKS.md, "MQTT isolation", has the wall-clock figures without it)."""
CMD, ACK, STATE = "quadinv/sys1/cmd", "quadinv/sys1/ack", "quadinv/sys1/state"
MISSION = {"name": "moves then hover", "segment": [
    {"to_position_ned_m": [0.0, 0.0, -3.0], "duration_s": 3.0},
    {"to_position_ned_m": [2.0, 1.0, -4.0], "duration_s": 3.0},
    {"to_position_ned_m": [-1.0, 2.0, -3.0], "duration_s": 3.0, "yaw_deg": 45.0},
    {"hover_s": 600.0}]}


@dataclass
class Run:
    window_s: tuple[float, float]
    """Mission time (simulated, since the mission's first tick) the comparison covers."""
    rows: np.ndarray
    """The flight record, its time column in mission time."""
    missed_in_window: int
    events_in_window: list[tuple[float, str]]
    result: FlightResult
    summary: MqttSummary
    flood: dict[str, Any] | None
    connects: int


@pytest.fixture
def roomy_broker(tmp_path: Path) -> Any:
    # The flood process counts 10k acks; the broker must not drop any for a slow reader
    # (mosquitto keeps 1000 QoS 1 messages per client by default).
    # nice: the broker, like the attacker, stands for another machine (they share this one's
    # two cores with the flight only because the test runs everything here)
    b = Broker(tmp_path, extra_conf=("max_queued_messages 0",), nice=ATTACKER_NICE)
    b.start()
    try:
        yield b
    finally:
        b.stop()


async def run_flood(broker: Broker, n: int) -> dict[str, Any]:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "quadinv_mav.mqtt.flood", "--port", str(broker.port),
        "--cmd-topic", CMD, "--ack-topic", ACK, "-n", str(n),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        preexec_fn=lambda: os.nice(ATTACKER_NICE) and None)
    out, err = await proc.communicate()
    assert proc.returncode == 0, err.decode()[-2000:]
    report: dict[str, Any] = json.loads(out)
    return report


async def fly(broker: Broker, *, flood_n: int, until_s: float | None) -> Run:
    """One flight; the window starts 1 s into the mission, with the flood (if any), and ends
    ``until_s`` (else 1 s after the flood's last ack) into the mission (simulated time)."""
    port = free_udp_port()
    vehicle = load_vehicle(vehicle_path("sih_quadx"))
    # idle_grant_s: before arming the emulator grants quanta itself when no setpoint came for
    # that long (wall); 1 s keeps a loaded machine from adding one, so both flights match
    cfg = sim_bridge.SimConfig.from_vehicle_file(
        "sih_quadx", lockstep=True, api_port=0, api_target=("127.0.0.1", port), gcs_link=False,
        px4_params=emulator_params(vehicle.name), idle_grant_s=1.0)
    gains = gains_path("sih_quadx")
    clock = LockstepClock()
    flood: dict[str, Any] | None = None
    async with sim_bridge.SimBridge(cfg), \
            MavLink(f"udpin://127.0.0.1:{port}", clock=clock) as link:
        flight = Flight(link, FlightConfig(
            vehicle=vehicle, gains=load_gains(gains), limits=load_limits(gains),
            mission=mission_from_mapping({"mission": MISSION})), clock, vehicle_id="sys1")
        # the observer takes only the state: acks and commands are the flood process's
        async with MqttAdapter(broker.url, "sys1", flight, state_hz=20.0) as adapter, \
                observer(broker, STATE) as (_, obs):
            flight.sinks = (adapter,)
            task = asyncio.create_task(flight.run(), name="flight")

            def t_mission() -> float:
                # when the mission starts after arming depends on how the sequence's
                # commands interleave with the ticks: the same flight is the same in
                # mission time
                run = flight.seq.run
                return clock.now() - run.t0_s if run is not None else -1.0

            async def until(pred: Any) -> None:
                await obs.wait_for(lambda m: task.done() or bool(pred()), timeout_s=300)
                if task.done():
                    task.result()  # a flight that ended early fails here with its error
                    raise AssertionError("the flight ended before the test was over")

            try:
                await until(lambda: flight.phase == "mission" and t_mission() > 1.0)
                start_s, missed0, n_events = t_mission(), flight.monitor.missed, len(flight.events)
                if flood_n:
                    flood = await run_flood(broker, flood_n)
                end_s = until_s if until_s is not None else t_mission() + 1.0
                await until(lambda: t_mission() >= end_s)
                missed = flight.monitor.missed - missed0
                events = flight.events[n_events:]
                rows = flight.record.array()
                assert flight.seq.run is not None
                rows[:, 0] -= flight.seq.run.t0_s - flight._t_start
            finally:
                if not task.done():
                    flight.request_land("test over")
                    async with asyncio.timeout(120):
                        await asyncio.wait([task])
    return Run((start_s, end_s), rows, missed, events, task.result(), adapter.summary(), flood,
               adapter.link.stats.connects)


def errors_m(rows: np.ndarray, window_s: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis RMS and max |reference - position| over the rows in ``window_s``."""
    m = rows[(rows[:, 0] >= window_s[0]) & (rows[:, 0] <= window_s[1])]
    err = m[:, 2:5] - m[:, 5:8]
    return np.sqrt(np.mean(err * err, axis=0)), np.max(np.abs(err), axis=0)


def in_window(rows: np.ndarray, window_s: tuple[float, float]) -> dict[int, np.ndarray]:
    """The rows of ``window_s`` by control tick (mission time / 4 ms, rounded)."""
    m = rows[(rows[:, 0] >= window_s[0]) & (rows[:, 0] <= window_s[1])]
    return {round(r[0] / 0.004): r for r in m}


async def test_a_hostile_flood_during_a_lockstep_flight_changes_nothing_and_is_all_acked(
        roomy_broker: Broker) -> None:
    hostile = await fly(roomy_broker, flood_n=FLOOD_N, until_s=None)
    quiet = await fly(roomy_broker, flood_n=0, until_s=hostile.window_s[1])
    # the quiet one's window starts a tick or two later (polled on telemetry): it covers the
    # hostile one's from its second second on
    window = (max(hostile.window_s[0], quiet.window_s[0]), hostile.window_s[1])
    assert hostile.flood is not None
    rms_h, max_h = errors_m(hostile.rows, window)
    rms_q, max_q = errors_m(quiet.rows, window)
    print(f"\nflood {hostile.flood['acked']} acks in {hostile.flood['acked_s']:.1f} s "
          f"({hostile.flood['payloads_per_s']:.0f}/s), window {window[0]:.2f}-{window[1]:.2f}"
          f" s; missed {hostile.missed_in_window} vs {quiet.missed_in_window}; rms "
          f"{rms_h} vs {rms_q} m; max {max_h} vs {max_q} m; {hostile.summary}")
    ticks_h, ticks_q = in_window(hostile.rows, window), in_window(quiet.rows, window)
    common = sorted(set(ticks_h) & set(ticks_q))
    # reference and position NED (columns 2-7), tick by tick
    worst_m = max(float(np.max(np.abs(ticks_h[k][2:8] - ticks_q[k][2:8]))) for k in common)
    print(f"{len(common)} common ticks of {len(ticks_h)}, {len(ticks_q)}; "
          f"largest difference {worst_m:.3g} m")
    # every payload answered, none accepted, and the adapter agrees
    assert hostile.flood["sent"] == FLOOD_N and hostile.flood["acked"] == FLOOD_N
    assert hostile.flood["statuses"] == {"rejected": FLOOD_N}
    s = hostile.summary
    assert s.commands_received == FLOOD_N and s.commands_applied == 0
    assert s.acks_sent == FLOOD_N and s.acks_delivered == FLOOD_N and s.acks_undelivered == 0
    assert hostile.connects == 1  # taken in its stride: no reconnect, no ack sent twice
    # the flood lay inside the window: it started at its beginning, its last ack came 1 s
    # before its end (simulated time)
    assert window[1] - window[0] > 1.0
    # the same flight: same tracking errors over the window, to the micrometre, the same
    # missed deadlines (none) and no event (no stale-telemetry hold, no failsafe)
    assert len(common) >= len(ticks_h) - 2  # the same ticks, but for the window's edges
    assert worst_m == 0.0  # the very same flight, tick by tick
    np.testing.assert_allclose(rms_h, rms_q, rtol=0, atol=1e-6)
    np.testing.assert_allclose(max_h, max_q, rtol=0, atol=1e-6)
    assert max(max_h) < 0.3  # it did fly its hover well, both times
    assert hostile.missed_in_window == quiet.missed_in_window == 0
    assert hostile.events_in_window == [] and quiet.events_in_window == []
    for run in (hostile, quiet):
        assert run.result.failsafe == "test over"  # landed when asked, nothing before
        assert run.result.landed and run.result.disarmed
    assert quiet.summary.commands_received == 0 and quiet.summary.acks_sent == 0
