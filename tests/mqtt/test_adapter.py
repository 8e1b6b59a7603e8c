"""MqttAdapter against a real mosquitto: telemetry, commands and acks, outages."""

from __future__ import annotations

import asyncio
import json
import math
import time

import aiomqtt
import pytest
from mqtt_testkit import (
    Broker,
    FencedCommander,
    GatedBackoff,
    GatedCommander,
    free_port,
    observer,
)

from quadinv_mav.mqtt.adapter import MAX_QUEUED_COMMANDS, MqttAdapter
from quadinv_mav.mqtt.backoff import Backoff
from quadinv_mav.mqtt.connection import MqttConnectError
from quadinv_mav.mqtt.intake import IntakeLimits
from quadinv_mav.offboard.interfaces import (
    Command,
    CommandResult,
    GotoCommand,
    HoldCommand,
    MissionCommand,
)

pytestmark = [pytest.mark.io, pytest.mark.mqtt]

CMD = "quadinv/sys1/cmd"
ACK = "quadinv/sys1/ack"


def fast_backoff() -> Backoff:
    return Backoff(initial_s=0.05, max_s=0.5)


def state(i: int) -> dict[str, object]:
    return {"t_s": i * 0.004, "position_ned_m": [0.0, 0.0, -float(i) / 100], "mode": "OFFBOARD",
            "armed": True}


async def send(client: aiomqtt.Client, doc: object, topic: str = CMD) -> None:
    payload = doc if isinstance(doc, bytes | str) else json.dumps(doc)
    await client.publish(topic, payload, qos=1)


async def test_telemetry_arrives_at_the_configured_rates_and_state_is_retained(
        broker: Broker, commander: FencedCommander) -> None:
    async with observer(broker, "quadinv/sys1/+") as (_, obs), \
            MqttAdapter(broker.url, "sys1", commander, state_hz=20.0, control_hz=5.0,
                        stats_hz=2.0) as adapter:
        # The control loop offers every period (250 Hz) for 1 s of wall time.
        t0 = time.monotonic()
        i = 0
        while time.monotonic() - t0 < 1.0:
            adapter.publish("state", state(i))
            adapter.publish("control", {"thrust_n": 9.81, "i": i})
            adapter.publish("stats", {"loop_rate_hz": 250.0})
            i += 1
            await asyncio.sleep(0.004)
        elapsed = time.monotonic() - t0
        await asyncio.sleep(0.2)
    n = {k: sum(1 for t, b, _ in obs.messages if t == f"quadinv/sys1/{k}")
         for k in ("state", "control", "stats")}
    # Never more than the rate allows (+1 for the first), and not starved either.
    assert 0.6 * 20 * elapsed <= n["state"] <= 20 * (elapsed + 0.2) + 1
    assert 0.6 * 5 * elapsed <= n["control"] <= 5 * (elapsed + 0.2) + 1
    assert 1 <= n["stats"] <= 2 * (elapsed + 0.2) + 1
    # latest value wins: every offer was sent or superseded by a newer one, none queued
    counts = adapter.link.slot_counts["quadinv/sys1/state"]
    assert counts["taken"] == n["state"] and counts["superseded"] > 0
    assert counts["taken"] + counts["superseded"] == i
    last = [b for t, b, _ in obs.messages if t == "quadinv/sys1/state"][-1]
    assert last["vehicle_id"] == "sys1" and last["mode"] == "OFFBOARD"
    assert abs(last["sent_unix_s"] - time.time()) < 5.0
    # telemetry is QoS 0 on purpose (docs/MQTT.md), even to a QoS 1 subscriber
    assert {q for (t, _, _), q in zip(obs.messages, obs.qos, strict=True)
            if t.rsplit("/", 1)[1] in ("state", "control", "stats")} == {0}

    # A late subscriber gets the retained last state, stats, and the offline status.
    async with observer(broker, "quadinv/sys1/+") as (_, late):
        st = await late.wait_for(lambda m: m[0] == "quadinv/sys1/state")
        status = await late.wait_for(lambda m: m[0] == "quadinv/sys1/status")
        await late.wait_for(lambda m: m[0] == "quadinv/sys1/stats")
    assert st[2] is True and st[1]["position_ned_m"] == last["position_ned_m"]
    assert status[1]["status"] == "offline" and status[2] is True
    assert not any(t == "quadinv/sys1/control" for t, _, _ in late.messages)


async def test_non_finite_telemetry_values_are_published_as_null(
        broker: Broker, commander: FencedCommander) -> None:
    async with observer(broker, "quadinv/sys1/state") as (_, obs), \
            MqttAdapter(broker.url, "sys1", commander) as adapter:
        adapter.publish("state", {"position_ned_m": [1.0, math.nan, math.inf], "armed": False})
        _, body, _ = await obs.wait_for(lambda m: m[0] == "quadinv/sys1/state")
    assert body["position_ned_m"] == [1.0, None, None]


async def test_a_payload_that_is_not_json_is_dropped_and_the_next_one_sent(
        broker: Broker, commander: FencedCommander) -> None:
    async with observer(broker, "quadinv/sys1/state") as (_, obs), \
            MqttAdapter(broker.url, "sys1", commander, state_hz=1000.0) as adapter:
        adapter.publish("state", {"position_ned_m": object()})
        async with asyncio.timeout(10):
            while adapter.link.stats.encode_errors == 0:  # noqa: ASYNC110 - no message to await
                await asyncio.sleep(0.01)
        adapter.publish("state", {"armed": True})
        _, body, _ = await obs.wait_for(lambda m: m[0] == "quadinv/sys1/state")
    assert body["armed"] is True and adapter.link.stats.encode_errors == 1


async def test_goto_is_validated_applied_once_and_acknowledged(
        broker: Broker, commander: FencedCommander) -> None:
    async with observer(broker, ACK, "quadinv/sys1/status") as (client, obs), \
            MqttAdapter(broker.url, "sys1", commander):
        online = await obs.wait_for(lambda m: m[0] == "quadinv/sys1/status")
        assert online[1]["status"] == "online"
        await send(client, {"id": "g1", "command": "goto", "position_ned_m": [5, -3, -10],
                            "yaw_deg": 90, "speed_m_s": 2.0})
        ack = await obs.ack_for(ACK, "g1")
        assert ack == {"id": "g1", "status": "accepted", "reason": ""}
        # The commander's own checks reject: outside the geofence, too fast.
        await send(client, {"id": "g2", "command": "goto", "position_ned_m": [500, 0, -10]})
        await send(client, {"id": "g3", "command": "goto", "position_ned_m": [1, 0, -10],
                            "speed_m_s": 20.0})
        g2 = await obs.ack_for(ACK, "g2")
        g3 = await obs.ack_for(ACK, "g3")
        # A redelivered (duplicate) id is answered again, not applied again.
        await send(client, {"id": "g1", "command": "goto", "position_ned_m": [5, -3, -10],
                            "yaw_deg": 90, "speed_m_s": 2.0})
        await send(client, {"id": 7, "command": "hold"})
        await obs.ack_for(ACK, 7)
    assert g2["status"] == "rejected" and "geofence" in g2["reason"]
    assert g3["status"] == "rejected" and "speed_m_s" in g3["reason"]
    assert commander.applied == [GotoCommand((5.0, -3.0, -10.0), 90.0, 2.0, None), HoldCommand()]
    assert [a for a in obs.acks(ACK) if a["id"] == "g1"] == [ack, ack]
    # acks and the status go out with QoS 1 (the observer subscribed with QoS 1)
    assert {(t, q) for (t, _, _), q in zip(obs.messages, obs.qos, strict=True)} == \
        {(ACK, 1), ("quadinv/sys1/status", 1)}


@pytest.mark.parametrize(("payload", "reason_part", "cid"), [
    (b"\x00\xffgarbage", "not UTF-8", None),
    (b"goto 1 2 3", "not JSON", None),
    (b"", "empty payload", None),
    (b"[1, 2]", "expected a JSON object", None),
    (b'{"command": "hold"}', "id: missing", None),
    (b'{"id": "a", "command": "fly_to_moon"}', "unknown command", "a"),
    (b'{"id": "b", "command": "goto", "position_ned_m": [NaN, 0, -5]}', "NaN", None),
    (b'{"id": "c", "command": "goto", "position_ned_m": [1e999, 0, -5]}',
     "position_ned_m[0]: must be finite", "c"),
    (b'{"id": "d", "command": "goto", "position_ned_m": [1, 2]}', "expected 3 values", "d"),
    (b'{"id": "e", "command": "goto", "position_ned_m": [1, 2, -3], "duration_s": -1}',
     "duration_s", "e"),
    (b'{"id": "f", "command": "goto", "position_ned_m": [1, 2, -3], "sped_m_s": 2}',
     "sped_m_s: unknown key", "f"),
    (b'{"id": "g", "command": "hold", "now": true}', "hold takes no arguments", "g"),
    (b'{"id": "h", "command": "mission", "mission": {"name": "m", "segment": '
     b'[{"hover_s": 1}, {"to_position_ned_m": [0, 0, -5], "duration_s": "soon"}]}}',
     "mission.segment[1].duration_s", "h"),
])
async def test_malformed_commands_are_rejected_with_a_reason_and_change_nothing(
        broker: Broker, commander: FencedCommander, payload: bytes, reason_part: str,
        cid: object) -> None:
    async with observer(broker, ACK) as (client, obs), \
            MqttAdapter(broker.url, "sys1", commander) as adapter:
        await send(client, payload)
        await send(client, {"id": "after", "command": "land"})  # the adapter still works
        after = await obs.ack_for(ACK, "after")
        assert adapter.link.stats.connects == 1
    first = obs.acks(ACK)[0]
    assert first["status"] == "rejected" and reason_part in first["reason"]
    assert first["id"] == cid
    assert after["status"] == "accepted"
    assert commander.submitted == 1  # only the land reached the commander


async def test_a_retained_command_is_never_applied(broker: Broker,
                                                  commander: FencedCommander) -> None:
    async with broker.client() as client:
        await client.publish(CMD, json.dumps({"id": "old", "command": "land"}), qos=1,
                             retain=True)
    async with observer(broker, ACK) as (client, obs), \
            MqttAdapter(broker.url, "sys1", commander):
        ack = await obs.wait_for(lambda m: m[0] == ACK)
        await send(client, {"id": "new", "command": "hold"})
        await obs.ack_for(ACK, "new")
    assert ack[1] == {"id": None, "status": "rejected",
                      "reason": "retained commands are ignored: publish with retain=false"}
    assert commander.applied == [HoldCommand()]


async def test_a_command_flood_is_bounded_and_the_excess_rejected_as_busy(
        broker: Broker) -> None:
    commander = GatedCommander()
    n = MAX_QUEUED_COMMANDS + 1 + 40  # one in the commander, a full queue, 40 too many
    unlimited = IntakeLimits(client_rate_hz=1e6, client_burst=10**6, total_rate_hz=1e6,
                             total_burst=10**6)
    async with observer(broker, ACK) as (client, obs), \
            MqttAdapter(broker.url, "sys1", commander, limits=unlimited):
        await send(client, {"id": 0, "command": "hold"})
        async with asyncio.timeout(10):
            await commander.entered.wait()  # the first one is in the commander, stuck
        for i in range(1, n):
            await send(client, {"id": i, "command": "hold"})
        await obs.wait_for(lambda m: len(obs.acks(ACK)) == 40)
        commander.gate.set()
        await obs.wait_for(lambda m: len(obs.acks(ACK)) == n)
    # validated before they queue, so even the busy ones are answered with their id
    busy = [a for a in obs.acks(ACK) if a["reason"].startswith("busy")]
    assert [a["id"] for a in busy] == list(range(n - 40, n))
    assert [a["id"] for a in obs.acks(ACK) if a not in busy] == list(range(n - 40))
    assert len(commander.applied) == n - 40


async def test_a_flood_from_one_client_is_rate_limited_before_parsing_and_others_get_through(
        broker: Broker, commander: FencedCommander) -> None:
    limits = IntakeLimits(client_rate_hz=0.01, client_burst=5, total_rate_hz=0.01,
                          total_burst=50)  # ~no refill within the test: the bursts decide
    async with observer(broker, ACK) as (client, obs), \
            MqttAdapter(broker.url, "sys1", commander, limits=limits) as adapter:
        for i in range(30):
            await send(client, {"id": i, "command": "hold"}, topic=CMD + "/flooder")
        await send(client, {"id": "op", "command": "land"}, topic=CMD + "/operator")
        op = await obs.ack_for(ACK, "op")
        await obs.wait_for(lambda m: len(obs.acks(ACK)) == 31)
    acks = obs.acks(ACK)
    assert op == {"id": "op", "status": "accepted", "reason": ""}
    assert [a["id"] for a in acks if a["status"] == "accepted"][:5] == [0, 1, 2, 3, 4]
    limited = [a for a in acks if a["reason"].startswith("rate limited")]
    assert len(limited) == 25 and all(a["id"] is None for a in limited)
    assert "from client 'flooder' (burst 5)" in limited[0]["reason"]
    assert commander.submitted == 6  # 5 of the flood and the operator's
    s = adapter.summary()
    assert s.commands_received == 31 and s.acks_sent == 31 and s.acks_undelivered == 0
    assert s.acks_delivered == 31 and s.rejected_before_parsing["rate_limited"] == 25


async def test_a_mission_of_too_many_waypoints_is_refused_before_parsing_with_a_reason(
        broker: Broker, commander: FencedCommander) -> None:
    seg = {"to_position_ned_m": [1.0, 0.0, -5.0], "duration_s": 1.0}
    # 3000 hovers fit in 40 kB, under the size limit: the object count refuses them
    many = {"id": "m", "command": "mission", "mission": {"name": "m",
                                                          "segment": [{"hover_s": 1}] * 3000}}
    just = {"id": "j", "command": "mission", "mission": {"name": "j", "segment": [seg] * 101}}
    ok = {"id": "k", "command": "mission", "mission": {"name": "k", "segment": [seg] * 100}}
    async with observer(broker, ACK) as (client, obs), \
            MqttAdapter(broker.url, "sys1", commander) as adapter:
        for doc in (many, just, ok):
            await send(client, doc)
        await obs.wait_for(lambda m: len(obs.acks(ACK)) == 3)
    a_many, a_just, a_ok = obs.acks(ACK)
    assert a_many == {"id": None, "status": "rejected", "reason": "too many JSON objects: "
                      "3002 > 102 (a mission has at most 100 segments)"}
    assert a_just == {"id": None, "status": "rejected", "reason": "too many JSON objects: "
                      "103 > 102 (a mission has at most 100 segments)"}
    assert a_ok == {"id": "k", "status": "accepted", "reason": ""}
    assert adapter.summary().rejected_before_parsing["too_many_objects"] == 2
    assert commander.submitted == 1


async def test_commands_still_queued_at_exit_are_answered_and_acks_flushed(
        broker: Broker) -> None:
    class StuckCommander(FencedCommander):
        entered = asyncio.Event()

        async def submit(self, command: Command) -> CommandResult:
            self.entered.set()
            await asyncio.Event().wait()  # never returns: the flight is busy, then ends
            raise AssertionError

    commander = StuckCommander()
    async with observer(broker, ACK) as (client, obs):
        async with MqttAdapter(broker.url, "sys1", commander) as adapter:
            await send(client, {"id": "first", "command": "hold"})
            async with asyncio.timeout(10):
                await commander.entered.wait()
            for i in range(3):
                await send(client, {"id": i, "command": "land"})
            async with asyncio.timeout(10):
                while adapter.queued_commands < 3:  # noqa: ASYNC110 - no message to await
                    await asyncio.sleep(0.01)
        await obs.wait_for(lambda m: len(obs.acks(ACK)) == 4)
    # the one the flight never answered, then the three waiting, each with its id
    assert obs.acks(ACK) == [{"id": cid, "status": "rejected",
                              "reason": "not applied: the flight has ended"}
                             for cid in ("first", 0, 1, 2)]
    s = adapter.summary()
    assert s.acks_sent == 4 and s.acks_delivered == 4 and s.acks_undelivered == 0
    assert s.rejected_before_parsing["ended"] == 4


async def test_mission_within_the_fence_is_accepted_and_one_leaving_it_is_refused(
        broker: Broker, commander: FencedCommander) -> None:
    mission = {"name": "box", "segment": [
        {"to_position_ned_m": [10.0, 0.0, -10.0], "duration_s": 5.0, "yaw_deg": 0.0},
        {"hover_s": 2.0}, {"land": True}]}
    far = {"name": "far", "segment": [{"to_position_ned_m": [90.0, 0.0, -10.0],
                                       "speed_m_s": 3.0}]}
    async with observer(broker, ACK) as (client, obs), \
            MqttAdapter(broker.url, "sys1", commander):
        await send(client, {"id": "m1", "command": "mission", "mission": mission})
        await send(client, {"id": "m2", "command": "mission", "mission": far})
        m1 = await obs.ack_for(ACK, "m1")
        m2 = await obs.ack_for(ACK, "m2")
    assert m1["status"] == "accepted"
    assert m2 == {"id": "m2", "status": "rejected",
                  "reason": "mission.segment[0] leaves the geofence"}
    assert commander.applied == [MissionCommand(mission)]


async def test_unreachable_broker_at_start_is_a_clear_error(commander: FencedCommander) -> None:
    port = free_port()
    with pytest.raises(MqttConnectError, match=f"127.0.0.1:{port}.*within 0.5 s"):
        async with MqttAdapter(f"mqtt://127.0.0.1:{port}", "sys1", commander,
                               connect_timeout_s=0.5, backoff=fast_backoff()):
            pass


async def test_broker_restart_is_survived_and_no_acknowledged_command_is_lost(
        broker: Broker, commander: FencedCommander) -> None:
    backoff = GatedBackoff()
    async with MqttAdapter(broker.url, "sys1", commander, state_hz=50.0,
                           backoff=backoff, isolation="thread") as adapter:
        async with observer(broker, ACK) as (client, obs):
            await send(client, {"id": 1, "command": "goto", "position_ned_m": [1, 0, -5]})
            assert (await obs.ack_for(ACK, 1))["status"] == "accepted"
        backoff.gate.clear()
        broker.stop()
        # The flight goes on publishing while the broker is away: publish never blocks.
        worst = 0.0
        for i in range(100):
            t = time.perf_counter()
            adapter.publish("state", state(i))
            worst = max(worst, time.perf_counter() - t)
            await asyncio.sleep(0.002)
        await backoff.wait_waiting(10)
        assert not adapter.link.connected.is_set()
        broker.start()
        # Commands the broker acknowledged while the adapter was still away are kept for its
        # persistent session (mosquitto persistence) and delivered when it is back.
        async with observer(broker, ACK) as (client, obs):
            for cid in (2, 3, 4):
                await send(client, {"id": cid, "command": "goto",
                                    "position_ned_m": [float(cid), 0, -5]})
            assert not adapter.link.connected.is_set()
            backoff.gate.set()
            acks = [await obs.ack_for(ACK, cid, timeout_s=20) for cid in (2, 3, 4)]
            # A sender that missed an ack retries with the same id: answered, not re-applied.
            await send(client, {"id": 3, "command": "goto", "position_ned_m": [3.0, 0, -5]})
            await obs.wait_for(lambda m: [a["id"] for a in obs.acks(ACK)] == [2, 3, 4, 3])
        assert adapter.link.stats.disconnects == 1 and adapter.link.stats.connects == 2
    assert [a["status"] for a in acks] == ["accepted"] * 3
    assert [c.position_ned_m[0] for c in commander.applied
            if isinstance(c, GotoCommand)] == [1.0, 2.0, 3.0, 4.0]
    assert adapter.link.slot_counts["quadinv/sys1/state"]["taken"] >= 1
    assert worst < 0.01  # a dict store; generous bound, a blocked call would take seconds


async def test_an_ack_made_while_the_broker_is_away_is_delivered_when_it_is_back(
        broker: Broker) -> None:
    commander = GatedCommander()
    backoff = GatedBackoff()
    async with MqttAdapter(broker.url, "sys1", commander, backoff=backoff,
                           isolation="thread") as adapter:
        async with observer(broker, ACK) as (client, _):
            await send(client, {"id": "slow", "command": "goto", "position_ned_m": [2, 0, -5]})
            async with asyncio.timeout(10):
                await commander.entered.wait()  # taken from the broker, being applied
        backoff.gate.clear()
        broker.stop()
        await backoff.wait_waiting(10)
        commander.gate.set()  # the flight accepts it while the broker is away
        async with asyncio.timeout(10):
            while adapter.acks_sent == 0:  # noqa: ASYNC110 - no broker, no message to await
                await asyncio.sleep(0.01)
        assert not adapter.link.connected.is_set()
        broker.start()
        async with observer(broker, ACK) as (_, obs):
            backoff.gate.set()
            ack = await obs.ack_for(ACK, "slow", timeout_s=20)
    assert ack == {"id": "slow", "status": "accepted", "reason": ""}
    assert commander.applied == [GotoCommand((2.0, 0.0, -5.0), None, None, None)]
