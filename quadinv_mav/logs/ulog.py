"""PX4 ULog (.ulg) summary through pyulog, with the same keys as the tlog summary.

``messages`` counts logged samples over all topics; ``by_type`` is per topic (``name`` or
``name.N`` for multi-instance N > 0). pyulog does not report skipped bytes: ``skipped`` has
``truncated`` (the bytes of an incomplete last message: a file cut short, which pyulog reads
silently up to there; found by walking the message framing) and ``corrupt: 1`` when pyulog
flags file corruption; logger dropouts are in ``gaps``.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from quadinv_mav.errors import LogFormatError

log = logging.getLogger(__name__)

# PX4 vehicle_status.nav_state (uORB vehicle_status.msg)
NAV_STATES = {0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO_MISSION", 4: "AUTO_LOITER",
              5: "AUTO_RTL", 10: "ACRO", 12: "DESCEND", 13: "TERMINATION", 14: "OFFBOARD",
              15: "STAB", 17: "AUTO_TAKEOFF", 18: "AUTO_LAND", 19: "AUTO_FOLLOW_TARGET",
              20: "AUTO_PRECLAND", 21: "ORBIT", 22: "AUTO_VTOL_TAKEOFF"}


def _release(v: int) -> str:
    kinds = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "release"}
    return f"{v >> 24 & 0xFF}.{v >> 16 & 0xFF}.{v >> 8 & 0xFF} {kinds.get(v & 0xFF, v & 0xFF)}"


class _ProgressFile:
    """A binary file that reports how far it has been read: ``progress(done, total)`` (bytes)
    on every read (pyulog reads a ULog through one call, in small pieces)."""

    def __init__(self, f: Any, total: int, progress: Callable[[int, int], None]) -> None:
        self._f = f
        self._total = total
        self._progress = progress

    def read(self, n: int = -1) -> bytes:
        data: bytes = self._f.read(n)
        self._progress(self._f.tell(), self._total)
        return data

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


def open_ulog(path: str | Path, progress: Callable[[int, int], None] | None = None) -> Any:
    """``pyulog.ULog(path)``; its stdout warnings go to logging, its errors become one
    LogFormatError line. ``progress(done_bytes, total_bytes)`` follows the parse."""
    from pyulog import ULog

    captured = io.StringIO()
    try:
        with contextlib.redirect_stdout(captured), open(path, "rb") as f:
            src: Any = f if progress is None else _ProgressFile(
                f, os.fstat(f.fileno()).st_size, progress)
            ulog = ULog(src)
    except OSError as exc:
        raise LogFormatError(f"cannot read ULog {path}: {exc.strerror or exc}") from None
    except Exception as exc:  # pyulog raises bare exceptions on corrupt files
        raise LogFormatError(f"cannot read ULog {path}: {exc}") from None
    finally:
        for line in captured.getvalue().splitlines():
            if line.strip():
                log.warning("pyulog: %s", line.strip())
    return ulog


def _identity(params: dict[str, Any]) -> dict[str, Any]:
    """sysid / compid / autopilot / type as the tlog summary has them, from the PX4 parameters
    MAV_SYS_ID, MAV_COMP_ID and MAV_TYPE (names of pymavlink's MAV_TYPE enum)."""
    from pymavlink.dialects.v20 import common

    out: dict[str, Any] = {"autopilot": "PX4"}
    for key, name in (("sysid", "MAV_SYS_ID"), ("compid", "MAV_COMP_ID")):
        if name in params:
            out[key] = int(params[name])
    if "MAV_TYPE" in params:
        entry = common.enums["MAV_TYPE"].get(int(params["MAV_TYPE"]))
        out["type"] = (entry.name.removeprefix("MAV_TYPE_") if entry is not None
                       else str(int(params["MAV_TYPE"])))
    return out


def truncated_tail(data: bytes, appended_offsets: list[int]) -> int:
    """Bytes of an incomplete last ULog message: walk the ``[u16 size][u8 type][payload]``
    framing from the 16-byte file header, up to each appended-data offset in turn as pyulog
    does (it reads each section up to the next offset, then seeks there)."""
    n = len(data)
    p = 16
    for seg_end in [*sorted(o for o in appended_offsets if 16 < o < n), n]:
        while n - p >= 3 and p + 3 + (data[p] | data[p + 1] << 8) <= seg_end:
            p += 3 + (data[p] | data[p + 1] << 8)
        if seg_end < n:
            p = seg_end
    return max(n - p, 0)


def summarize_ulog(path: str | Path,
                   progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    ulog = open_ulog(path, progress)
    appended = [int(o) for o in getattr(ulog, "_appended_offsets", None) or []]
    try:
        truncated = truncated_tail(Path(path).read_bytes(), appended)
    except OSError as exc:
        raise LogFormatError(f"cannot read ULog {path}: {exc}") from None
    skipped: dict[str, int] = {"truncated": truncated} if truncated else {}
    if ulog.file_corruption:
        skipped["corrupt"] = 1
    t0 = ulog.start_timestamp
    by_type: dict[str, int] = {}
    rates: dict[str, float | None] = {}
    for d in ulog.data_list:
        name = d.name if d.multi_id == 0 else f"{d.name}.{d.multi_id}"
        ts = np.asarray(d.data["timestamp"], dtype=float)
        by_type[name] = len(ts)
        span = (ts[-1] - ts[0]) / 1e6 if len(ts) > 1 else 0.0
        rates[name] = round((len(ts) - 1) / span, 2) if span > 0 else None
    info = ulog.msg_info_dict
    timeline: list[dict[str, Any]] = []
    vs = [d for d in ulog.data_list if d.name == "vehicle_status" and d.multi_id == 0]
    if vs:
        d = vs[0]
        prev = None
        for t, arm, nav in zip(d.data["timestamp"], d.data["arming_state"], d.data["nav_state"],
                               strict=True):
            cur = (int(arm) == 2, NAV_STATES.get(int(nav), f"nav_state {int(nav)}"))
            if cur != prev:
                timeline.append({"t_s": round((int(t) - t0) / 1e6, 3), "armed": cur[0],
                                 "mode": cur[1]})
                prev = cur
    release = info.get("ver_sw_release")
    return {
        "file": str(path),
        "format": "ulog",
        "bytes": Path(path).stat().st_size,
        "messages": sum(by_type.values()),
        "by_type": dict(sorted(by_type.items(), key=lambda kv: -kv[1])),
        "rates_hz": rates,
        "skipped": skipped,
        "duration_s": round((ulog.last_timestamp - t0) / 1e6, 3),
        "vehicles": [{**_identity(ulog.initial_parameters),
                      "sys_name": info.get("sys_name"), "hardware": info.get("ver_hw"),
                      "firmware": _release(int(release)) if release is not None else None,
                      "git": info.get("ver_sw"), "autostart": ulog.initial_parameters.get(
                          "SYS_AUTOSTART")}],
        "timeline": timeline,
        "gaps": [{"t_s": round((int(t) - t0) / 1e6, 3), "length_s": round(int(ms) / 1e3, 3)}
                 for t, ms in ((x.timestamp, x.duration) for x in ulog.dropouts)],
        "appended_offsets": appended,
    }
