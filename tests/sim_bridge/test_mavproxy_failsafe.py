"""The MAVProxy flow of issue 12 as on PX4: `arm throttle` in Hold with no RC is no failsafe
and no climb; DO_SET_MODE Position is accepted and kept. MAVProxy reads its commands from a
pipe, each sent once MAVProxy has printed the answer to the previous one (events, no sleeps)."""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

import pytest
from test_mavproxy import MAVPROXY
from testkit import free_udp_port

from sim_bridge import SimBridge, SimConfig

pytestmark = [pytest.mark.io, pytest.mark.slow]


async def _until(proc: asyncio.subprocess.Process, lines: list[str], needle: str) -> None:
    assert proc.stdout is not None
    while not any(needle in ln for ln in lines):
        raw = await proc.stdout.readline()
        assert raw, "MAVProxy ended:\n" + "\n".join(lines)
        lines.append(raw.decode(errors="replace").rstrip())


async def _sim_time(sim: SimBridge, t_s: float) -> None:
    """Wait until the emulator's clock (running by itself in real time) reaches ``t_s``."""
    loop = asyncio.get_running_loop()
    reached = asyncio.Event()

    def check() -> None:
        if sim.time_s >= t_s:
            reached.set()
        else:
            loop.call_later(0.01, check)
    check()
    async with asyncio.timeout(30.0):
        await reached.wait()


@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed")
async def test_mavproxy_arm_in_hold_without_rc_then_position_is_kept(tmp_path: Path) -> None:
    port = free_udp_port()
    cfg = SimConfig.from_vehicle_file("sih_quadx", lockstep=False, speed=2.0, api_port=0,
                                      api_target=("127.0.0.1", port), gcs_link=False)
    async with SimBridge(cfg) as sim:
        proc = await asyncio.create_subprocess_exec(
            sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}",
            stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT, cwd=tmp_path)
        assert proc.stdin is not None
        lines: list[str] = []
        try:
            async with asyncio.timeout(90.0):
                await _until(proc, lines, "Detected vehicle")
                proc.stdin.write(b"arm throttle\n")
                await _until(proc, lines, "ARMED")
                await _sim_time(sim, sim.time_s + 3.0)  # six times COM_RC_LOSS_T
                assert sim.armed and sim.mode.name == "HOLD"
                assert sim.truth.position_ned_m[2] > -0.05  # no climb
                # DO_SET_MODE Position (this MAVProxy's `mode posctl` does not parse for PX4)
                proc.stdin.write(b"long DO_SET_MODE 1 3 0\n")
                await _until(proc, lines, "DO_SET_MODE: ACCEPTED")
                await _sim_time(sim, sim.time_s + 1.0)
                assert sim.mode.name == "POSCTL" and sim.armed  # kept: no bounce to Return
        finally:
            if proc.returncode is None:
                proc.kill()  # with its stdin a pipe, MAVProxy ignores SIGTERM
            await proc.wait()
    text = "\n".join(lines)
    assert "Failsafe" not in text and "Manual control lost" not in text, text
