"""`quadinv-mav fly` / `demo` from the command line: JSON keys, logs, errors, Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from quadinv_mav.cli.main import main

CM = 0.01


@pytest.mark.io
@pytest.mark.slow
def test_demo_flies_case1_prints_json_and_writes_tlog_csv_and_figure(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tlog = tmp_path / "f1" / "flight.tlog"
    rc = main(["demo", "--json", "--log", str(tlog)])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    for key in ("rms_pos_err_m", "max_pos_err_m", "loop_rate_hz", "missed_deadlines", "landed",
                "disarmed"):
        assert key in out
    assert len(out["rms_pos_err_m"]) == 3 and all(e <= 1 * CM for e in out["rms_pos_err_m"])
    assert out["landed"] is True and out["disarmed"] is True and out["mission"] == "paper_case1"
    assert (tmp_path / "f1" / "flight.png").stat().st_size > 10_000
    assert (tmp_path / "f1" / "control.csv").read_text().startswith("t_s,in_mission,ref_n_m")
    # the tlog holds both directions and pymavlink reads it
    log = mavutil.mavlink_connection(str(tlog))
    seen: dict[tuple[str, int], int] = {}
    while (m := log.recv_match()) is not None:
        key = (m.get_type(), m.get_srcComponent())
        seen[key] = seen.get(key, 0) + 1
    assert seen[("SET_ATTITUDE_TARGET", 191)] > 5000  # ours, 250 Hz for > 20 s
    assert seen[("HEARTBEAT", 191)] >= 20
    assert seen[("ATTITUDE_QUATERNION", 1)] > 5000  # the autopilot's


def test_bad_mission_file_is_one_line_error(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "m.toml"
    bad.write_text('[mission]\nname = "x"\n[[mission.segment]]\nduration_s = -1\n')
    rc = main(["fly", "--mission", str(bad), "--connect", "udpin://127.0.0.1:1"])
    err = capsys.readouterr().err
    assert rc == 2 and "mission.segment[0]" in err and "Traceback" not in err


def test_bad_connection_string_is_one_line_error(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["fly", "--mission", "hover", "--connect", "udpin:localhost"])
    err = capsys.readouterr().err
    assert rc == 2 and "expected HOST:PORT" in err and "Traceback" not in err


def test_mqtt_with_the_mavsdk_backend_is_refused_not_ignored(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["fly", "--mission", "hover", "--backend", "mavsdk", "--mqtt",
               "mqtt://127.0.0.1:1", "--connect", "udpin://127.0.0.1:1",
               "--log", str(tmp_path / "f.tlog")])
    err = capsys.readouterr().err
    assert rc == 2 and "--backend pymavlink" in err and "Traceback" not in err


@pytest.mark.io
@pytest.mark.slow
def test_ctrl_c_lands_and_disarms(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "quadinv_mav.cli.main", "demo", "--no-figure",
         "--log", str(tmp_path / "flight.tlog")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    assert proc.stderr is not None
    for line in proc.stderr:  # progress lines: wait until the mission is under way
        if " mission " in line and "move" in line:
            break
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "landing and disarming" in err
    assert "landed True, disarmed True, failsafe: Ctrl-C" in out
    assert "NOT completed" in out


@pytest.mark.io
@pytest.mark.mavsdk
@pytest.mark.slow
def test_ctrl_c_lands_and_disarms_with_the_mavsdk_backend(tmp_path: Path) -> None:
    from offboard_sim import free_udp_port

    api, client = free_udp_port(), free_udp_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    sim = subprocess.Popen(
        [sys.executable, "-m", "quadinv_mav.cli.main", "sim", "--api-port", str(api),
         "--api-target", f"127.0.0.1:{client}", "--no-gcs", "--param", "COM_RCL_EXCEPT=6"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "quadinv_mav.cli.main", "fly", "--backend", "mavsdk",
             "--connect", f"udpin://127.0.0.1:{client}", "--mission", "hover", "--no-figure",
             "--log", str(tmp_path / "flight.tlog")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        assert proc.stderr is not None
        seen = []
        for line in proc.stderr:  # progress lines: wait until the mission is under way
            seen.append(line)
            if " mission " in line and "move" in line:
                break
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        sim.terminate()
        sim.wait(timeout=10)
    err = "".join(seen) + err
    assert proc.returncode == 130, err
    assert "landing and disarming" in err
    assert "landed True, disarmed True, failsafe: Ctrl-C" in out
    assert "NOT completed" in out
    assert (tmp_path / "control.csv").exists() and (tmp_path / "summary.json").exists()
    # MAVSDK's C++ log goes through `logging` (hidden at the default level), not its own lines
    assert "system_impl.cpp" not in err and "MAVSDK version" not in err


@pytest.mark.parametrize(("argv", "fragment"), [
    (["doctor", "--timeout", "-1"], "--timeout: -1 s must be in (0, 3600]"),
    (["doctor", "--timeout", "nan"], "--timeout: nan s"),
    (["fly", "--mission", "hover", "--target-sysid", "999"], "--target-sysid: 999 must be"),
    (["fly", "--mission", "hover", "--connect", "/dev/ttyUSB0", "--baud", "-3"],
     "baud -3 out of range"),
    (["fly", "--mission", "hover", "--mqtt", "notaurl", "--connect", "udpin://127.0.0.1:1"],
     "mqtt url: 'notaurl' is not mqtt://"),
    (["fly", "--mission", "hover", "--mqtt", "mqtt://127.0.0.1:1", "--mqtt-id", "a/b",
      "--connect", "udpin://127.0.0.1:1"], "--mqtt-id: 'a/b' must be"),
    (["fly", "--mission", "hover", "--backend", "mavsdk", "--lockstep", "--connect",
      "udpin://127.0.0.1:1"], "--lockstep needs --backend pymavlink"),
    (["demo", "--realtime"], "the paper's vehicle flies --output rates only in lockstep"),
    (["demo", "--backend", "mavsdk"], "--backend mavsdk runs on the wall clock, or use "
                                      "--vehicle sih_quadx"),
])
def test_bad_values_on_the_command_line_are_one_line_errors_at_once(
        argv: list[str], fragment: str, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and fragment in err and "Traceback" not in err
