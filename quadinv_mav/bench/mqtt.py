"""MQTT adapter costs against a local mosquitto started for the run (docs/MQTT.md).

Keys: ``mqtt_publish_us`` (median ``MqttAdapter.publish()``: what the control loop pays per
sample), ``mqtt_direct_publish_us`` (reference, same run: encode the same payload and await an
aiomqtt QoS 0 publish, what a loop publishing inline would pay), ``mqtt_publish_speedup``
(their ratio), ``mqtt_cmd_ack_p50_ms`` / ``mqtt_cmd_ack_p99_ms`` (a ``hold`` command published
with QoS 1 until its ack arrives, through the broker both ways), ``mqtt_broker`` (version).
Without a mosquitto binary the section reports ``mqtt_error`` instead.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import shutil
import socket
import statistics
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from quadinv_mav.offboard.interfaces import Command, CommandResult


class _Accepting:
    """The bench's commander: accepts every (already validated) command, as a flight would."""

    vehicle_id = "bench"

    async def submit(self, command: Command) -> CommandResult:
        return CommandResult(True)


@contextlib.contextmanager
def _broker() -> Iterator[int]:
    exe = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
    if not os.path.exists(exe):
        raise FileNotFoundError("mosquitto is not installed (apt-get install -y mosquitto)")
    with tempfile.TemporaryDirectory() as tmp, socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
        s.close()
        conf = Path(tmp) / "mosquitto.conf"
        conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\n"
                        "set_tcp_nodelay true\n")
        proc = subprocess.Popen([exe, "-c", str(conf)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + 10.0
            while True:
                try:
                    with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                        break
                except OSError:
                    if time.monotonic() > deadline or proc.poll() is not None:
                        raise RuntimeError("mosquitto did not start") from None
                    time.sleep(0.02)
            yield port
        finally:
            proc.terminate()
            proc.wait(10)


async def _measure(port: int, quick: bool) -> dict[str, Any]:
    import aiomqtt

    from quadinv_mav.mqtt.adapter import MqttAdapter
    from quadinv_mav.mqtt.jsonio import encode_json
    from quadinv_mav.mqtt.payloads import state_payload

    url = f"mqtt://127.0.0.1:{port}"
    payload = state_payload(t_s=12.5, position_ned_m=(1.25, -2.5, -10.0),
                            velocity_ned_m_s=(0.5, 0.25, -0.1), q_ned_frd=(1.0, 0.0, 0.0, 0.0),
                            omega_frd_rad_s=(0.01, -0.02, 0.0), mode="OFFBOARD", armed=True)
    rounds, per_round, n_direct, n_cmd = (3, 20_000, 300, 50) if quick else (7, 50_000, 1000, 300)
    nodelay = ((socket.IPPROTO_TCP, socket.TCP_NODELAY, 1),)
    slot_us: list[float] = []
    direct_us: list[float] = []
    rtt_ms: list[float] = []
    async with MqttAdapter(url, "bench", _Accepting(), state_hz=50.0) as adapter, \
            aiomqtt.Client("127.0.0.1", port, socket_options=nodelay) as ref:
        for _ in range(rounds):  # interleaved, so both see the same machine load
            t = time.perf_counter()
            for _ in range(per_round):
                adapter.publish("state", payload)
            slot_us.append((time.perf_counter() - t) / per_round * 1e6)
            t = time.perf_counter()
            for _ in range(n_direct // rounds):
                await ref.publish("quadinv/reference/state", encode_json(payload), qos=0)
            direct_us.append((time.perf_counter() - t) / (n_direct // rounds) * 1e6)
        await ref.subscribe(adapter.topics.ack, qos=1)
        for i in range(n_cmd):
            t = time.perf_counter()
            await ref.publish(adapter.topics.cmd, json.dumps({"id": i, "command": "hold"}), qos=1)
            async with asyncio.timeout(10):
                async for m in ref.messages:
                    if isinstance(m.payload, bytes) and json.loads(m.payload).get("id") == i:
                        break
            rtt_ms.append((time.perf_counter() - t) * 1e3)
    rtt_ms.sort()
    slot = statistics.median(slot_us)
    direct = statistics.median(direct_us)
    return {
        "mqtt_publish_us": round(slot, 3),
        "mqtt_direct_publish_us": round(direct, 1),
        "mqtt_publish_speedup": round(direct / slot, 1),
        "mqtt_cmd_ack_p50_ms": round(rtt_ms[len(rtt_ms) // 2], 2),
        "mqtt_cmd_ack_p99_ms": round(rtt_ms[min(len(rtt_ms) - 1, int(len(rtt_ms) * 0.99))], 2),
    }


def _version() -> str:
    exe = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
    try:
        out = subprocess.run([exe, "-h"], capture_output=True, text=True, timeout=5).stdout
    except (OSError, subprocess.TimeoutExpired):
        return "?"
    return out.splitlines()[0] if out else "?"


def run(quick: bool) -> dict[str, Any]:
    try:
        with _broker() as port:
            result = asyncio.run(_measure(port, quick))
    except (FileNotFoundError, RuntimeError) as exc:
        return {"mqtt_error": str(exc)}
    result["mqtt_broker"] = _version()
    return result
