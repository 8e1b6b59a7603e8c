"""The user's path on the command line: `fly` refuses a failsafe finding with the fix,
`doctor --fix` sets it and says so, and the same `fly` then flies (emulator in lockstep)."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from testkit import free_udp_port, short_hop_toml

from quadinv_mav.cli.main import main


@pytest.fixture
def px4_1_13_sim() -> Iterator[str]:
    """`quadinv-mav sim --lockstep` reporting PX4 1.13.3 with its defaults (COM_RCL_EXCEPT 0)."""
    api, client = free_udp_port(), free_udp_port()
    sim = subprocess.Popen(
        [sys.executable, "-m", "quadinv_mav.cli.main", "sim", "--lockstep", "--api-port",
         str(api), "--api-target", f"127.0.0.1:{client}", "--no-gcs", "--px4-version", "1.13.3"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        yield f"udpin://127.0.0.1:{client}"
    finally:
        sim.terminate()
        sim.wait(timeout=10)


@pytest.mark.io
@pytest.mark.slow
def test_fly_refuses_then_doctor_fix_then_fly_completes(
        px4_1_13_sim: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission = tmp_path / "hop.toml"
    mission.write_text(short_hop_toml(1.0))
    fly = ["fly", "--lockstep", "--connect", px4_1_13_sim, "--mission", str(mission),
           "--no-figure", "--quiet", "--log", str(tmp_path / "f" / "flight.tlog")]
    rc = main(fly)
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err  # an error before flying: nothing armed
    refusal = [ln for ln in err.splitlines() if "COM_RCL_EXCEPT" in ln]
    assert len(refusal) == 1 and "refusing to fly" in refusal[0]
    assert "`param set COM_RCL_EXCEPT 6`" in refusal[0]
    assert "--force" in refusal[0] and "doctor --fix" in refusal[0]

    rc = main(["doctor", "--connect", px4_1_13_sim, "--fix"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "[SET ] set COM_RCL_EXCEPT 0 -> 6 (confirmed by PARAM_VALUE)" in out
    assert "[ok  ] COM_RCL_EXCEPT  = 6" in out and "verdict: ready for offboard" in out

    rc = main(fly)
    out = capsys.readouterr().out
    assert rc == 0 and "mission short_hop (rates, lockstep): completed" in out
