"""Log decoding throughput: this reader vs pymavlink's mavutil, same file, same run.

Keys: ``replay_msgs_per_s`` (every frame CRC-checked, the replay's message types decoded, as
``quadinv-mav replay`` reads), ``replay_all_decoded_msgs_per_s`` (every known message decoded),
``replay_crc_only_msgs_per_s``, ``pymavlink_msgs_per_s`` (``mavutil.mavlink_connection`` +
``recv_match``, MAVLink 2 dialect ardupilotmega, CRCs checked), ``replay_speedup`` (ratio of
medians), ``replay_file``, ``replay_messages``.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path
from typing import Any

_REPO = Path(__file__).resolve().parents[2]
CANDIDATES = (
    _REPO.parent / "shared" / "data" / "tlogs" / "px4_hexa_2022-06-02_drone_scripts.tlog",
    _REPO / "tests" / "data" / "ac_quad_2013-10-13_165851_mavlink-log.tlog",
)


def _pymavlink_rate(path: Path) -> tuple[float, int]:
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    mavutil.set_dialect("ardupilotmega")
    t = time.perf_counter()
    mlog = mavutil.mavlink_connection(str(path), robust_parsing=True)
    n = 0
    while mlog.recv_match(blocking=False) is not None:
        n += 1
    dt = time.perf_counter() - t
    mlog.close()
    return n / dt, n


def _reader_rate(data: bytes, codec: Any, decode: Any) -> tuple[float, int]:
    from quadinv_mav.logs.tlog_reader import TlogReader

    t = time.perf_counter()
    reader = TlogReader(data, codec=codec, decode=decode)
    n = 0
    for _ in reader.records():
        n += 1
    return n / (time.perf_counter() - t), n


def run(quick: bool) -> dict[str, Any]:
    from quadinv_mav.logs.summary import replay_msgids
    from quadinv_mav.logs.tlog_reader import TlogReader
    from quadinv_mav.mavlink.codec import Codec

    path = next((p for p in CANDIDATES if p.is_file()), None)
    if path is None:
        return {"replay_msgs_per_s": None, "replay_error": "no tlog to benchmark"}
    data = path.read_bytes()
    codec = Codec("all")
    wanted = replay_msgids(codec)
    list(TlogReader(data, codec=codec, decode="all").records())  # compile every spec once
    reps = 1 if quick else 5
    ours: list[float] = []
    full: list[float] = []
    crc_only: list[float] = []
    theirs: list[float] = []
    n_ours = n_theirs = 0
    for _ in range(reps):  # interleaved so that machine noise hits both alike
        r, n_theirs = _pymavlink_rate(path)
        theirs.append(r)
        r, n_ours = _reader_rate(data, codec, wanted)
        ours.append(r)
        full.append(_reader_rate(data, codec, "all")[0])
        crc_only.append(_reader_rate(data, codec, None)[0])
    med = statistics.median
    return {
        "replay_msgs_per_s": round(med(ours)),
        "replay_all_decoded_msgs_per_s": round(med(full)),
        "replay_crc_only_msgs_per_s": round(med(crc_only)),
        "pymavlink_msgs_per_s": round(med(theirs)),
        "replay_speedup": round(med(ours) / med(theirs), 2),
        "replay_all_decoded_speedup": round(med(full) / med(theirs), 2),
        "replay_file": path.name,
        "replay_messages": n_ours,
        "pymavlink_messages": n_theirs,
        "replay_reps": reps,
    }
