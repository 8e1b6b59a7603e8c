"""The .tlog writer: records of an 8-byte big-endian UNIX time in microseconds, then one raw
MAVLink frame, as MAVProxy and QGroundControl write them (pymavlink's ``mavlogdump.py`` and
MAVExplorer read them).

The low 2 bits of the timestamp carry a link id, as MAVProxy does: the id of the link a frame
came in on (0 for the first/only vehicle link), and 3 for frames we sent (MAVProxy's
``master_send_callback``). pymavlink exposes it as ``msg._link``.

Each record goes to the file in one unbuffered ``write`` so that a killed process leaves a log
readable up to its last complete record (survives a crash of the process, not of the machine).
"""

from __future__ import annotations

import datetime as _dt
import logging
import os
import struct
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType

from quadinv_mav.errors import LogFormatError, QuadinvError
from quadinv_mav.mavlink.codec import frame_length

log = logging.getLogger(__name__)

LINK_VEHICLE = 0
"""Link id of frames received from the (first) vehicle link."""
LINK_OUTGOING = 3
"""Link id of frames we sent (MAVProxy's convention)."""

_TS = struct.Struct(">Q")


class TlogError(QuadinvError):
    """The tlog cannot be written (path, closed writer, not a MAVLink frame)."""


def default_tlog_path(root: str | Path = "logs", now: _dt.datetime | None = None) -> Path:
    """Create and return ``root/YYYY-MM-DD/flightN/flight.tlog`` with the next free N (from 1).

    The flight directory is created here (atomically, so two processes get different N).
    """
    day = Path(root) / (now or _dt.datetime.now()).strftime("%Y-%m-%d")
    try:
        day.mkdir(parents=True, exist_ok=True)
        taken = [int(p.name[6:]) for p in day.glob("flight*") if p.name[6:].isdigit()]
        n = max(taken, default=0) + 1
        while True:
            try:
                (day / f"flight{n}").mkdir()
                break
            except FileExistsError:
                n += 1
    except OSError as exc:
        raise TlogError(f"cannot create a flight log directory under {day}: {exc}") from None
    return day / f"flight{n}" / "flight.tlog"


class TlogWriter:
    """Append-only tlog writer; a (sync or async) context manager.

    ``write(frame, t_unix_us=None, link_id=0)``: ``frame`` is one complete MAVLink 1/2 frame;
    ``t_unix_us`` defaults to ``time.time_ns() // 1000``; ``link_id`` (0-3) replaces the low 2
    bits of the timestamp.
    """

    def __init__(self, path: str | Path, *, append: bool = False) -> None:
        self.path = Path(path)
        self.records = 0
        self.error: str | None = None
        """Why recording stopped early (an I/O error), else None."""
        self._stopped = False
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd: int | None = os.open(
                self.path, os.O_WRONLY | os.O_CREAT | (os.O_APPEND if append else os.O_TRUNC),
                0o644)
        except OSError as exc:
            raise TlogError(f"cannot open tlog {self.path} for writing: {exc}") from None

    def write(self, frame: bytes, t_unix_us: int | None = None, link_id: int = 0) -> None:
        """Append one record (written whole, unbuffered).

        An I/O error (disk full, device gone) does not raise: it is logged once, ``error``
        says what happened, and the writer stops recording (later writes are ignored), so
        that a tap in a flying link never breaks the flight. Misuse (a partial frame, a bad
        link id, writing after ``close()``) raises."""
        if frame_length(frame) != len(frame):
            raise LogFormatError(
                f"not one complete MAVLink frame ({len(frame)} bytes, starts "
                f"{bytes(frame[:3]).hex()}): tlog {self.path} records whole frames only")
        if not 0 <= link_id <= 3:
            raise TlogError(f"link_id must be 0..3, got {link_id}")
        fd = self._fd
        if fd is None:
            if self._stopped:
                return
            raise TlogError(f"tlog {self.path} is closed")
        if t_unix_us is None:
            t_unix_us = time.time_ns() // 1000
        record = _TS.pack((t_unix_us & ~3) | link_id) + frame
        try:
            n = os.write(fd, record)
            while n < len(record):  # regular files write whole; be safe on odd filesystems
                n += os.write(fd, record[n:])
        except OSError as exc:
            # A recorder runs inside a flight (the link's frame tap): a full disk must not
            # take the telemetry or the setpoints with it. Stop recording, say so once.
            self.error = f"cannot write tlog {self.path}: {exc}"
            log.error("%s; recording stopped after %d records, the flight goes on",
                      self.error, self.records)
            self.close()
            self._stopped = True
            return
        self.records += 1

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    @property
    def closed(self) -> bool:
        return self._fd is None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    async def __aenter__(self) -> TlogWriter:
        return self

    async def __aexit__(self, et: type[BaseException] | None, ev: BaseException | None,
                        tb: TracebackType | None) -> None:
        self.close()


def direction_tap(writer: TlogWriter, *, sent_by_recorder: str = "out"
                  ) -> Callable[[str, bytes], None]:
    """``tap(direction, frame)`` for a link's frame tap: frames of direction
    ``sent_by_recorder`` get link id 3 (sent), the others link 0 (from the vehicle).

    A client (``fly``) taps with the default; an emulator recording its own link taps with
    ``sent_by_recorder="in"``, so that its tlog reads like a client's (vehicle frames on link 0,
    the client's setpoints on link 3) and the replay tools treat both alike.
    """
    def tap(direction: str, frame: bytes) -> None:
        writer.write(frame, link_id=LINK_OUTGOING if direction == sent_by_recorder
                     else LINK_VEHICLE)
    return tap
