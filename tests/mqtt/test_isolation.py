"""The MQTT process of a flight (isolation="process"): its life is the flight's business."""

from __future__ import annotations

import asyncio
import json
import os
import signal

import pytest
from mqtt_testkit import Broker, FencedCommander, observer

from quadinv_mav.mqtt.adapter import MqttAdapter
from quadinv_mav.offboard.interfaces import HoldCommand

pytestmark = [pytest.mark.io, pytest.mark.mqtt]

CMD, ACK = "quadinv/sys1/cmd", "quadinv/sys1/ack"


async def test_a_ctrl_c_for_the_flight_does_not_end_its_mqtt_process(
        broker: Broker, commander: FencedCommander) -> None:
    async with observer(broker, ACK) as (client, obs), \
            MqttAdapter(broker.url, "sys1", commander) as adapter:
        assert adapter._proc is not None
        os.kill(adapter._proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C sends it too
        await client.publish(CMD, json.dumps({"id": "after", "command": "hold"}), qos=1)
        ack = await obs.ack_for(ACK, "after")
        assert adapter._proc.returncode is None
    assert ack == {"id": "after", "status": "accepted", "reason": ""}
    assert adapter._proc is None and adapter.summary().acks_delivered == 1


async def test_an_mqtt_process_that_dies_leaves_the_flight_flying_and_its_acks_counted(
        broker: Broker, commander: FencedCommander) -> None:
    async with observer(broker, ACK) as (client, obs):
        adapter = MqttAdapter(broker.url, "sys1", commander)
        async with adapter:
            await client.publish(CMD, json.dumps({"id": 1, "command": "hold"}), qos=1)
            await obs.ack_for(ACK, 1)
            async with asyncio.timeout(10):  # its status report (every 50 ms) says so too
                while adapter.summary().acks_delivered < 1:  # noqa: ASYNC110 - a report
                    await asyncio.sleep(0.01)
            await client.publish(CMD, json.dumps({"id": 2, "command": "hold"}), qos=1)
            await obs.ack_for(ACK, 2)  # acked, but killed before it could report that
            proc = adapter._proc
            assert proc is not None
            proc.kill()
            async with asyncio.timeout(10):
                await proc.wait()
            for _ in range(100):  # the flight goes on offering telemetry: nothing raises
                adapter.publish("state", {"t_s": 1.0})
                await asyncio.sleep(0)
        s = adapter.summary()
    assert commander.applied == [HoldCommand(), HoldCommand()]
    # the last report counted the first command delivered; what it did not report is
    # counted as not delivered (conservatively: the second ack did in fact arrive)
    assert s.acks_delivered >= 1
    assert s.acks_undelivered == max(s.commands_received, s.acks_sent) - s.acks_delivered
    assert not adapter.link.connected.is_set()
