"""Acceptance: MAVProxy (a real third-party GCS) connects to the emulator and lists the params."""

from __future__ import annotations

import asyncio
import shutil
import socket
import sys
from pathlib import Path

import pytest

from sim_bridge import SimBridge, SimConfig

pytestmark = [pytest.mark.io, pytest.mark.slow]


def _mavproxy() -> str | None:
    """mavproxy.py beside this interpreter (a venv not on PATH) or on PATH."""
    beside = Path(sys.executable).parent / "mavproxy.py"
    return str(beside) if beside.is_file() else shutil.which("mavproxy.py")


MAVPROXY = _mavproxy()


@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed")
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
