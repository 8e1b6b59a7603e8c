"""`fly` without --lockstep against `sim --lockstep`: it finds the lockstep clock during the
pre-stream (before arming), says so in one line and flies on the emulator's clock."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from testkit import short_hop_toml

pytestmark = [pytest.mark.io, pytest.mark.slow]

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "logs"))
from test_fly_tlog import _emulator, _env  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


def test_fly_switches_to_a_lockstep_emulators_clock_by_itself(tmp_path: Path) -> None:
    mission = tmp_path / "hop.toml"
    mission.write_text(short_hop_toml(1.0))
    log = tmp_path / "flight" / "flight.tlog"
    with _emulator() as client:
        r = subprocess.run(
            [sys.executable, "-m", "quadinv_mav.cli.main", "fly", "--connect",
             f"udpin://127.0.0.1:{client}", "--mission", str(mission), "--no-figure",
             "--quiet", "--json", "--log", str(log)],
            cwd=REPO, env=_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    notes = [ln for ln in r.stderr.splitlines() if "flying on its clock" in ln]
    assert len(notes) == 1 and "lockstep emulator" in notes[0], r.stderr[-2000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["lockstep"] is True and res["mission_completed"] and res["landed"]
    # the wall-clock attempt's recording is kept beside the flight's
    assert log.is_file() and log.with_suffix(".wallclock.tlog").is_file()
