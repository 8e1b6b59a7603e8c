"""The command-line flight with ``--mqtt``: two ``quadinv-mav demo`` processes (emulator in
lockstep + flight each) on one broker, commanded over MQTT and watched by ``mqtt-monitor``."""

from __future__ import annotations

import asyncio
import json
import math
import signal
import sys
from pathlib import Path
from typing import Any

import pytest
from mqtt_testkit import Broker, observer
from testkit import free_udp_port, short_hop_toml

pytestmark = [pytest.mark.io, pytest.mark.mqtt, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
MISSION = """
[mission]
name = "hover_until_told"
description = "Take off to 3 m and hover until a command comes over MQTT"

[[mission.segment]]
to_position_ned_m = [0.0, 0.0, -3.0]
duration_s = 3.0

[[mission.segment]]
hover_s = 600.0
"""


def position(state: Any) -> list[float] | None:
    if not isinstance(state, dict):
        return None
    p = state.get("position_ned_m", state.get("pos_ned_m"))
    return p if isinstance(p, list) and len(p) == 3 else None


async def cli(*argv: str, **kw: Any) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable, "-m", "quadinv_mav.cli.main", *argv, cwd=REPO,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, **kw)


async def test_two_fly_processes_on_one_broker_are_commanded_and_monitored(
        broker: Broker, tmp_path: Path) -> None:
    mission = tmp_path / "hover_until_told.toml"
    mission.write_text(MISSION)
    ids = ("alpha", "bravo")
    target = (3.0, -2.0, -4.0)
    procs = {v: await cli("demo", "--vehicle", "sih_quadx", "--mission", str(mission),
                          "--mqtt", broker.url, "--mqtt-id", v, "--json", "--quiet",
                          "--no-figure", "--log", str(tmp_path / v / "flight.tlog"))
             for v in ids}
    try:
        async with observer(broker, "quadinv/+/state", "quadinv/+/ack", "quadinv/+/status") \
                as (client, obs):
            for v in ids:
                await obs.wait_for(lambda m, v=v: m[0] == f"quadinv/{v}/state"
                                   and isinstance(m[1], dict) and m[1].get("phase") == "mission"
                                   and (position(m[1]) or [0, 0, 0])[2] < -2.8, timeout_s=120)
            await client.publish("quadinv/alpha/cmd", json.dumps(
                {"id": "g1", "command": "goto", "position_ned_m": list(target),
                 "speed_m_s": 2.0}), qos=1)
            await client.publish("quadinv/alpha/cmd", b"{not json", qos=1)
            ack = await obs.ack_for("quadinv/alpha/ack", "g1", timeout_s=30)
            bad = await obs.wait_for(lambda m: m[0] == "quadinv/alpha/ack"
                                     and m[1]["id"] is None, timeout_s=30)
            arrived = await obs.wait_for(
                lambda m: m[0] == "quadinv/alpha/state" and position(m[1]) is not None
                and math.dist(position(m[1]) or (0, 0, 0), target) < 0.25, timeout_s=120)
            monitor = await cli("mqtt-monitor", "--mqtt", broker.url, "--once", "--json",
                                "--wait", "0.5")
            async with asyncio.timeout(30):
                out, err = await monitor.communicate()
            assert monitor.returncode == 0, err.decode()
            for v in ids:
                await client.publish(f"quadinv/{v}/cmd",
                                     json.dumps({"id": "down", "command": "land"}), qos=1)
            lands = [await obs.ack_for(f"quadinv/{v}/ack", "down", timeout_s=30) for v in ids]
            results = {}
            for v, p in procs.items():
                async with asyncio.timeout(180):
                    stdout, stderr = await p.communicate()
                # a commanded land over MQTT that ends landed and disarmed is an ordered end
                assert p.returncode == 0, stderr.decode()[-2000:]
                results[v] = json.loads(stdout)
            offline = [await obs.wait_for(lambda m, v=v: m[0] == f"quadinv/{v}/status"
                                          and m[1]["status"] == "offline") for v in ids]
    finally:
        for p in procs.values():
            if p.returncode is None:
                p.kill()
                await p.wait()
    assert ack == {"id": "g1", "status": "accepted", "reason": ""}
    assert bad[1]["status"] == "rejected" and bad[1]["reason"].startswith("not JSON")
    assert arrived[1]["vehicle_id"] == "alpha"
    rows = {r["vehicle_id"]: r for r in json.loads(out)["vehicles"]}
    assert sorted(rows) == ["alpha", "bravo"]
    assert all(r["status"] == "online" and r["state_age_s"] is not None for r in rows.values())
    # the monitor's table has real values from the flights' state and control payloads
    assert rows["alpha"]["mode"] == "OFFBOARD" and rows["bravo"]["mode"] == "OFFBOARD"
    assert math.dist(rows["alpha"]["position_ned_m"], target) < 0.3
    assert abs(rows["bravo"]["position_ned_m"][2] + 3.0) < 0.3
    assert all(0.0 <= r["error_m"] < 0.2 and r["armed"] is True for r in rows.values())
    assert all(a["status"] == "accepted" for a in lands)
    for v in ids:
        assert results[v]["landed"] and results[v]["disarmed"], results[v]
        assert results[v]["failsafe"] == "remote land"
    assert len(offline) == 2


SHORT_HOP = short_hop_toml(2.0)


async def test_fly_with_mqtt_is_sys_of_the_vehicle_under_the_urls_prefix(
        broker: Broker, tmp_path: Path) -> None:
    """`quadinv-mav fly --mqtt URL` against `sim --mqtt URL` (instance 1: sysid 2), no
    --mqtt-id: both publish as sys2 (the vehicle's sysid, not our own 1) under ?prefix=."""
    mission = tmp_path / "short_hop.toml"
    mission.write_text(SHORT_HOP)
    url = f"{broker.url}?prefix=lab/fleet"
    api, client = free_udp_port(), free_udp_port()
    sim = await cli("sim", "--lockstep", "--instance", "1", "--no-gcs", "--api-port", str(api),
                    "--api-target", f"127.0.0.1:{client}", "--param", "COM_RCL_EXCEPT=6",
                    "--mqtt", url, "--mqtt-rate", "20")
    assert sim.stdout is not None
    console: list[bytes] = []

    async def drain() -> None:  # the emulator's console must never block on a full pipe
        assert sim.stdout is not None
        while line := await sim.stdout.readline():
            console.append(line)

    fly = None
    try:
        async with observer(broker, "#") as (_, obs), asyncio.TaskGroup() as tg:
            tg.create_task(drain(), name="sim-console")
            await obs.wait_for(lambda m: m[0] == "lab/fleet/sys2/ground_truth", timeout_s=30)
            fly = await cli("fly", "--connect", f"udpin://127.0.0.1:{client}", "--lockstep",
                            "--mission", str(mission), "--mqtt", url, "--no-figure", "--quiet",
                            "--json", "--log", str(tmp_path / "fly" / "flight.tlog"))
            async with asyncio.timeout(120):
                out, err = await fly.communicate()
            offline = await obs.wait_for(lambda m: m[0] == "lab/fleet/sys2/status"
                                         and m[1]["status"] == "offline", timeout_s=30)
            sim.send_signal(signal.SIGINT)
            async with asyncio.timeout(30):
                await sim.wait()
    finally:
        for p in (sim, fly):
            if p is not None and p.returncode is None:
                p.kill()
                await p.wait()
    assert fly.returncode == 0, err.decode()[-2000:]
    result = json.loads(out)
    assert result["mission_completed"] and result["landed"] and result["disarmed"], result
    topics = {t for t, _, _ in obs.messages}
    assert {"lab/fleet/sys2/state", "lab/fleet/sys2/control", "lab/fleet/sys2/stats",
            "lab/fleet/sys2/status", "lab/fleet/sys2/ground_truth"} <= topics
    assert all(t.startswith("lab/fleet/sys2/") for t in topics)  # nothing as sys1 or elsewhere
    states = [b for t, b, _ in obs.messages if t == "lab/fleet/sys2/state"]
    assert all(b["vehicle_id"] == "sys2" for b in states)
    assert min(b["position_ned_m"][2] for b in states) < -0.8  # it flew the 1 m hop
    assert offline[1]["vehicle_id"] == "sys2"
    assert sim.returncode == 0
    async with observer(broker, "lab/fleet/+/status") as (_, late):  # a later subscriber
        kept = await late.wait_for(lambda m: m[0] == "lab/fleet/sys2/status")
    assert kept[2] is True and kept[1]["status"] == "offline"
