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
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from quadinv_mav.errors import LogFormatError

log = logging.getLogger(__name__)

_TAIL_CHUNK = 1 << 20
_ZEROS = bytes(_TAIL_CHUNK)


def _leading_zeros(b: bytes) -> int:
    """How many bytes ``b`` starts with are zero (a whole chunk compared at memcmp speed)."""
    if b == (_ZEROS if len(b) == _TAIL_CHUNK else _ZEROS[:len(b)]):
        return len(b)
    return len(b) - len(b.lstrip(b"\0"))

# PX4 vehicle_status.nav_state (uORB vehicle_status.msg)
NAV_STATES = {0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO_MISSION", 4: "AUTO_LOITER",
              5: "AUTO_RTL", 10: "ACRO", 12: "DESCEND", 13: "TERMINATION", 14: "OFFBOARD",
              15: "STAB", 17: "AUTO_TAKEOFF", 18: "AUTO_LAND", 19: "AUTO_FOLLOW_TARGET",
              20: "AUTO_PRECLAND", 21: "ORBIT", 22: "AUTO_VTOL_TAKEOFF"}


def _int(v: Any) -> int | None:
    """An integer info or parameter value; None for anything else (a damaged log can give an
    info message any type: bytes, a NaN float)."""
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        return None
    return int(v) if math.isfinite(v) else None


def _text(v: Any) -> str | None:
    """A string info value as text (a damaged log can log it as bytes, a number, an array)."""
    if v is None or isinstance(v, str):
        return v
    if isinstance(v, bytes | bytearray):
        return bytes(v).decode("utf-8", "replace")
    return repr(v)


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


def open_ulog(path: str | Path, progress: Callable[[int, int], None] | None = None, *,
              topics: list[str] | None = None, count_others: bool = False) -> Any:
    """``pyulog.ULog(path)``; its stdout warnings go to logging, its errors become one
    LogFormatError line. ``progress(done_bytes, total_bytes)`` follows the parse.

    ``topics``: load only these topics' samples (pyulog's ``message_name_filter_list``). With
    ``count_others`` the other topics are not dropped but counted (:class:`_CountingULog`:
    ``ulog.counted``), so that memory does not grow with the log."""
    captured = io.StringIO()
    try:
        with contextlib.redirect_stdout(captured), open(path, "rb") as f:
            src: Any = f if progress is None else _ProgressFile(
                f, os.fstat(f.fileno()).st_size, progress)
            ulog = _ulog_class()(src, topics, count_others)
    except OSError as exc:
        raise LogFormatError(f"cannot read ULog {path}: {exc.strerror or exc}") from None
    except MemoryError:
        raise LogFormatError(f"cannot read ULog {path}: out of memory") from None
    except Exception as exc:  # pyulog raises bare exceptions on corrupt files
        raise LogFormatError(f"cannot read ULog {path}: {exc}") from None
    finally:
        for line in captured.getvalue().splitlines():
            if line.strip():
                log.warning("pyulog: %s", line.strip())
    return ulog


class _Count:
    """Stands in for a pyulog subscription's sample buffer (``buffer += sample``): counts the
    samples and keeps the first and last timestamp instead of the bytes."""

    __slots__ = ("first", "last", "n", "size", "t_off")

    def __init__(self, t_off: int, size: int) -> None:
        self.n = self.first = self.last = 0
        self.t_off, self.size = t_off, size

    def __iadd__(self, sample: bytes) -> _Count:
        t = int.from_bytes(sample[self.t_off:self.t_off + 8], "little")
        if not self.n:
            self.first = t
        self.last = t
        self.n += 1
        return self

    def __len__(self) -> int:
        return self.n * self.size


class _ShortReads:
    """A binary file that remembers whether its last read came up short (the end)."""

    def __init__(self, f: Any) -> None:
        self._f = f
        self.short = False

    def read(self, n: int = -1) -> bytes:
        data: bytes = self._f.read(n)
        self.short = 0 <= n != len(data)
        return data

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


_ULOG: Any = None


def _ulog_class() -> Any:
    """pyulog's ``ULog`` with these changes (its results on every log it can read unchanged):

    * **no endless loop on a message cut by the end of the file in the definitions**: pyulog
      seeks back by the size the header claims, before the message, and reads it again for
      ever; here the walk ends there.
    * **zero runs skipped at once.** pyulog steps through a corrupt stretch one byte at a time
      (``_check_packet_corruption``, then ``seek(-2, 1)``), about 3 us a byte: a zero-filled
      block of 1 GB took an hour. Every position in a run of zeros reads the header
      (size 0, type 0), which pyulog only steps over, so here the file is positioned at the
      last such position at once (the sync search pyulog then runs finds no sync in zeros).
    * **counting** (``count_others``): the samples of the topics given are kept, the others
      only counted: ``counted`` lists ``(name, multi_id, samples, first_timestamp,
      last_timestamp)`` of every data set pyulog would have made, in ``data_list``'s order.
      pyulog accumulates each subscription's samples in ``sub.buffer`` and turns the non-empty
      buffers into ``data_list`` when a section ends (``_read_file_data``: ``popitem`` until
      the subscriptions are empty, then sorted by name and multi id). Here the buffer of a
      counted topic is a :class:`_Count` and the subscriptions dict notes each one as it is
      popped, so the counts are those of pyulog's own walk (its corruption handling, appended
      sections, re-used message ids). Checked against a full parse on every shared ULog
      (tests/logs/test_ulog.py).
    """
    global _ULOG
    if _ULOG is not None:
        return _ULOG
    from pyulog import ULog

    class _Subscriptions(dict[int, Any]):
        def __init__(self, owner: Any) -> None:
            super().__init__()
            self._owner = owner

        def __setitem__(self, msg_id: int, sub: Any) -> None:
            if self._owner.count_others and sub.message_name not in self._owner.keep_topics:
                sub.buffer = _Count(sub.timestamp_offset, sub.dtype.itemsize)
            super().__setitem__(msg_id, sub)

        def popitem(self) -> tuple[int, Any]:
            msg_id, sub = super().popitem()
            buf = sub.buffer
            if len(buf):
                if isinstance(buf, _Count):
                    entry = (sub.message_name, sub.multi_id, buf.n, buf.first, buf.last)
                    sub.buffer = b""  # pyulog makes no data set of it
                else:
                    n = len(buf) // sub.dtype.itemsize
                    t = sub.timestamp_offset
                    last = (n - 1) * sub.dtype.itemsize + t
                    entry = (sub.message_name, sub.multi_id, n,
                             int.from_bytes(buf[t:t + 8], "little"),
                             int.from_bytes(buf[last:last + 8], "little"))
                self._owner.counted.append(entry)
            return msg_id, sub

    class QuadinvULog(ULog):
        def __init__(self, log_file: Any, topics: list[str] | None,
                     count_others: bool) -> None:
            self.count_others = count_others
            self.keep_topics = frozenset(topics or ())
            self.counted: list[tuple[str, int, int, int, int]] = []
            super().__init__(log_file, None if count_others else topics)

        def _load_file(self, *args: Any, **kwargs: Any) -> None:
            self._subscriptions = _Subscriptions(self)
            super()._load_file(*args, **kwargs)

        def _read_file_data(self, *args: Any, **kwargs: Any) -> None:
            super()._read_file_data(*args, **kwargs)
            self.counted.sort(key=lambda e: (e[0], e[1]))  # as pyulog sorts data_list

        def _read_file_definitions(self) -> None:
            attrs = self.__dict__  # pyulog's _file_handle, wrapped for the definitions only
            raw = attrs["_file_handle"]
            attrs["_file_handle"] = _ShortReads(raw)
            try:
                super()._read_file_definitions()
            finally:
                attrs["_file_handle"] = raw

        def _check_packet_corruption(self, header: Any) -> bool:
            corrupt: bool = super()._check_packet_corruption(header)
            f = self._file_handle
            if corrupt and isinstance(f, _ShortReads) and f.short:
                # pyulog's definitions walk seeks back by the claimed size even when the read
                # came up short at the end of the file: back before the message, for ever (a
                # 465-byte file hung it). There is nothing after a short read: stay at the end
                # (pyulog's seek(-2 - size, 1) lands there and its next read finds nothing).
                f.seek(f.tell() + 2 + header.msg_size)
                return corrupt
            if corrupt and header.msg_type == 0 and header.msg_size == 0:
                # at p + 3 after a zero header at p; pyulog seeks back 2 (to p + 1) next
                f = self._file_handle
                p = f.tell() - 3
                q = p + 3  # bytes p .. q - 1 are zeros
                while True:
                    chunk = f.read(_TAIL_CHUNK)
                    z = _leading_zeros(chunk)
                    q += z
                    if z < len(chunk) or not chunk:
                        break
                # the last zero header starts at q - 3 (its successors reach data)
                f.seek(max(q - 3, p) + 1 + 2)
            return corrupt

    _ULOG = QuadinvULog
    return QuadinvULog


def _identity(params: dict[str, Any]) -> dict[str, Any]:
    """sysid / compid / autopilot / type as the tlog summary has them, from the PX4 parameters
    MAV_SYS_ID, MAV_COMP_ID and MAV_TYPE (names of pymavlink's MAV_TYPE enum); a value that is
    not a finite number is left out."""
    from pymavlink.dialects.v20 import common

    out: dict[str, Any] = {"autopilot": "PX4"}
    for key, name in (("sysid", "MAV_SYS_ID"), ("compid", "MAV_COMP_ID")):
        if (v := _int(params.get(name))) is not None:
            out[key] = v
    if (t := _int(params.get("MAV_TYPE"))) is not None:
        entry = common.enums["MAV_TYPE"].get(t)
        out["type"] = entry.name.removeprefix("MAV_TYPE_") if entry is not None else str(t)
    return out


def truncated_tail(data: bytes | BinaryIO, appended_offsets: list[int]) -> int:
    """Bytes of an incomplete last ULog message: walk the ``[u16 size][u8 type][payload]``
    framing from the 16-byte file header, up to each appended-data offset in turn as pyulog
    does (it reads each section up to the next offset, then seeks there). ``data``: the bytes,
    or a binary file read in chunks (only the message headers are looked at; a run of zeros,
    3-byte empty headers one after the other, is crossed in one step)."""
    if isinstance(data, bytes | bytearray):
        data = io.BytesIO(data)
    f = data
    n = f.seek(0, os.SEEK_END)
    buf, b0 = b"", 0  # buf holds the file's bytes from offset b0

    def at(p: int, need: int) -> int:
        """Position of ``p`` in ``buf``, reading so that ``need`` bytes from it are there."""
        nonlocal buf, b0
        if p < b0 or p + need > b0 + len(buf):
            f.seek(p)
            buf, b0 = f.read(max(_TAIL_CHUNK, need)), p
        return p - b0

    def zeros_end(p: int) -> int:
        """The first non-zero byte at or after ``p`` (or the end)."""
        while p < n:
            i = at(p, 1)
            rest = buf[i:] if i else buf
            z = _leading_zeros(rest)
            p += z
            if z < len(rest):
                break
        return p

    p = 16
    for seg_end in [*sorted(o for o in appended_offsets if 16 < o < n), n]:
        while n - p >= 3:
            i = at(p, 2)
            size = buf[i] | buf[i + 1] << 8
            if p + 3 + size > seg_end:
                break
            if size:
                p += 3 + size
                continue
            # empty headers: the walk steps 3 bytes while both size bytes are zero
            q = zeros_end(p)
            p += 3 * (min(q - 2 - p, n - 3 - p, seg_end - 3 - p) // 3 + 1)
        if seg_end < n:
            p = seg_end
    return max(n - p, 0)


def summarize_ulog(path: str | Path,
                   progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """The summary; pyulog keeps the samples of ``vehicle_status`` only (the timeline) and
    counts the other topics' (memory does not grow with the log)."""
    ulog = open_ulog(path, progress, topics=["vehicle_status"], count_others=True)
    appended = [int(o) for o in getattr(ulog, "_appended_offsets", None) or []]
    try:
        with open(path, "rb") as f:
            truncated = truncated_tail(f, appended)
    except OSError as exc:
        raise LogFormatError(f"cannot read ULog {path}: {exc}") from None
    skipped: dict[str, int] = {"truncated": truncated} if truncated else {}
    if ulog.file_corruption:
        skipped["corrupt"] = 1
    t0 = ulog.start_timestamp
    by_type: dict[str, int] = {}
    rates: dict[str, float | None] = {}
    for topic, multi_id, samples, first, last in ulog.counted:
        name = topic if multi_id == 0 else f"{topic}.{multi_id}"
        by_type[name] = samples
        # numpy floats as before (numpy's round differs from Python's in the last digit)
        span = (np.float64(last) - np.float64(first)) / 1e6 if samples > 1 else 0.0
        rates[name] = round((samples - 1) / span, 2) if span > 0 else None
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
                      "sys_name": _text(info.get("sys_name")),
                      "hardware": _text(info.get("ver_hw")),
                      "firmware": _release(r) if (r := _int(release)) is not None else (
                          None if release is None else repr(release)),
                      "git": _text(info.get("ver_sw")), "autostart": ulog.initial_parameters.get(
                          "SYS_AUTOSTART")}],
        "timeline": timeline,
        "gaps": [{"t_s": round((int(t) - t0) / 1e6, 3), "length_s": round(int(ms) / 1e3, 3)}
                 for t, ms in ((x.timestamp, x.duration) for x in ulog.dropouts)],
        "appended_offsets": appended,
    }
