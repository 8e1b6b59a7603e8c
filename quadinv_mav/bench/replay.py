"""Log decoding throughput: this reader vs pymavlink's mavutil, same file, same run.

Keys: ``replay_msgs_per_s`` (every frame CRC-checked, the replay's message types decoded, as
``quadinv-mav replay`` reads), ``replay_all_decoded_msgs_per_s`` (every known message decoded),
``replay_crc_only_msgs_per_s``, ``pymavlink_msgs_per_s`` (``mavutil.mavlink_connection`` +
``recv_match``, MAVLink 2 dialect ardupilotmega, CRCs checked), ``replay_speedup`` (ratio of
medians), ``replay_file``, ``replay_messages``.

Codec (hot messages ODOMETRY and SET_ATTITUDE_TARGET, median of interleaved batches):
``codec_encode_us`` / ``pymavlink_pack_us`` (values -> frame) and ``codec_decode_us`` /
``pymavlink_parse_us`` (frame -> values, CRC checked) per message.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path
from typing import Any

_REPO = Path(__file__).resolve().parents[2]
_SHARED = Path(os.environ.get("QUADINV_SHARED_DATA") or _REPO.parent / "shared" / "data")
CANDIDATES = (
    _SHARED / "tlogs" / "px4_hexa_2022-06-02_drone_scripts.tlog",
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


def _codec_figures(quick: bool) -> dict[str, Any]:
    """Per-message encode/decode cost of the codec beside pymavlink's, same values."""
    from pymavlink.dialects.v20 import common as pm

    from quadinv_mav.mavlink.codec import Codec

    codec = Codec("common")
    odo = (123456789, 1, 1, 0.5, 1.5, -2.5, [1.0, 0.0, 0.0, 0.0], 0.1, 0.2, 0.3, 0.01, 0.02,
           0.03, [0.0] * 21, [0.0] * 21, 3, 2, 50)
    sat = (1000, 1, 1, 128, [1.0, 0.0, 0.0, 0.0], 0.1, 0.2, 0.3, 0.5)
    cases = ((331, odo, pm.MAVLink_odometry_message), (82, sat,
                                                        pm.MAVLink_set_attitude_target_message))
    mav = pm.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = pm.MAVLink(None)
    n = 2000 if quick else 20000
    res: dict[str, list[float]] = {"enc": [], "pack": [], "dec": [], "parse": []}
    for _ in range(3 if quick else 7):
        for msgid, values, cls in cases:
            t = time.perf_counter()
            for i in range(n):
                frame = codec.encode(msgid, values, seq=i)
            res["enc"].append((time.perf_counter() - t) / n)
            t = time.perf_counter()
            for _i in range(n):
                pframe = cls(*values).pack(mav)
            res["pack"].append((time.perf_counter() - t) / n)
            t = time.perf_counter()
            for _i in range(n):
                f = codec.parse_frame(frame)
                if f is not None and f.crc_ok:
                    codec.decode(f.msgid, f.payload)
            res["dec"].append((time.perf_counter() - t) / n)
            t = time.perf_counter()
            for _i in range(n):
                parser.parse_buffer(pframe)
            res["parse"].append((time.perf_counter() - t) / n)
    med = statistics.median
    return {
        "codec_encode_us": round(1e6 * med(res["enc"]), 2),
        "pymavlink_pack_us": round(1e6 * med(res["pack"]), 2),
        "codec_decode_us": round(1e6 * med(res["dec"]), 2),
        "pymavlink_parse_us": round(1e6 * med(res["parse"]), 2),
    }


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
        **_codec_figures(quick),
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
