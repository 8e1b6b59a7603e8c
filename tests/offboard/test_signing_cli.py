"""`sim --signing-key FILE --require-signing` and `fly --signing-key FILE` from the command line:
a signed flight, its tlog (signed frames as received), and one-line errors for bad keys."""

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
from quadinv_mav.logs.summary import summarize_tlog
from quadinv_mav.logs.tlog_reader import TlogReader
from quadinv_mav.mavlink.signing import SigningKey, write_key_file

REPO = Path(__file__).resolve().parents[2]
KEY = SigningKey(bytes.fromhex("0123456789abcdef" * 4))


@pytest.mark.io
@pytest.mark.slow
def test_a_signed_flight_from_the_command_line_completes_and_its_tlog_holds_signed_frames(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    key_file = tmp_path / "mav.key"
    write_key_file(key_file, KEY)
    mission = tmp_path / "short_hop.toml"
    mission.write_text(short_hop_toml(1.0))
    api, client = free_udp_port(), free_udp_port()
    fly_log = tmp_path / "fly" / "flight.tlog"
    sim = subprocess.Popen(
        [sys.executable, "-m", "quadinv_mav.cli.main", "sim", "--lockstep", "--no-gcs",
         "--api-port", str(api), "--api-target", f"127.0.0.1:{client}",
         "--param", "COM_RCL_EXCEPT=6", "--signing-key", str(key_file), "--require-signing"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue[str] = queue.Queue()
    assert sim.stdout is not None
    out_lines: list[str] = []

    def drain() -> None:
        assert sim.stdout is not None
        for x in sim.stdout:
            out_lines.append(x)
            lines.put(x)

    threading.Thread(target=drain, daemon=True).start()
    try:
        ready = ""
        while not ready.startswith("sim: ready"):
            ready = lines.get(timeout=30)
        assert f"signing with key {KEY.fingerprint} (required)" in ready, ready
        rc = main(["fly", "--connect", f"udpin://127.0.0.1:{client}", "--lockstep",
                   "--mission", str(mission), "--log", str(fly_log), "--no-figure",
                   "--signing-key", str(key_file)])
        captured = capsys.readouterr()
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=30)
        assert sim.stderr is not None
        err = sim.stderr.read()
    assert rc == 0, captured.err
    assert "mission short_hop (rates, lockstep): completed" in captured.out
    assert f"signing with key {KEY.fingerprint}" in captured.err
    assert sim.returncode == 0, err
    hexkey = KEY.secret.hex()
    assert all(hexkey not in text for text in (captured.out, captured.err, err, *out_lines))
    assert not [x for x in out_lines if "Signing:" in x]  # nothing rejected
    # the tlog: every frame as it went over the wire, signed, and the reader reads them
    s = summarize_tlog(TlogReader(fly_log))
    assert s["by_type"]["SET_ATTITUDE_TARGET"] > 1000 and not s["skipped"]
    raw = fly_log.read_bytes()
    heads = [raw[r.offset + 8:r.offset + 11] for r in TlogReader(fly_log)]  # after the stamp
    assert len(heads) > 2000 and all(h[0] == 0xFD and h[2] & 1 for h in heads)
    summary = json.loads((fly_log.with_name("summary.json")).read_text())
    assert summary["mission_completed"] and summary["landed"]


def test_a_missing_or_malformed_key_file_is_a_one_line_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.key"
    bad.write_text("not a key at all\n")
    for argv in (["fly", "--mission", "hover", "--connect", "udpin://127.0.0.1:1",
                  "--log", str(tmp_path / "f.tlog"), "--signing-key", str(tmp_path / "none")],
                 ["sim", "--lockstep", "--no-gcs", "--api-port", "0",
                  "--signing-key", str(bad)]):
        rc = main(argv)
        err = capsys.readouterr().err
        assert rc == 2 and "signing key file" in err and "Traceback" not in err, err
        assert "not a key at all" not in err
        assert len(err.strip().splitlines()) == 1
