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
