"""The tlog of a real `quadinv-mav fly` (against `quadinv-mav sim --lockstep`): at the default
path, read by pymavlink's mavlogdump.py and by MAVExplorer's loader, re-flown identically
(`replay --reflight`), and readable up to its last record when the flight is killed with
SIGKILL."""

from __future__ import annotations

import datetime as dt
import json
import os
import queue
import signal
import subprocess
import sys
import threading
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from testkit import free_udp_port, short_hop_toml

from quadinv_mav.logs.tlog import LINK_OUTGOING
from quadinv_mav.logs.tlog_reader import TlogReader

pytestmark = [pytest.mark.io, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"
SHORT = short_hop_toml(1.0)


@contextmanager
def _emulator() -> Iterator[int]:
    """`quadinv-mav sim --lockstep` in a subprocess; yields the UDP port `fly` listens on."""
    api, client = free_udp_port(), free_udp_port()
    sim = subprocess.Popen(
        [sys.executable, "-m", "quadinv_mav.cli.main", "sim", "--lockstep", "--no-gcs",
         "--api-port", str(api), "--api-target", f"127.0.0.1:{client}",
         "--param", "COM_RCL_EXCEPT=6"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    lines: queue.Queue[str] = queue.Queue()
    assert sim.stdout is not None
    threading.Thread(target=lambda: [lines.put(x) for x in sim.stdout], daemon=True).start()
    try:
        while not lines.get(timeout=90).startswith("sim: ready"):
            pass
        yield client
    finally:
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=30)
        except subprocess.TimeoutExpired:
            sim.kill()
            sim.wait()


def _fly(client: int, mission: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "quadinv_mav.cli.main", "fly", "--connect",
            f"udpin://127.0.0.1:{client}", "--lockstep", "--mission", str(mission),
            "--no-figure", *extra]


def _env() -> dict[str, str]:
    """The environment of a user's shell: no MAVLINK20, the repository importable."""
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    return env


def _ours(path: Path) -> tuple[TlogReader, Counter[str]]:
    reader = TlogReader(path, decode=None)
    list(reader.records())
    return reader, Counter({reader.codec.name(k): v for k, v in reader.stats.by_msgid.items()})


def _mavlogdump_types(path: Path) -> Counter[str]:
    """Message types as pymavlink's mavlogdump.py prints them (``--format json``)."""
    out = subprocess.run([sys.executable, str(MAVLOGDUMP), "--format", "json", str(path)],
                         capture_output=True, text=True, env=_env(), timeout=120, check=True)
    return Counter(json.loads(line)["meta"]["type"] for line in out.stdout.splitlines()
                   if line.startswith("{"))


def test_a_fly_tlog_at_the_default_path_is_read_by_pymavlink_tools_and_reflies_identically(
        tmp_path):
    mission = tmp_path / "short_hop.toml"
    mission.write_text(SHORT)
    day = dt.datetime.now().strftime("%Y-%m-%d")
    with _emulator() as client:
        done = subprocess.run(_fly(client, mission, "--quiet", "--json"), cwd=tmp_path,
                              capture_output=True, text=True, env=_env(), timeout=180)
    assert done.returncode == 0, done.stderr[-2000:]
    res = json.loads(done.stdout)
    assert res["mission_completed"] and res["landed"], res
    flights = sorted((tmp_path / "logs").glob("*/flight*/flight.tlog"))
    assert len(flights) == 1 and flights[0].parent.name == "flight1"
    assert flights[0].parent.parent.name in (day, dt.datetime.now().strftime("%Y-%m-%d"))
    path = flights[0]
    reader, ours = _ours(path)
    assert not reader.stats.skipped and ours["SET_ATTITUDE_TARGET"] > 500
    assert _mavlogdump_types(path) == ours
    # MAVExplorer's loadfile(): mavlink_connection(...), then _count, messages, flight modes
    from pymavlink import mavutil

    mlog = mavutil.mavlink_connection(str(path), notimestamps=False, zero_time_base=False,
                                      progress_callback=lambda pct: None)
    assert mlog._count == reader.stats.messages
    assert {"HEARTBEAT", "SET_ATTITUDE_TARGET", "ATTITUDE_QUATERNION"} <= set(mlog.messages)
    modes = [m[0] for m in mlog.flightmode_list()]
    # the land segment lands in offboard (our touchdown, then PX4's auto-disarm): no AUTO.LAND
    assert modes[-1] == "OFFBOARD"
    # re-flight: the same mission flown again (demo's emulator, lockstep) sends the same
    # mission setpoints as this `fly` did against `sim`
    again = subprocess.run([sys.executable, "-m", "quadinv_mav.cli.main", "replay", str(path),
                            "--reflight", "--mission", str(mission), "--json"], cwd=tmp_path,
                           capture_output=True, text=True, env=_env(), timeout=180)
    r = json.loads(again.stdout)
    assert again.returncode == 0 and r["identical"], (r, again.stderr[-2000:])
    assert r["mission_setpoints"][0] == r["mission_setpoints"][1] > 1000


def test_a_killed_fly_leaves_a_log_readable_up_to_its_last_record(tmp_path):
    mission = tmp_path / "short_hop.toml"
    mission.write_text(SHORT)
    path = tmp_path / "killed" / "flight.tlog"
    with _emulator() as client:
        proc = subprocess.Popen(_fly(client, mission, "--log", str(path)), cwd=tmp_path,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                env={**_env(), "PYTHONUNBUFFERED": "1"})
        assert proc.stderr is not None
        try:
            for line in proc.stderr:  # progress lines: kill it in the middle of the mission
                if " mission " in line and "move" in line:
                    break
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    reader, ours = _ours(path)
    # every record whole: nothing skipped, not even a truncated tail
    assert reader.stats.skipped == {} and reader.stats.messages > 250
    sent = Counter(m.msgid for m in TlogReader(path, decode=None) if m.link_id == LINK_OUTGOING)
    assert sent[82] > 250 and ours["ATTITUDE_QUATERNION"] > 250  # both directions
    assert _mavlogdump_types(path) == ours
