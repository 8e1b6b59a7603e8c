"""Several vehicles on one broker, the monitor CLI, ground truth, the last will."""

from __future__ import annotations

import asyncio
import json
import os
import pty
import signal
import sys
import textwrap
from pathlib import Path

import pytest
from mqtt_testkit import Broker, FencedCommander, observer

from quadinv_mav.mqtt.adapter import MqttAdapter
from quadinv_mav.mqtt.ground_truth import GroundTruthPublisher
from quadinv_mav.mqtt.settings import TlsOptions

pytestmark = [pytest.mark.io, pytest.mark.mqtt]

REPO = Path(__file__).resolve().parents[2]


async def run_cli(*argv: str, timeout_s: float = 30.0,
                  env: dict[str, str] | None = None) -> tuple[int, str, str]:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "quadinv_mav.cli.main", *argv,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, cwd=REPO, env=env)
    async with asyncio.timeout(timeout_s):
        out, err = await proc.communicate()
    assert proc.returncode is not None
    return proc.returncode, out.decode(), err.decode()


async def test_monitor_shows_every_vehicle_with_its_state_and_status(broker: Broker) -> None:
    a = FencedCommander(vehicle_id="sys1")
    b = FencedCommander(vehicle_id="sys2")
    async with MqttAdapter(broker.url, "sys1", a) as v1, MqttAdapter(broker.url, "sys2", b) as v2, \
            GroundTruthPublisher(broker.url, "sys2", rate_hz=50.0) as truth:
        v1.publish("state", {"mode": "OFFBOARD", "armed": True,
                             "position_ned_m": [1.0, 2.0, -3.0]})
        v1.publish("control", {"position_error_m": 0.25})
        v1.publish("stats", {"loop_rate_hz": 249.5})
        v2.publish("state", {"mode": "HOLD", "armed": False, "position_ned_m": [-4.0, 0.0, 0.0]})
        truth.publish(t_s=1.5, position_ned_m=(-4.01, 0.0, 0.0), velocity_ned_m_s=(0.0, 0.0, 0.0),
                      q_ned_frd=(1.0, 0.0, 0.0, 0.0), omega_frd_rad_s=(0.0, 0.0, 0.0))
        # Wait until the broker holds each retained value.
        async with observer(broker, "quadinv/+/+") as (_, obs):
            for topic in ("sys1/state", "sys1/stats", "sys2/state", "sys2/ground_truth"):
                await obs.wait_for(lambda m, t=topic: m[0] == f"quadinv/{t}")
        rc, out, err = await run_cli("mqtt-monitor", "--mqtt", broker.url, "--once", "--json",
                                     "--wait", "0.5")
        assert rc == 0, err
        rc_t, table, err_t = await run_cli("mqtt-monitor", "--mqtt", broker.url, "--count", "2",
                                           "--wait", "0.3", "--interval", "0.1")
    doc = json.loads(out)
    rows = {r["vehicle_id"]: r for r in doc["vehicles"]}
    assert sorted(rows) == ["sys1", "sys2"]
    s1, s2 = rows["sys1"], rows["sys2"]
    assert (s1["status"], s1["mode"], s1["armed"]) == ("online", "OFFBOARD", True)
    assert s1["position_ned_m"] == [1.0, 2.0, -3.0]
    assert 0.0 <= s1["state_age_s"] < 10.0
    # control is not retained: the monitor sees its error only if it was live when sent
    assert s1["loop_rate_hz"] == 249.5
    assert (s2["status"], s2["mode"], s2["armed"]) == ("online", "HOLD", False)
    assert s2["truth_position_ned_m"] == [-4.01, 0.0, 0.0]
    assert rc_t == 0, err_t
    assert table.count("vehicle") == 2 and "OFFBOARD" in table and "HOLD" in table
    assert "(1.0, 2.0, -3.0)" in table


async def test_one_url_with_a_prefix_serves_the_vehicle_and_the_monitor(broker: Broker) -> None:
    url = f"{broker.url}/?prefix=lab/quadinv&state_hz=50"
    commander = FencedCommander()
    async with MqttAdapter(url, "sys7", commander) as v, \
            observer(broker, "lab/quadinv/sys7/+", "quadinv/#") as (client, obs):
        v.publish("state", {"mode": "HOLD", "armed": True, "position_ned_m": [1.0, 0.0, -2.0]})
        await obs.wait_for(lambda m: m[0] == "lab/quadinv/sys7/state")
        await client.publish("lab/quadinv/sys7/cmd", json.dumps({"id": 1, "command": "hold"}),
                             qos=1)
        ack = await obs.wait_for(lambda m: m[0] == "lab/quadinv/sys7/ack")
        rc, out, err = await run_cli("mqtt-monitor", "--mqtt", url, "--once", "--json",
                                     "--wait", "0.3")
        rc_d, out_d, _ = await run_cli("mqtt-monitor", "--mqtt", broker.url, "--once", "--json",
                                       "--wait", "0.3")
    assert ack[1] == {"id": 1, "status": "accepted", "reason": ""}
    assert rc == 0, err
    assert [(r["vehicle_id"], r["mode"], r["status"]) for r in json.loads(out)["vehicles"]] == \
        [("sys7", "HOLD", "online")]
    assert rc_d == 0 and json.loads(out_d)["vehicles"] == []  # nothing under quadinv/
    assert not any(t.startswith("quadinv/") for t, _, _ in obs.messages)


async def test_the_live_monitor_redraws_its_table_as_vehicles_change_until_ctrl_c(
        broker: Broker) -> None:
    leader, follower = pty.openpty()  # a terminal: the monitor redraws in place
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "quadinv_mav.cli.main", "mqtt-monitor", "--mqtt", broker.url,
        "--wait", "0.1", "--interval", "0.1", cwd=REPO, stdout=follower,
        stderr=asyncio.subprocess.PIPE)
    os.close(follower)
    screen = bytearray()
    loop = asyncio.get_running_loop()

    async def until_seen(text: bytes, times: int = 1) -> None:
        async with asyncio.timeout(20):
            while screen.count(text) < times:
                screen.extend(await loop.run_in_executor(None, os.read, leader, 65536))

    try:
        async with MqttAdapter(broker.url, "sys1", FencedCommander()) as v:
            v.publish("state", {"mode": "POSCTL", "armed": False,
                                "position_ned_m": [0.0, 0.0, 0.0]})
            await until_seen(b"POSCTL")
            v.publish("state", {"mode": "OFFBOARD", "armed": True,
                                "position_ned_m": [1.5, 0.0, -2.0]})
            await until_seen(b"(1.5, 0.0, -2.0)")
        await until_seen(b"offline")
        await until_seen(b"\x1b[H\x1b[2J", screen.count(b"\x1b[H\x1b[2J") + 1)  # frame done
        proc.send_signal(signal.SIGINT)
        async with asyncio.timeout(20):
            _, err = await proc.communicate()
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
        os.close(leader)
    text = screen.decode(errors="replace")
    assert text.count("\x1b[H\x1b[2J") >= 3  # redrawn in place, several times
    frames = text.split("\x1b[H\x1b[2J")
    first_seen = [next(i for i, f in enumerate(frames) if word in f)
                  for word in ("POSCTL", "OFFBOARD", "offline")]
    assert first_seen == sorted(first_seen)  # the same table, redrawn as the vehicle changed
    done = frames[-2]  # the last frame is the one being drawn when Ctrl-C came
    assert "OFFBOARD" in done and "offline" in done and "POSCTL" not in done
    assert proc.returncode == 130 and b"Traceback" not in err
    assert err.decode().strip() == "quadinv-mav mqtt-monitor: interrupted"


async def test_the_monitor_works_over_tls_with_a_password(tmp_path: Path) -> None:
    secure = Broker(tmp_path, users={"ops": "pa ss"}, tls=True)
    secure.start()
    try:
        async with MqttAdapter(secure.url, "sys4", FencedCommander(),
                               tls=TlsOptions(str(secure.ca_file)), username="ops",
                               password="pa ss") as v:
            v.publish("state", {"mode": "HOLD", "armed": False, "position_ned_m": [0, 0, 0]})
            async with observer(secure, "quadinv/sys4/state") as (_, obs):
                await obs.wait_for(lambda m: m[0] == "quadinv/sys4/state")
            env = {**os.environ, "OPS_PW": "pa ss"}
            by_options = await run_cli(
                "mqtt-monitor", "--mqtt", secure.url, "--username", "ops", "--password-env",
                "OPS_PW", "--tls-ca", str(secure.ca_file), "--once", "--json", "--wait", "0.3",
                env=env)
            by_url = await run_cli(  # everything in the URL but the password
                "mqtt-monitor", "--mqtt",
                f"mqtts://ops@127.0.0.1:{secure.port}?ca_file={secure.ca_file}", "--once",
                "--json", "--wait", "0.3", env={**os.environ, "QUADINV_MQTT_PASSWORD": "pa ss"})
            wrong = await run_cli(
                "mqtt-monitor", "--mqtt", secure.url, "--username", "ops", "--tls-ca",
                str(secure.ca_file), "--once", "--connect-timeout", "1", env=os.environ.copy())
    finally:
        secure.stop()
    for rc, out, err in (by_options, by_url):
        assert rc == 0, err
        assert [(r["vehicle_id"], r["mode"], r["status"])
                for r in json.loads(out)["vehicles"]] == [("sys4", "HOLD", "online")]
    rc, out, err = wrong  # no password at all
    assert rc == 2 and "Not authorized" in err and "Traceback" not in err


async def test_monitor_reports_an_unreachable_broker_as_one_line() -> None:
    from mqtt_testkit import free_port
    rc, out, err = await run_cli("mqtt-monitor", "--mqtt", f"mqtt://127.0.0.1:{free_port()}",
                                 "--once", "--connect-timeout", "0.5")
    assert rc == 2 and out == ""
    assert err.startswith("quadinv-mav mqtt-monitor: error: cannot connect to MQTT broker")
    assert "Traceback" not in err


async def test_a_vehicle_that_dies_is_marked_offline_by_its_last_will(broker: Broker) -> None:
    script = textwrap.dedent(f"""
        import asyncio, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from mqtt_testkit import FencedCommander
        from quadinv_mav.mqtt.adapter import MqttAdapter
        async def main():
            async with MqttAdapter({broker.url!r}, "doomed", FencedCommander(), keepalive_s=2):
                print("ready", flush=True)
                await asyncio.sleep(60)
        asyncio.run(main())
    """)
    proc = await asyncio.create_subprocess_exec(sys.executable, "-c", script, cwd=REPO,
                                                stdout=asyncio.subprocess.PIPE)
    try:
        assert proc.stdout is not None
        async with asyncio.timeout(20):
            assert (await proc.stdout.readline()).strip() == b"ready"
        rc, out, _ = await run_cli("mqtt-monitor", "--mqtt", broker.url, "--once", "--json",
                                   "--wait", "0.3")
        assert json.loads(out)["vehicles"][0]["status"] == "online"
    finally:
        os.kill(proc.pid, signal.SIGKILL)  # no clean disconnect: the broker sends the will
        await proc.wait()
    rc, out, err = await run_cli("mqtt-monitor", "--mqtt", broker.url, "--once", "--json",
                                 "--wait", "0.5")
    assert rc == 0, err
    assert [(r["vehicle_id"], r["status"]) for r in json.loads(out)["vehicles"]] == \
        [("doomed", "offline")]


async def test_two_processes_with_the_same_vehicle_id_are_reported_not_stormed(
        broker: Broker, caplog: pytest.LogCaptureFixture) -> None:
    from quadinv_mav.mqtt.backoff import Backoff

    def backoff() -> Backoff:
        return Backoff(initial_s=0.02, max_s=0.3)

    async with MqttAdapter(broker.url, "twin", FencedCommander(), backoff=backoff()) as a, \
            MqttAdapter(broker.url, "twin", FencedCommander(), backoff=backoff()) as b:
        async with asyncio.timeout(20):
            while "the same vehicle id" not in caplog.text:  # noqa: ASYNC110 - a log line
                await asyncio.sleep(0.05)
        connects = a.link.stats.connects + b.link.stats.connects
    assert "is another process connected as quadinv-quadinv-twin" in caplog.text
    # Short-lived connections do not reset the backoff: tens of reconnects, not hundreds.
    assert connects < 40
