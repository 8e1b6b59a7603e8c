"""MQTT adapter costs against a local mosquitto started for the run (docs/MQTT.md).

Keys: ``mqtt_publish_us`` (median ``MqttAdapter.publish()``: what the control loop pays per
sample, a slot store), ``mqtt_pipe_send_us`` (what the flight's loop pays once per turn to hand
the newest state, control and stats to the MQTT process: three pickled frames),
``mqtt_direct_publish_us`` (reference, same run: encode the same payload and await an
aiomqtt QoS 0 publish, what a loop publishing inline would pay), ``mqtt_publish_speedup``
(their ratio), ``mqtt_cmd_ack_p50_ms`` / ``mqtt_cmd_ack_p99_ms`` (a ``hold`` command published
with QoS 1 until its ack arrives, through the broker both ways), ``mqtt_broker`` (version).
The flood keys (``mqtt_flood_*``) measure the isolation of the MQTT side (docs/MQTT.md,
"Isolation"): a 250 Hz loop on the wall clock in this process (what the flight's control loop
is on a real vehicle: sleep to the next period, step) runs while another process publishes
``mqtt_flood_n`` hostile payloads (``quadinv_mav.mqtt.flood``, 10,000; 2,000 with --quick) to
an adapter, once per isolation (``process``, ``thread``), and once as long without a flood
(``quiet``, the adapter connected): ``mqtt_flood_<case>_missed`` (periods later than 1.5
periods), ``_worst_gap_ms``, ``_gap_p99_ms``, and for the floods ``_acks`` (acks the flood
received), ``_undelivered`` (the adapter's count at exit), ``_payloads_per_s`` (absorbed:
acks over the flood's wall time) and ``_s`` (that time); ``_flight_cpu_s`` is the CPU time
this process (the flight's) used meanwhile, its MQTT thread included. ``external`` is the
control case: the same flood against an adapter in an unrelated process, so that what the
loop here still sees is the machine's share (the flood's publisher, mosquitto and that
process on the same cores), not the adapter's.
Without a mosquitto binary the section reports ``mqtt_error`` instead.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import resource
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


class _Refusing:
    """The flood's commander: refuses what reaches it (a flight refusing a goto outside its
    fence), at the cost of a call into this loop."""

    vehicle_id = "flood"

    async def submit(self, command: Command) -> CommandResult:
        return CommandResult(False, "outside the geofence")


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
        # max_queued_messages 0: the flood counts every ack; a slow reader must not lose any
        conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\n"
                        "set_tcp_nodelay true\nmax_queued_messages 0\n")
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
    from quadinv_mav.mqtt.intake import IntakeLimits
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
    # the round trip of one command at a time, not the rate limits (10/s a client by default)
    unlimited = IntakeLimits(client_rate_hz=1e6, client_burst=10**6, total_rate_hz=1e6,
                             total_burst=10**6)
    async with MqttAdapter(url, "bench", _Accepting(), state_hz=50.0,
                           limits=unlimited) as adapter, \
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
        # what the flight's loop pays once per turn, for the newest state, control and stats:
        # pickling them down the pipe to the MQTT process
        n_send = 100 if quick else 300
        t = time.perf_counter()
        for _ in range(n_send):
            for kind in ("state", "control", "stats"):
                adapter.publish(kind, payload)
            adapter._send_latest()
        send_us = (time.perf_counter() - t) / n_send * 1e6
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
        "mqtt_pipe_send_us": round(send_us, 1),
        "mqtt_cmd_ack_p50_ms": round(rtt_ms[len(rtt_ms) // 2], 2),
        "mqtt_cmd_ack_p99_ms": round(rtt_ms[min(len(rtt_ms) - 1, int(len(rtt_ms) * 0.99))], 2),
    }


async def _ticker(stop: asyncio.Event, period_s: float = 0.004) -> list[float]:
    """A 250 Hz loop on the wall clock until ``stop``: the gaps between its steps, s."""
    gaps: list[float] = []
    last = time.monotonic()
    due = last + period_s
    while not stop.is_set():
        await asyncio.sleep(max(0.0, due - time.monotonic()))
        now = time.monotonic()
        gaps.append(now - last)
        last = now
        due = max(due + period_s, now)
    return gaps


def _gap_figures(case: str, gaps: list[float], period_s: float = 0.004) -> dict[str, Any]:
    missed = sum(max(1, int(g / period_s) - 1) for g in gaps if g > 1.5 * period_s)
    ordered = sorted(gaps) or [0.0]
    return {f"mqtt_flood_{case}_missed": missed,
            f"mqtt_flood_{case}_worst_gap_ms": round(ordered[-1] * 1e3, 2),
            f"mqtt_flood_{case}_gap_p99_ms": round(ordered[int(0.99 * (len(ordered) - 1))]
                                                   * 1e3, 2)}


async def _flood_case(port: int, case: str, n: int, quiet_s: float) -> dict[str, Any]:
    import sys

    from quadinv_mav.mqtt.adapter import Isolation, MqttAdapter

    url = f"mqtt://127.0.0.1:{port}"
    isolation: Isolation = "thread" if case == "thread" else "process"
    vid = f"flood-{case}"
    stop = asyncio.Event()
    out: dict[str, Any] = {}
    adapter = MqttAdapter(url, vid, _Refusing(), isolation=isolation)
    async with adapter:
        cpu0 = resource.getrusage(resource.RUSAGE_SELF)
        ticker = asyncio.create_task(_ticker(stop))
        if case == "quiet":
            await asyncio.sleep(quiet_s)
        else:
            t0 = time.monotonic()
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "quadinv_mav.mqtt.flood", "--port", str(port),
                "--cmd-topic", adapter.topics.cmd, "--ack-topic", adapter.topics.ack,
                "-n", str(n), stdout=subprocess.PIPE)
            raw, _ = await proc.communicate()
            report = json.loads(raw)
            out[f"mqtt_flood_{case}_s"] = round(time.monotonic() - t0, 2)
            out[f"mqtt_flood_{case}_acks"] = report["acked"]
            out[f"mqtt_flood_{case}_payloads_per_s"] = round(report["payloads_per_s"])
        stop.set()
        gaps = await ticker
        cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    out[f"mqtt_flood_{case}_flight_cpu_s"] = round(
        cpu1.ru_utime - cpu0.ru_utime + cpu1.ru_stime - cpu0.ru_stime, 2)
    out.update(_gap_figures(case, gaps))
    if case != "quiet":
        out[f"mqtt_flood_{case}_undelivered"] = adapter.summary().acks_undelivered
    return out


_EXTERNAL = """
import asyncio, sys
from quadinv_mav.bench.mqtt import _Refusing
from quadinv_mav.mqtt.adapter import MqttAdapter

async def main():
    async with MqttAdapter(sys.argv[1], "flood-external", _Refusing(), isolation="thread"):
        print("ready", flush=True)
        await asyncio.get_running_loop().run_in_executor(None, sys.stdin.read)

asyncio.run(main())
"""


async def _flood_external(port: int, n: int) -> dict[str, Any]:
    """The control case: the flood served by an adapter in another process that this one
    does not talk to at all; what is left in this process's loop is the machine's share."""
    import sys

    url = f"mqtt://127.0.0.1:{port}"
    host = await asyncio.create_subprocess_exec(
        sys.executable, "-c", _EXTERNAL, url, stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    assert host.stdin is not None and host.stdout is not None
    try:
        async with asyncio.timeout(60):
            await host.stdout.readline()
        stop = asyncio.Event()
        cpu0 = resource.getrusage(resource.RUSAGE_SELF)
        ticker = asyncio.create_task(_ticker(stop))
        t0 = time.monotonic()
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "quadinv_mav.mqtt.flood", "--port", str(port),
            "--cmd-topic", "quadinv/flood-external/cmd", "--ack-topic",
            "quadinv/flood-external/ack", "-n", str(n), stdout=subprocess.PIPE)
        raw, _ = await proc.communicate()
        report = json.loads(raw)
        out: dict[str, Any] = {"mqtt_flood_external_s": round(time.monotonic() - t0, 2),
                               "mqtt_flood_external_acks": report["acked"]}
        stop.set()
        gaps = await ticker
        cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    finally:
        host.stdin.close()
        async with asyncio.timeout(30):
            await host.wait()
    out["mqtt_flood_external_flight_cpu_s"] = round(
        cpu1.ru_utime - cpu0.ru_utime + cpu1.ru_stime - cpu0.ru_stime, 2)
    out.update(_gap_figures("external", gaps))
    return out


async def _flood(port: int, quick: bool) -> dict[str, Any]:
    n = 2_000 if quick else 10_000
    result: dict[str, Any] = {"mqtt_flood_n": n}
    result.update(await _flood_case(port, "process", n, 0.0))
    result.update(await _flood_case(port, "thread", n, 0.0))
    result.update(await _flood_case(port, "quiet", n, result["mqtt_flood_process_s"]))
    result.update(await _flood_external(port, n))
    return result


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
        with _broker() as port:
            result.update(asyncio.run(_flood(port, quick)))
    except (FileNotFoundError, RuntimeError) as exc:
        return {"mqtt_error": str(exc)}
    result["mqtt_broker"] = _version()
    return result
