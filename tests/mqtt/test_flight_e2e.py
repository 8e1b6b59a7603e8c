"""End to end: a lockstep flight against the emulator, driven and watched over MQTT.

The flight (``offboard.Flight``, the real VehicleCommander) flies sim_bridge in lockstep, so
simulated time only advances with the control loop; the MqttAdapter is its telemetry sink
and command intake, on a real mosquitto. The broker and the MQTT side run on the wall clock,
the flight 20-30x faster in simulated time, so a test never lets the flight run while a
command is on its way: it flies to a flight state (mission time, at a tick) and is paused
there (``testkit.LockstepPause``), sends the command, which the flight applies at that very
instant, and flies on to the next state. Waits are on flight state and on messages, never on
wall-clock sleeps; the flights repeat whatever the host's load.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import math
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

import pytest
from mqtt_testkit import AckWaiter, Broker, GatedBackoff, observer
from testkit import LockstepPause, free_udp_port

from quadinv_mav.cli.demo import emulator_params
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.control.mission import mission_from_mapping
from quadinv_mav.frames import q_ned_frd_to_euler_zyx
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.mqtt.adapter import MqttAdapter
from quadinv_mav.mqtt.backoff import Backoff
from quadinv_mav.mqtt.ground_truth import GroundTruthPublisher
from quadinv_mav.offboard.clock import LockstepClock
from quadinv_mav.offboard.flight import Flight, FlightConfig, FlightResult

pytestmark = [pytest.mark.io, pytest.mark.mqtt, pytest.mark.slow]

sim_bridge = pytest.importorskip("sim_bridge")

CMD, ACK, STATE = "quadinv/sys1/cmd", "quadinv/sys1/ack", "quadinv/sys1/state"
HOVER_NED_M = (0.0, 0.0, -3.0)
# Measured on the pure build at 4c04f18 (2026-12-18), the same to the last digit in each of 3
# runs at a load of 4 to 10: the flights are in lockstep and every command lands at a paused
# tick. Bounds 3x the figure, the hold's overshoot 1.3x.
HOVER_ERR_M = 0.0015
"""The hover 5 s into the mission (and through 3 s without a broker): 0.48 mm off."""
ARRIVED_ERR_M = 0.005
"""A 2 m/s goto (4.9 m, with yaw), 8 s after it began: 1.4 mm from its target."""
RESTART_ARRIVED_ERR_M = 0.08
"""The 2 m/s goto after the broker restart (3.3 m, keeping yaw), 6 s on: 25.8 mm."""
HOP_ERR_M, HOP_YAW_ERR_DEG = 0.021, 0.1
"""The commanded hop, 5 s after it began: 6.9 mm off, yaw 0.031 deg off."""
HOLD_DRIFT_M = 0.35
"""A hold at the 0.94 m/s peak speed of a move: at most 0.272 m from where it found the
vehicle (its overshoot), at every tick of the 5 s after it."""
HOLD_SETTLED_M = 0.035
"""... and 11 mm from there 5 s after it."""
HALFWAY_ERR_M = 0.035
"""6 s into the 12 s move from a to b: 11 mm from 3 m off each."""


@dataclass
class Flying:
    sim: Any
    flight: Flight
    adapter: MqttAdapter
    task: asyncio.Task[FlightResult]
    client: Any
    obs: AckWaiter
    pause: LockstepPause

    async def command(self, doc: dict[str, Any] | str) -> dict[str, Any]:
        """Send a command (a dict, or raw JSON text) and wait for the ack of its id (sent
        while the flight is paused: applied at the paused instant)."""
        payload = doc if isinstance(doc, str) else json.dumps(doc)
        topics = self.adapter.topics
        await self.client.publish(topics.cmd, payload, qos=1)
        return await self.obs.ack_for(topics.ack, json.loads(payload)["id"], timeout_s=30)

    async def fly_until(self, until: Any = None, *, mission_s: float | None = None) -> None:
        """Fly on until ``until()`` holds, or the mission time reaches ``mission_s`` (whole
        ms), at a tick; paused there."""
        await self.pause.fly_until(until, mission_s=mission_s, task=self.task)

    def resume(self) -> None:
        self.pause.resume()

    @property
    def flight_s(self) -> float:
        """The flight time of the paused instant (the ``t_s`` of the telemetry payloads)."""
        return float(self.flight.clock.now() - self.flight._t_start)

    def truth_distance_m(self, target: tuple[float, float, float]) -> float:
        return math.dist(self.sim.truth.position_ned_m, target)


@contextlib.asynccontextmanager
async def flying(broker: Broker, *, state_hz: float = 5.0, backoff: Backoff | None = None,
                 vehicle_id: str = "sys1") -> AsyncIterator[Flying]:
    # The same set-up as `quadinv-mav demo`: emulator parameters for flying without a radio,
    # the flight listening on a free port, its link on the lockstep clock.
    port = free_udp_port()
    vehicle = load_vehicle(vehicle_path("sih_quadx"))
    cfg = sim_bridge.SimConfig.from_vehicle_file(
        "sih_quadx", lockstep=True, api_port=0, api_target=("127.0.0.1", port), gcs_link=False,
        px4_params=emulator_params(vehicle.name))
    mission = mission_from_mapping({"mission": {"name": "hover", "segment": [
        {"to_position_ned_m": list(HOVER_NED_M), "duration_s": 3.0}, {"hover_s": 600.0}]}})
    gains = gains_path("sih_quadx")
    clock = LockstepClock()
    async with sim_bridge.SimBridge(cfg) as sim, \
            MavLink(f"udpin://127.0.0.1:{port}", clock=clock) as link:
        flight = Flight(link, FlightConfig(vehicle=vehicle, gains=load_gains(gains),
                                           limits=load_limits(gains), mission=mission),
                        clock, vehicle_id=vehicle_id)
        # a gated backoff is driven from this process: the link runs in a thread of it then
        isolation = "thread" if isinstance(backoff, GatedBackoff) else "process"
        async with MqttAdapter(broker.url, vehicle_id, flight, state_hz=state_hz,
                               backoff=backoff, isolation=isolation) as adapter, \
                observer(broker, f"quadinv/{vehicle_id}/+") as (client, obs):
            flight.sinks = (adapter,)
            pause = LockstepPause(flight)
            task = asyncio.create_task(flight.run(), name="flight")
            f = Flying(sim, flight, adapter, task, client, obs, pause)
            try:
                # 5 s into the mission (3 s to the hover point, 2 s of hover), paused: the
                # mission's time, not the emulator's (which idled at wall pace until the
                # flight drove it, so its 5 s may still be on the way up)
                await f.fly_until(lambda: flight.phase == "mission", mission_s=5.0)
                yield f
            finally:
                pause.resume()
                if not task.done():
                    flight.request_land("test over")
                    async with asyncio.timeout(120):
                        await asyncio.wait([task])


async def test_goto_over_mqtt_moves_the_emulated_vehicle_and_telemetry_flows(
        broker: Broker) -> None:
    target = (4.0, 2.0, -5.0)
    async with flying(broker, state_hz=5.0) as f, \
            GroundTruthPublisher(broker.url, "sys1", rate_hz=20.0) as truth, \
            asyncio.TaskGroup() as tg:
        feed = tg.create_task(feed_ground_truth(f.sim, truth), name="ground-truth")
        assert f.truth_distance_m(HOVER_NED_M) < HOVER_ERR_M
        # before arming the emulator grants itself time at wall pace (a stalled process
        # shows as a missed deadline there); from arming on only our setpoints do
        misses = f.flight.monitor.missed
        t_cmd = f.flight.clock.now()
        ack = await f.command({"id": "g1", "command": "goto", "position_ned_m": list(target),
                               "yaw_deg": 0.0, "speed_m_s": 2.0})
        assert ack == {"id": "g1", "status": "accepted", "reason": ""}
        # applied at the paused instant (4.9 m at 2 m/s: a 2.45 s goto from there)
        reference = f.flight.seq.run.reference
        assert reference.t0_s == t_cmd and reference.trajectory.duration_s == pytest.approx(
            math.dist(HOVER_NED_M, target) / 2.0, abs=0.01)
        f.obs.messages.clear()
        await f.fly_until(mission_s=13.0)  # 8 s of flight
        assert f.truth_distance_m(target) < ARRIVED_ERR_M  # the emulator's true position
        # The telemetry of the hover on target: fly on until the broker delivered a state, a
        # control, a stats and a ground-truth payload of an instant from here on (by their
        # flight-clock and simulated-time stamps, not by when they came: lockstep runs faster
        # than the wall-clock publishing rates, a payload may come long after its instant).
        t_arrived, sim_arrived = f.flight_s, f.sim.time_s

        def since_arrival(topic: str) -> list[dict[str, Any]]:
            t0 = sim_arrived if topic.endswith("ground_truth") else t_arrived
            return [b for t, b, _ in f.obs.messages
                    if t == topic and isinstance(b, dict) and b["t_s"] >= t0 - 1e-3]

        kinds = ("state", "control", "stats", "ground_truth")
        await f.fly_until(lambda: all(since_arrival(f"quadinv/sys1/{k}") for k in kinds)
                          and len(since_arrival(STATE)) >= 2)
        st, ctl, stats, tru = (since_arrival(f"quadinv/sys1/{k}")[0] for k in kinds)
        assert math.dist(tru["position_ned_m"], target) < 0.3
        feed.cancel()
        land = await f.command({"id": "l1", "command": "land"})
        assert land["status"] == "accepted"
        f.resume()
        async with asyncio.timeout(120):
            result = await f.task
    assert result.landed and result.disarmed and result.failsafe == "remote land"
    assert math.dist(f.sim.truth.position_ned_m[:2], target[:2]) < 0.3  # landed where it went
    # Telemetry at most at the configured 5 Hz, and it did flow. The publisher keeps a 0.2 s
    # grid (one late send may be followed by an on-time one), so the bound is on counts:
    # n + 1 messages span at least (n - 1) periods (publisher stamps, ms resolution).
    states = [b for t, b, _ in f.obs.messages if t == STATE and isinstance(b, dict)]
    assert len(states) >= 2
    stamps = [b["sent_unix_s"] for b in states]
    assert all(stamps[j] - stamps[i] >= (j - i - 1) * 0.2 - 0.005
               for i, j in itertools.combinations(range(len(stamps)), 2))
    assert all(b["vehicle_id"] == "sys1" for b in states)
    assert_payloads_have_real_values(st, ctl, stats, target)
    assert stats["deadline_misses"] == misses


def assert_payloads_have_real_values(st: dict[str, Any], ctl: dict[str, Any],
                                     stats: dict[str, Any], target: tuple[float, ...]) -> None:
    """docs/MQTT.md's schema, filled from a real flight hovering at ``target``."""
    assert math.dist(st["position_ned_m"], target) < 0.3
    assert max(map(abs, st["velocity_ned_m_s"])) < 0.3
    assert abs(math.hypot(*st["q_ned_frd"]) - 1.0) < 1e-4
    assert max(map(abs, st["euler_deg"][:2])) < 5.0 and abs(st["euler_deg"][2]) < 5.0
    assert len(st["omega_frd_rad_s"]) == 3
    assert st["mode"] == "OFFBOARD" and st["armed"] is True and st["phase"] == "mission"
    assert 13.0 < st["battery_v"] < 17.0 and 0.0 < st["battery_remaining_pct"] <= 100.0
    # SYS_STATUS's present sensors by name, with the emulator's health bits
    assert st["health"]["3d_gyro"] is True and st["health"]["3d_accel"] is True
    assert all(isinstance(v, bool) for v in st["health"].values())
    assert math.dist(ctl["ref_position_ned_m"], target) < 0.01
    assert 0.0 <= ctl["position_error_m"] < 0.3
    assert 5.0 < ctl["thrust_n"] < 20.0  # about m g while hovering
    assert abs(ctl["r1_z_nwu_m_s"]) < 0.3  # hovering on target: small filtered errors
    assert max(map(abs, ctl["r1_eta_paper_rad_s"] + ctl["r2_xy_nwu_m_s"])) < 0.3
    for key, n in (("tau_paper_nm", 3), ("r1_eta_paper_rad_s", 3), ("r2_xy_nwu_m_s", 2),
                   ("v_r_paper_rad_s2", 2), ("eta_d_paper_rad", 3), ("ref_velocity_ned_m_s", 3)):
        assert len(ctl[key]) == n and all(math.isfinite(v) for v in ctl[key]), key
    assert ctl["thrust_saturated"] is False and ctl["tilt_saturated"] is False
    assert isinstance(ctl["integrator_frozen"], bool)
    assert 0.0 < ctl["thrust_norm"] < 1.0
    # lockstep: periods on the flight clock, 250 Hz
    assert abs(stats["loop_rate_hz"] - 250.0) < 1.0 and abs(stats["period_mean_ms"] - 4.0) < 0.05
    assert stats["jitter_p99_ms"] < 0.05
    assert stats["compute_mean_us"] > 0.0 and stats["setpoints_sent"] > 1000


async def test_bad_commands_in_flight_are_rejected_with_a_reason_and_change_nothing(
        broker: Broker) -> None:
    async with flying(broker) as f:
        before = f.flight._traj
        acks = [
            await f.command({"id": "far", "command": "goto", "position_ned_m": [500, 0, -5]}),
            await f.command({"id": "high", "command": "goto", "position_ned_m": [0, 0, -500]}),
            await f.command('{"id": "inf", "command": "goto", "position_ned_m": [1e999, 0, -5]}'),
            await f.command({"id": "what", "command": "flip"}),
        ]
        # valid up to its last segment, which leaves the 200 m fence: nothing of it is flown
        acks.append(await f.command({"id": "half", "command": "mission", "mission": {
            "name": "half", "segment": [{"to_position_ned_m": [2.0, 0.0, -3.0], "duration_s": 2},
                                        {"to_position_ned_m": [400.0, 0.0, -3.0],
                                         "speed_m_s": 5}]}}))
        acks.append(await f.command('{"id": "big", "command": "goto", "position_ned_m": [1, 0, -'
                                    + "9" * 400 + "]}"))
        # inside every limit but the vehicle's: 30 m at 100 m/s needs ~80 deg of tilt
        acks.append(await f.command({"id": "fast", "command": "goto",
                                     "position_ned_m": [30, 0, -2], "speed_m_s": 100}))
        await f.client.publish(CMD, b"\x89PNG not json", qos=1)
        garbage = await f.obs.wait_for(lambda m: m[0] == ACK and m[1]["id"] is None)
        huge = json.dumps({"id": "huge", "command": "goto", "position_ned_m": [1.0, 0.0, -4.0],
                           "note": "x" * 1_000_000}).encode()  # 1 MB, valid but for its size
        await f.client.publish(CMD, huge, qos=1)
        too_large = await f.obs.wait_for(lambda m: m[0] == ACK and m[1]["id"] is None
                                         and "too large" in m[1]["reason"])
        await f.fly_until(mission_s=7.0)
        assert f.flight._traj is before
        assert f.truth_distance_m(HOVER_NED_M) < 0.3
        assert f.flight.phase == "mission"
    assert [a["status"] for a in acks] == ["rejected"] * 7
    assert "geofence" in acks[0]["reason"]
    assert "altitude" in acks[1]["reason"] or "500" in acks[1]["reason"]
    assert "must be finite" in acks[2]["reason"]
    assert "unknown command" in acks[3]["reason"]
    assert "geofence" in acks[4]["reason"]
    assert acks[5]["reason"] == "goto: position_ned_m[2]: must be finite, got -inf"
    assert acks[6]["reason"].startswith("too fast to fly: the reference needs a tilt of")
    assert garbage[1]["status"] == "rejected" and "UTF-8" in garbage[1]["reason"]
    assert too_large[1] == {"id": None, "status": "rejected",
                            "reason": f"payload too large: {len(huge)} bytes > 65536"}
    assert f.adapter.link.stats.connects == 1  # no reconnect: the link took it in its stride
    assert f.adapter.commands_applied == 0


async def test_mission_hold_and_abort_over_mqtt_are_flown_by_the_emulated_vehicle(
        broker: Broker) -> None:
    a, b = (3.0, 0.0, -4.0), (3.0, 6.0, -4.0)
    async with flying(broker) as f:
        mission = await f.command({"id": "m1", "command": "mission", "mission": {
            "name": "hop", "segment": [
                {"to_position_ned_m": list(a), "duration_s": 3.0, "yaw_deg": 30.0},
                {"hover_s": 600.0}]}})
        await f.fly_until(mission_s=10.0)  # 5 s after the mission command
        assert f.truth_distance_m(a) < HOP_ERR_M
        yaw_deg = math.degrees(q_ned_frd_to_euler_zyx(f.sim.truth.q_ned_frd)[2])
        assert abs(yaw_deg - 30.0) < HOP_YAW_ERR_DEG
        # a slow goto towards b (6 m at 0.5 m/s: 12 s), held half-way, 6 s into it
        goto = await f.command({"id": "g1", "command": "goto", "position_ned_m": list(b),
                                "speed_m_s": 0.5})
        await f.fly_until(mission_s=16.0)
        assert abs(f.truth_distance_m(a) - 3.0) < HALFWAY_ERR_M
        assert abs(f.truth_distance_m(b) - 3.0) < HALFWAY_ERR_M
        hold = await f.command({"id": "h1", "command": "hold"})
        held_at = f.sim.truth.position_ned_m
        # the vehicle stops where the hold found it (at the peak speed of the move, 0.94 m/s),
        # every tick of 5 s
        drift_m = [0.0]
        f.pause.on_tick.append(lambda: drift_m.append(
            math.dist(f.sim.truth.position_ned_m, held_at)))
        await f.fly_until(mission_s=21.0)
        f.pause.on_tick.clear()
        assert max(drift_m) < HOLD_DRIFT_M and drift_m[-1] < HOLD_SETTLED_M
        assert f.truth_distance_m(a) > 2.5 and f.truth_distance_m(b) > 2.5  # on the way
        stopped_at = f.sim.truth.position_ned_m
        abort = await f.command({"id": "x1", "command": "abort"})
        f.resume()
        async with asyncio.timeout(120):
            result = await f.task
    assert [ack["status"] for ack in (mission, goto, hold, abort)] == ["accepted"] * 4
    assert result.landed and result.disarmed and result.failsafe == "remote abort"
    assert math.dist(f.sim.truth.position_ned_m[:2], stopped_at[:2]) < 0.3  # landed in place
    assert f.adapter.commands_applied == 4


async def test_a_commanded_mission_that_ends_with_a_landing_ends_the_flight(
        broker: Broker) -> None:
    spot = (2.0, -1.0, -3.0)
    async with flying(broker) as f:
        ack = await f.command({"id": "m2", "command": "mission", "mission": {
            "name": "hop and land", "segment": [
                {"to_position_ned_m": list(spot), "duration_s": 3.0}, {"hover_s": 1.0},
                {"land": True, "speed_m_s": 1.0}]}})
        f.resume()
        async with asyncio.timeout(120):
            result = await f.task  # no `land` command: the mission's own landing ends it
    assert ack["status"] == "accepted"
    assert result.landed and result.disarmed and result.failsafe == ""
    assert f.flight.phase == "done"
    assert math.dist(f.sim.truth.position_ned_m[:2], spot[:2]) < 0.3  # landed there
    # its land segment ended at our own touchdown (offboard/ground.py), not at a height
    assert any(what.startswith("touchdown: ") for _, what in f.flight.events)


async def test_a_vehicle_the_autopilot_disarms_in_flight_ends_its_flight(broker: Broker) -> None:
    async with flying(broker) as f:
        # a GCS's kill switch (force disarm) while the vehicle hovers at 2 m
        ap = f.sim.autopilot
        ok, _ = ap.commander.disarm(ap.time_s, True)
        assert ok
        f.resume()
        async with asyncio.timeout(60):
            result = await f.task
    assert result.disarmed and result.failsafe == "the autopilot disarmed the vehicle"
    assert f.flight.phase == "done"


async def test_broker_restart_mid_flight_is_survived_and_no_acknowledged_command_is_lost(
        broker: Broker) -> None:
    backoff = GatedBackoff()
    target = (-3.0, 1.0, -4.0)
    async with flying(broker, backoff=backoff) as f:
        backoff.gate.clear()
        broker.stop()
        await backoff.wait_waiting(10)
        # The flight goes on in simulated time while the broker is away, undisturbed: it
        # holds its hover all along (every tick of 3 s), no deadline is missed, nothing
        # happens to it.
        misses, events = f.flight.monitor.missed, list(f.flight.events)
        off_m = [0.0]
        f.pause.on_tick.append(lambda: off_m.append(f.truth_distance_m(HOVER_NED_M)))
        await f.fly_until(mission_s=8.0)
        f.pause.on_tick.clear()
        assert f.flight.phase == "mission" and max(off_m) < HOVER_ERR_M
        assert f.flight.monitor.missed == misses and f.flight.events == events
        assert f.flight.failsafe == ""
        broker.start()
        async with observer(broker, ACK) as (client, obs):
            # Acknowledged by the broker while the vehicle's adapter is still away: kept for
            # its session (broker persistence), delivered on reconnect, then applied (at the
            # paused instant, 8 s into the mission).
            await client.publish(CMD, json.dumps({"id": "after", "command": "goto",
                                                  "position_ned_m": list(target),
                                                  "speed_m_s": 2.0}), qos=1)
            assert not f.adapter.link.connected.is_set()
            backoff.gate.set()
            ack = await obs.ack_for(ACK, "after", timeout_s=30)
            assert ack["status"] == "accepted"
            assert f.flight.seq.run.reference.t0_s == f.flight.clock.now()
            await f.fly_until(mission_s=14.0)  # the 3.3 m goto takes 1.66 s
            assert f.truth_distance_m(target) < RESTART_ARRIVED_ERR_M
        assert f.adapter.link.stats.disconnects == 1 and f.adapter.link.stats.connects == 2
    result = f.task.result()
    assert result.landed and result.disarmed


async def feed_ground_truth(sim: Any, truth: GroundTruthPublisher) -> None:
    """What the emulator would do: offer its true state (sampled here every 20 ms)."""
    while True:
        tr = sim.truth
        truth.publish(t_s=tr.time_s, position_ned_m=tr.position_ned_m,
                      velocity_ned_m_s=tr.velocity_ned_m_s, q_ned_frd=tr.q_ned_frd,
                      omega_frd_rad_s=tr.omega_frd_rad_s)
        await asyncio.sleep(0.02)
