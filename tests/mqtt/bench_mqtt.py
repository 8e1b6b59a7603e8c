"""MQTT figures (not a test): ``python tests/mqtt/bench_mqtt.py`` from the repository root.

* ``MqttAdapter.publish()`` (what the control loop pays: a slot store) against the naive
  design, encoding and awaiting an aiomqtt QoS 0 publish per sample, same run, as a ratio;
* command -> ack round trip (QoS 1 both ways) through a local mosquitto, p50 and p99.
"""

from __future__ import annotations

import asyncio
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from mqtt_testkit import Broker, FencedCommander, observer

from quadinv_mav.mqtt.adapter import MqttAdapter
from quadinv_mav.mqtt.jsonio import encode_json
from quadinv_mav.mqtt.payloads import state_payload


async def main() -> None:
    broker = Broker(Path(tempfile.mkdtemp()))
    broker.start()
    try:
        st = state_payload(t_s=1.0, position_ned_m=(1.0, 2.0, -3.0),
                           velocity_ned_m_s=(0.1, 0.2, 0.3), q_ned_frd=(1.0, 0.0, 0.0, 0.0),
                           mode="OFFBOARD", armed=True)
        async with MqttAdapter(broker.url, "sys1", FencedCommander(), state_hz=50.0) as a:
            n = 200_000
            t = time.perf_counter()
            for _ in range(n):
                a.publish("state", st)
            slot_us = (time.perf_counter() - t) / n * 1e6
            async with observer(broker, "quadinv/sys1/ack") as (client, obs):
                rtts = []
                for i in range(200):
                    t = time.perf_counter()
                    await client.publish("quadinv/sys1/cmd",
                                         json.dumps({"id": i, "command": "hold"}), qos=1)
                    await obs.ack_for("quadinv/sys1/ack", i)
                    rtts.append((time.perf_counter() - t) * 1e3)
        async with broker.client() as c:
            n2 = 2000
            t = time.perf_counter()
            for _ in range(n2):
                await c.publish("quadinv/ref/state", encode_json(st), qos=0)
            direct_us = (time.perf_counter() - t) / n2 * 1e6
        rtts.sort()
        print(f"publish() slot store:                   {slot_us:8.3f} us/call")
        print(f"encode + await aiomqtt publish (QoS 0): {direct_us:8.1f} us/call"
              f"   ratio {direct_us / slot_us:.0f}x")
        print(f"cmd -> ack round trip (QoS 1): p50 {rtts[100]:.2f} ms, p99 {rtts[197]:.2f} ms")
    finally:
        broker.stop()


if __name__ == "__main__":
    asyncio.run(main())
