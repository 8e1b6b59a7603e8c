"""Acceptance: MAVProxy (a real third-party GCS) connects to the emulator and lists the params,
and flies a mission (`wp load`, `arm throttle`, `mode MISSION`, `wp list`)."""

from __future__ import annotations

import asyncio
import math
import shutil
import socket
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from sim_bridge import SimBridge, SimConfig

pytestmark = [pytest.mark.io, pytest.mark.slow]


def _mavproxy() -> str | None:
    """mavproxy.py beside this interpreter (a venv not on PATH) or on PATH."""
    beside = Path(sys.executable).parent / "mavproxy.py"
    return str(beside) if beside.is_file() else shutil.which("mavproxy.py")


MAVPROXY = _mavproxy()


@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed (a [test] extra)")
async def test_mavproxy_connects_and_receives_every_parameter(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = SimConfig.from_vehicle_file("sih_quadx", lockstep=False, api_port=0,
                                      api_target=("127.0.0.1", port), gcs_link=False)
    async with SimBridge(cfg) as sim:
        proc = await asyncio.create_subprocess_exec(
            sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}", "--non-interactive",
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT, cwd=tmp_path)
        lines: list[str] = []
        try:
            async with asyncio.timeout(60.0):
                assert proc.stdout is not None
                while True:
                    raw = await proc.stdout.readline()
                    if not raw:
                        break
                    lines.append(raw.decode(errors="replace").rstrip())
                    if lines[-1].startswith("Received") and "parameters" in lines[-1]:
                        break
        finally:
            if proc.returncode is None:
                proc.terminate()
            await proc.wait()
    text = "\n".join(lines)
    assert "Detected vehicle 1:1" in text, text
    assert f"Received {len(sim.params)} parameters" in text, text
    assert "fence breach" not in text.lower()


@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed")
async def test_mavproxy_signing_setup_provisions_the_emulator_and_signs_both_ways(
        tmp_path: Path) -> None:
    """MAVProxy's ``signing setup PASSPHRASE`` (headless, commands on stdin): SETUP_SIGNING
    gives a --require-signing emulator its key (SHA-256 of the passphrase); then, with
    MAVProxy refusing unsigned frames (``set allow_unsigned 0``), its signed COMMAND_LONG is
    accepted and the emulator's signed COMMAND_ACK checks out in MAVProxy."""
    import hashlib

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = SimConfig.from_vehicle_file("sih_quadx", lockstep=False, api_port=0,
                                      api_target=("127.0.0.1", port), gcs_link=False,
                                      require_signing=True)
    async with SimBridge(cfg) as sim:
        proc = await asyncio.create_subprocess_exec(
            sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}",
            stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT, cwd=tmp_path)
        assert proc.stdin is not None and proc.stdout is not None
        lines: list[str] = []

        async def until(text: str) -> None:
            assert proc.stdout is not None
            while True:
                raw = await proc.stdout.readline()
                assert raw, "\n".join(lines)
                lines.append(raw.decode(errors="replace").rstrip())
                if text in lines[-1]:
                    return

        try:
            async with asyncio.timeout(60.0):
                await until("parameters")  # "Received 89 parameters": connected, unsigned
                proc.stdin.write(b"set allow_unsigned 0\nsigning setup hunter2\n")
                await until("Signing: key")  # the emulator's (signed) STATUSTEXT
                assert sim.signing.active
                signed_before = sim.signing.accepted_signed
                proc.stdin.write(b"long REQUEST_AUTOPILOT_CAPABILITIES 1\n")
                await until("Got COMMAND_ACK: REQUEST_AUTOPILOT_CAPABILITIES: ACCEPTED")
        finally:
            await _stop(proc)
    assert sim.signing.state is not None
    assert sim.signing.state.key.secret == hashlib.sha256(b"hunter2").digest()
    assert sim.signing.accepted_signed > signed_before and sim.signing.rejected == {}


async def _stop(proc: asyncio.subprocess.Process) -> None:
    """Terminate MAVProxy; kill it if its interactive console does not exit in 5 s."""
    if proc.returncode is None:
        proc.terminate()
        try:
            async with asyncio.timeout(5.0):
                await proc.wait()
        except TimeoutError:
            proc.kill()
            await proc.wait()
EARTH_R_M = 6371000.0  # the emulator's projection (sim_bridge/telemetry.py)
HOME = (47.397742, 8.545594, 488.0)
# seq, command, north m, east m, altitude above home m (QGC WPL 110, frame 3 relative)
MISSION = ((0, 22, 0.0, 0.0, 5.0), (1, 16, 8.0, 0.0, 5.0), (2, 16, 8.0, 8.0, 6.0),
           (3, 16, 0.0, 8.0, 5.0), (4, 21, 0.0, 0.0, 0.0))
ACCEPT_M = 0.3  # each waypoint's acceptance radius (param2): the vehicle must reach it


def _wpl(path: Path) -> None:
    lines = ["QGC WPL 110"]
    for seq, cmd, n, e, alt in MISSION:
        lat = HOME[0] + math.degrees(n / EARTH_R_M)
        lon = HOME[1] + math.degrees(e / (EARTH_R_M * math.cos(math.radians(HOME[0]))))
        p2 = ACCEPT_M if cmd == 16 else 0.0
        lines.append(f"{seq}\t{int(seq == 0)}\t3\t{cmd}\t0\t{p2}\t0\t0\t{lat:.8f}\t{lon:.8f}"
                     f"\t{alt}\t1")
    path.write_text("\n".join(lines) + "\n")


async def _run_mavproxy(tmp_path: Path, port: int, cmd: str, done: Callable[[str], bool],
                        lines: list[str], timeout_s: float,
                        until: asyncio.Event | None = None) -> None:
    """MAVProxy with a --cmd script, non-interactive, until ``done(line)`` or ``until``.
    ``udpout`` to the emulator's port: --cmd runs at start-up, before MAVProxy has heard
    anything (on ``udpin`` it would not know where to send yet)."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable, str(MAVPROXY), f"--master=udpout:127.0.0.1:{port}", "--non-interactive",
        "--target-system=1", "--target-component=1", f"--cmd={cmd}",
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT, cwd=tmp_path)
    assert proc.stdout is not None

    async def read() -> None:
        assert proc.stdout is not None
        while True:
            raw = await proc.stdout.readline()
            if not raw:
                return
            lines.append(raw.decode(errors="replace").rstrip())
            if done(lines[-1]):
                return
    try:
        async with asyncio.timeout(timeout_s):
            reader = asyncio.create_task(read())
            if until is None:
                await reader
            else:
                waiter = asyncio.create_task(until.wait())
                await asyncio.wait([reader, waiter], return_when=asyncio.FIRST_COMPLETED)
                assert until.is_set(), "\n".join(lines[-30:])
                reader.cancel()
                waiter.cancel()
    finally:
        if proc.returncode is None:
            proc.terminate()
        await proc.wait()


@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed")
async def test_mavproxy_uploads_and_flies_a_three_waypoint_mission_and_lands(
        tmp_path: Path) -> None:
    """At the emulator's defaults (no RC, no parameter set): `wp load`, `arm throttle`, then
    Mission mode by DO_SET_MODE (MAVProxy 1.8's `mode MISSION` cannot encode PX4's mode
    tuple: "required argument is not a float"; `long DO_SET_MODE 1 4 4` is what it sends
    otherwise), repeated each second until the upload is in (--cmd runs at start-up, all at
    once); the mission flown to its LAND item and the auto-disarm; then a second MAVProxy's
    `wp list` downloads the same five items."""
    _wpl(tmp_path / "mission.txt")
    landed = asyncio.Event()
    events: list[str] = []

    def on_event(ev: Any) -> None:
        events.append(ev.text)
        if ev.text == "Disarmed by landing":
            landed.set()
    cfg = SimConfig.from_vehicle_file("sih_quadx", lockstep=False, speed=2.0, api_port=0,
                                      gcs_link=False)
    targets = [(n, e, -alt) for _, _, n, e, alt in MISSION]
    closest = [math.inf] * len(targets)
    async with SimBridge(cfg, on_event=on_event) as sim:
        quantum = sim.run_quantum

        def tap() -> None:  # the ground truth after every quantum
            quantum()
            p = sim.truth.position_ned_m
            for i, tg in enumerate(targets):
                closest[i] = min(closest[i], math.dist(p, tg))
        sim.run_quantum = tap  # type: ignore[method-assign]
        lines: list[str] = []
        port = sim.api_port
        await _run_mavproxy(tmp_path, port, "wp load mission.txt; arm throttle; "
                            "repeat add 1 long DO_SET_MODE 1 4 4",
                            lambda line: False, lines, 150.0, until=landed)
        text = "\n".join(lines)
        assert "Loaded 5 waypoints" in text and "Sent all 5 waypoints" in text, text
        assert "Armed by external command" in events and "Mode: Mission" in events, events
        assert not any("Failsafe" in e for e in events), events
        # the takeoff reached on altitude within NAV_MC_ALT_RAD (a multicopter's rule,
        # mission_block.cpp), every other item's position within 0.5 m, landed on the LAND item
        assert closest[0] < sim.params["NAV_MC_ALT_RAD"] and max(closest[1:]) < 0.5, closest
        n, e, d = sim.truth.position_ned_m
        assert math.hypot(n, e) < 0.5 and d == pytest.approx(0.0, abs=0.05)
        assert sim.autopilot.mission_nav.reached == 4 and not sim.armed
        listed: list[str] = []
        await _run_mavproxy(tmp_path, port, "wp list",
                            lambda line: line.startswith("Saved 5 waypoints"), listed, 30.0)
    saved = (tmp_path / "way.txt").read_text().split("\n")
    assert saved[0] == "QGC WPL 110"
    rows = [r.split("\t") for r in saved[1:] if r.strip()]
    assert [int(r[3]) for r in rows] == [22, 16, 16, 16, 21]
    for r, (_, _, n, e, alt) in zip(rows, MISSION, strict=True):
        lat = HOME[0] + math.degrees(n / EARTH_R_M)
        lon = HOME[1] + math.degrees(e / (EARTH_R_M * math.cos(math.radians(HOME[0]))))
        assert (float(r[8]), float(r[9])) == pytest.approx((lat, lon), abs=1e-6)  # its %.6f
        assert float(r[10]) == alt
