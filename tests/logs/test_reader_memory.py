"""Bounded memory: the tlog and ULog readers stream, so a 2 GB file is read in well under
300 MB resident (peak RSS of the child process: ``ru_maxrss`` from ``os.wait4``), under the
2 GB address-space limit of the report that found ``TlogReader`` loading whole files
(``ulimit -v 2000000``), and a file that is not a log is refused in one line after reading a
few MiB of it (the child's ``rchar``, bytes read).

The 2 GB files are sparse (a real log, then a hole of 2 GiB that reads as zeros, then for the
tlog the log again), so they cost no disk; the readers still read every byte of them.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.logs.conftest import LOCAL_DATA

GIB2 = 2 << 30
RSS_LIMIT_KB = 300 * 1024
ADDRESS_SPACE = 2_000_000 * 1024

_CHILD = """
import json, sys
from quadinv_mav.cli.main import main
rc = main(sys.argv[1:])
io = dict(line.split(": ") for line in open("/proc/self/io").read().splitlines())
print("CHILD " + json.dumps({"rc": rc, "rchar": int(io["rchar"])}), file=sys.stderr)
"""


def _replay(tmp: Path, *args: str | Path) -> dict[str, Any]:
    """``quadinv-mav replay ARGS`` in a child under the address-space limit: its exit code,
    stdout, stderr lines, peak RSS (kB) and bytes read."""
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))

    out_path, err_path = tmp / "child.out", tmp / "child.err"
    with open(out_path, "w") as out, open(err_path, "w") as err:
        proc = subprocess.Popen([sys.executable, "-c", _CHILD, "replay", *map(str, args)],
                                stdout=out, stderr=err, preexec_fn=limit)
    _pid, status, usage = os.wait4(proc.pid, 0)  # the child's own rusage
    proc.returncode = os.waitstatus_to_exitcode(status)
    lines = err_path.read_text().splitlines()
    assert proc.returncode == 0, lines[-5:]  # the child ran to its report
    report = json.loads(next(x for x in lines if x.startswith("CHILD "))[6:])
    return {"rc": report["rc"], "out": out_path.read_text(),
            "err": [x for x in lines if not x.startswith("CHILD ")],
            "maxrss_kb": usage.ru_maxrss, "rchar": report["rchar"]}


def _sparse(path: Path, head: bytes, hole: int, tail: bytes = b"") -> Path:
    with open(path, "wb") as f:
        f.write(head)
        f.seek(hole, os.SEEK_CUR)
        f.write(tail)
        f.truncate(len(head) + hole + len(tail))
    return path


def test_a_2_gb_tlog_is_read_in_bounded_memory_with_every_record_found(tmp_path):
    src = LOCAL_DATA / "ac_quad_2013-10-13_165851_mavlink-log.tlog"
    small = _replay(tmp_path, src, "--json")
    assert small["rc"] == 0
    one = json.loads(small["out"])
    data = src.read_bytes()
    big = _sparse(tmp_path / "big.tlog", data, GIB2, data)
    res = _replay(tmp_path, big, "--json")
    assert res["rc"] == 0 and res["err"] == []
    s = json.loads(res["out"])
    assert s["bytes"] == 2 * len(data) + GIB2
    assert s["messages"] == 2 * one["messages"] == 2 * 16187
    assert s["by_type"] == {k: 2 * v for k, v in one["by_type"].items()}
    assert s["skipped"] == {"zero_fill": GIB2}  # the hole, every byte accounted
    # the second copy starts over: one jump back, at its first record, over the log's span
    [jump] = s["time_jumps_back"]
    assert jump["offset"] == len(data) + GIB2
    assert jump["back_s"] == pytest.approx(one["first_to_last_s"], abs=2e-3)
    assert res["rchar"] >= GIB2  # it did read the whole file ...
    assert res["maxrss_kb"] < RSS_LIMIT_KB, res["maxrss_kb"]  # ... in bounded memory
    assert res["maxrss_kb"] < small["maxrss_kb"] + 64 * 1024  # the chunks, not the file


def test_a_2_gb_file_that_is_not_a_tlog_is_refused_at_once_in_one_line(tmp_path):
    big = _sparse(tmp_path / "zeros.tlog", b"", GIB2)
    res = _replay(tmp_path, big)
    assert res["rc"] == 2 and res["out"] == "" and len(res["err"]) == 1
    assert res["err"][0] == (
        f"quadinv-mav replay: error: {big} is not a tlog: no MAVLink record (8-byte time + a "
        "frame with a good CRC) in its first 1 MiB (a raw MAVLink stream without timestamps "
        "or a DataFlash .bin looks like this)")
    assert res["rchar"] < 64 << 20 and res["maxrss_kb"] < RSS_LIMIT_KB


def test_a_2_gb_ulog_is_read_in_bounded_memory_with_the_same_summary(tmp_path):
    src = LOCAL_DATA / "px4_sitl_quad_events_pyulog.ulg"
    one = json.loads(_replay(tmp_path, src, "--json")["out"])
    big = _sparse(tmp_path / "big.ulg", src.read_bytes(), GIB2)
    res = _replay(tmp_path, big, "--json")
    assert res["rc"] == 0
    s = json.loads(res["out"])
    same = ("messages", "by_type", "rates_hz", "duration_s", "vehicles", "timeline", "gaps")
    assert {k: s[k] for k in same} == {k: one[k] for k in same}
    # pyulog steps into the zeros and flags the file; the zeros read as empty 3-byte headers,
    # so what is left after the last whole one is 1 or 2 bytes
    assert s["skipped"] in ({"truncated": 1, "corrupt": 1}, {"truncated": 2, "corrupt": 1})
    assert one["skipped"] == {}
    assert res["rchar"] >= GIB2 and res["maxrss_kb"] < RSS_LIMIT_KB, res["maxrss_kb"]


def test_a_2_gb_file_that_is_not_a_ulog_is_refused_at_once_in_one_line(tmp_path):
    big = _sparse(tmp_path / "zeros.ulg", b"", GIB2)
    res = _replay(tmp_path, big)
    assert res["rc"] == 2 and res["out"] == "" and res["err"] == [
        f"quadinv-mav replay: error: cannot read ULog {big}: Invalid file format (Failed to "
        "parse header)"]
    assert res["rchar"] < 64 << 20 and res["maxrss_kb"] < RSS_LIMIT_KB
