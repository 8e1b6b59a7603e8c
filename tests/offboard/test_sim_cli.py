"""`quadinv-mav sim --log`: the emulator records its API link as a tlog a client's tools read."""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from testkit import free_udp_port, short_hop_toml

from quadinv_mav.cli.main import main
from quadinv_mav.logs.reflight import command_stream
from quadinv_mav.logs.summary import summarize_tlog
from quadinv_mav.logs.tlog_reader import TlogReader

pytestmark = [pytest.mark.io, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
SHORT = short_hop_toml(1.0)


def test_sim_log_records_both_directions_like_the_clients_own_tlog(tmp_path, capsys):
    mission = tmp_path / "short_hop.toml"
    mission.write_text(SHORT)
    api, client = free_udp_port(), free_udp_port()
    sim_log, fly_log = tmp_path / "sim" / "sim.tlog", tmp_path / "fly" / "flight.tlog"
    sim = subprocess.Popen(
        [sys.executable, "-m", "quadinv_mav.cli.main", "sim", "--lockstep", "--no-gcs",
         "--api-port", str(api), "--api-target", f"127.0.0.1:{client}",
         "--param", "COM_RCL_EXCEPT=6", "--log", str(sim_log)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue[str] = queue.Queue()
    assert sim.stdout is not None
    # the emulator's console keeps printing: drain it so that the pipe never blocks it
    threading.Thread(target=lambda: [lines.put(x) for x in sim.stdout], daemon=True).start()
    try:
        ready = ""
        while not ready.startswith("sim: ready"):
            ready = lines.get(timeout=30)
        assert f"recording {sim_log}" in ready, ready
        rc = main(["fly", "--connect", f"udpin://127.0.0.1:{client}", "--lockstep",
                   "--mission", str(mission), "--log", str(fly_log), "--no-figure", "--quiet",
                   "--json"])
        res = json.loads(capsys.readouterr().out)
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=30)
        assert sim.stderr is not None
        err = sim.stderr.read()
    assert rc == 0 and res["mission_completed"] and res["landed"], res
    assert sim.returncode == 0, err
    # every setpoint the client sent, byte for byte and in order, is in the emulator's log as
    # a client's (link 3), and the vehicle's own frames are on link 0
    sent, received = command_stream(fly_log), command_stream(sim_log)
    assert len(sent.setpoints) > 1000 and received.setpoints == sent.setpoints
    s = summarize_tlog(TlogReader(sim_log))
    px4 = next(v for v in s["vehicles"] if v.get("autopilot") == "PX4")
    client_v = next(v for v in s["vehicles"] if v.get("type") == "ONBOARD_CONTROLLER")
    assert (px4["sysid"], px4["compid"], client_v["compid"]) == (1, 1, 191)
    assert s["by_type"]["SET_ATTITUDE_TARGET"] == len(sent.setpoints) and not s["skipped"]
    # lockstep stamps: the record times follow the simulated clock (the flight is ~8 s of
    # simulated time, run in about a second of wall time)
    assert abs(s["duration_s"] - px4["vehicle_clock_s"]) < 0.5


def test_sim_log_into_an_impossible_folder_is_a_one_line_error(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    rc = main(["sim", "--lockstep", "--no-gcs", "--api-port", "0", "--log",
               str(blocker / "sim.tlog")])
    err = capsys.readouterr().err
    assert rc == 2 and "--log" in err and "cannot create its folder" in err
    assert "Traceback" not in err
