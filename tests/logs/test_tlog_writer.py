"""The tlog writer: standard format, link ids, readable by pymavlink, survives a kill."""

from __future__ import annotations

import datetime as dt
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from quadinv_mav.errors import QuadinvError
from quadinv_mav.logs.tlog import LINK_OUTGOING, TlogWriter, default_tlog_path
from quadinv_mav.mavlink.codec import Codec, frame_length

T0_US = 1_765_000_000_000_000


def _heartbeat(codec: Codec, seq: int) -> bytes:
    return codec.encode(0, (2, 12, 129, 6 << 16, 4, 3), seq=seq)


def _read_pymavlink(path: Path) -> list:
    mlog = mavutil.mavlink_connection(str(path), robust_parsing=True)
    out = []
    while (m := mlog.recv_match(blocking=False)) is not None:
        out.append(m)
    return out


def test_records_are_big_endian_us_timestamps_with_link_id_then_the_frame(tmp_path):
    codec = Codec("common")
    frame = _heartbeat(codec, 5)
    path = tmp_path / "a.tlog"
    with TlogWriter(path) as log:
        log.write(frame, t_unix_us=T0_US + 7, link_id=0)
        log.write(frame, t_unix_us=T0_US + 7, link_id=LINK_OUTGOING)
    data = path.read_bytes()
    rec = 8 + len(frame)
    assert len(data) == 2 * rec
    assert int.from_bytes(data[:8], "big") == T0_US + 4  # low 2 bits replaced by link 0
    assert int.from_bytes(data[rec:rec + 8], "big") == T0_US + 7  # 4 | 3
    assert data[8:rec] == frame


def test_pymavlink_reads_what_we_write_with_times_and_links(tmp_path):
    codec = Codec("common")
    path = tmp_path / "b.tlog"
    with TlogWriter(path) as log:
        for i in range(20):
            log.write(_heartbeat(codec, i), t_unix_us=T0_US + i * 100_000, link_id=0)
            log.write(codec.encode(82, (i, 1, 1, 128, [1.0, 0, 0, 0], 0.1, -0.2, 0.3, 0.55),
                                   seq=i, sysid=1, compid=191),
                      t_unix_us=T0_US + i * 100_000 + 40, link_id=LINK_OUTGOING)
    msgs = _read_pymavlink(path)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "SET_ATTITUDE_TARGET"] * 20
    sat = [m for m in msgs if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert [m.time_boot_ms for m in sat] == list(range(20))
    assert all(m._link == 3 for m in sat) and all(m._link == 0 for m in msgs[::2])
    assert msgs[2]._timestamp == pytest.approx((T0_US + 100_000) * 1e-6, abs=1e-6)
    assert sat[0].thrust == pytest.approx(0.55)


@pytest.mark.io
def test_mavlogdump_prints_every_record(tmp_path):
    codec = Codec("common")
    path = tmp_path / "c.tlog"
    with TlogWriter(path) as log:
        for i in range(5):
            log.write(codec.encode(253, (6, f"hello {i}", 0, 0), seq=i), T0_US + i)
    dump = Path(sys.executable).parent / "mavlogdump.py"
    out = subprocess.run([sys.executable, str(dump), str(path)], capture_output=True, text=True,
                         env={**os.environ, "MAVLINK20": "1"}, timeout=60, check=True).stdout
    assert [line.split("text : ")[1].split(",")[0] for line in out.splitlines()
            if "STATUSTEXT" in line] == [f"hello {i}" for i in range(5)]


_KILLED_WRITER = """
import sys
from quadinv_mav.logs.tlog import TlogWriter
from quadinv_mav.mavlink.codec import Codec, frame_length
codec = Codec("common")
with TlogWriter(sys.argv[1]) as log:
    i = 0
    while True:
        log.write(codec.encode(2, (i, i % 1000), seq=i), t_unix_us=1765000000000000 + 4 * i)
        i += 1
"""


@pytest.mark.io
def test_a_killed_writer_leaves_only_complete_records(tmp_path):
    path = tmp_path / "killed.tlog"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(path)])
    try:
        deadline = time.monotonic() + 30
        while (not path.exists() or path.stat().st_size < 200_000) and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    data = path.read_bytes()
    assert len(data) >= 200_000
    # SYSTEM_TIME frames trim to different lengths; every record must still be whole
    msgs = _read_pymavlink(path)
    assert msgs and all(m.get_type() == "SYSTEM_TIME" for m in msgs)
    assert [m.time_unix_usec for m in msgs] == list(range(len(msgs)))
    p = n = 0
    while p < len(data):  # whole records end exactly at the end of the file
        p += 8 + (frame_length(data, p + 8) or len(data))
        n += 1
    assert p == len(data) and n == len(msgs)


def test_default_path_numbers_flights_per_day(tmp_path):
    now = dt.datetime(2026, 12, 13, 10, 0)
    first = default_tlog_path(tmp_path, now)
    second = default_tlog_path(tmp_path, now)
    assert first == tmp_path / "2026-12-13" / "flight1" / "flight.tlog"
    assert second == tmp_path / "2026-12-13" / "flight2" / "flight.tlog"
    assert first.parent.is_dir() and second.parent.is_dir()


def test_writing_a_partial_frame_or_after_close_is_a_clear_error(tmp_path):
    codec = Codec("common")
    log = TlogWriter(tmp_path / "d.tlog")
    with pytest.raises(QuadinvError, match="not one complete MAVLink frame"):
        log.write(_heartbeat(codec, 0)[:-1])
    with pytest.raises(QuadinvError, match=r"link_id must be 0\.\.3"):
        log.write(_heartbeat(codec, 0), link_id=4)
    log.close()
    with pytest.raises(QuadinvError, match="is closed"):
        log.write(_heartbeat(codec, 0))
    with pytest.raises(QuadinvError, match="cannot open tlog"):
        TlogWriter(tmp_path / "d.tlog" / "sub" / "x.tlog")


def test_direction_tap_marks_the_recorders_own_frames_as_sent(tmp_path):
    from quadinv_mav.logs.tlog import direction_tap

    codec = Codec("common")
    hb = _heartbeat(codec, 1)
    for sent_by, links in (("out", [3, 0]), ("in", [0, 3])):
        path = tmp_path / f"{sent_by}.tlog"
        with TlogWriter(path) as log:
            tap = direction_tap(log, sent_by_recorder=sent_by)
            tap("out", hb)
            tap("in", hb)
        assert [m._link for m in _read_pymavlink(path)] == links


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs Linux /dev/full")
def test_a_full_disk_stops_the_recording_with_one_error_and_never_raises_into_the_flight(
        caplog):
    from quadinv_mav.logs.tlog import direction_tap

    codec = Codec("common")
    log = TlogWriter("/dev/full")  # every write: ENOSPC
    tap = direction_tap(log)
    with caplog.at_level("ERROR", logger="quadinv_mav.logs.tlog"):
        for i in range(5):  # as a link's tap would, in and out
            tap("out" if i % 2 else "in", _heartbeat(codec, i))
    assert log.records == 0 and log.closed and "No space left" in (log.error or "")
    errors = [r for r in caplog.records if r.levelname == "ERROR"]
    assert len(errors) == 1 and "recording stopped" in errors[0].getMessage()
    log.close()  # closing a stopped writer is fine; misuse still raises
    with pytest.raises(QuadinvError, match="not one complete MAVLink frame"):
        log.write(b"\xfd\x01")
