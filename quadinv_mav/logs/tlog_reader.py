"""Robust, fast .tlog reader: ``[8-byte big-endian UNIX us][MAVLink 1 or 2 frame]`` records.

Each record is framed by its own header (MAVLink 1 and 2 mixed freely, one dialect for both,
so pymavlink's v1-dialect trap and its over-read after a v2 frame do not apply), every frame's
CRC is checked, and anything that is not a good record is skipped and accounted in
``stats.skipped`` (bytes, record timestamps included) by reason:

* ``garbage``: bytes where no record starts (resynchronised on the next good record),
* ``zero_fill``: a skipped run of at least 64 bytes that is 90 % zeros (pre-allocated or
  overwritten blocks),
* ``bad_crc``: a frame whose CRC does not match (which msgids: ``stats.bad_crc_by_msgid``),
* ``bad_header``: MAVLink 2 incompatibility flags other than signing,
* ``unknown_msgid``: a well-framed record (the next record starts right after it) of a message
  the dialect lacks, so the CRC cannot be checked (``stats.unknown``; e.g. 300
  PROTOCOL_VERSION, which pymavlink 2.4.50 does not define),
* ``truncated``: an incomplete record at the end of the file.

Signed frames are read (CRC checked; the signature cannot be verified without the key) and
counted in ``stats.signed``. Timestamps going backwards are reported (``stats.time_backwards``
counts all of them, ``stats.time_jumps`` lists those over 1 s), as are forward gaps over
``gap_s``; messages keep their recorded times, except **isolated outliers**: good frames
(the CRC does not cover the timestamp) stamped more than 1 s away from the previous record
while one of the next four records is back within 1 s of it. They keep their link id, take
the previous record's time and are listed in ``stats.time_outliers``, so that one flipped bit
cannot stretch a log to 290 000 years or cut false gaps into it. The first record has no
predecessor: it is an outlier when it is more than 3 days away from the next two records,
which agree within 1 s (it takes the next one's time). Bad input never
raises: only an unreadable file is a :class:`LogFormatError`.
"""

from __future__ import annotations

import os
import struct
from collections import Counter
from collections.abc import Callable, Collection, Generator, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple

from quadinv_mav.errors import LogFormatError
from quadinv_mav.mavlink.codec import Codec, crc_x25, frame_length

T_MIN_US = 946_684_800_000_000
"""2000-01-01: a plausible record timestamp is after this ..."""
T_MAX_US = 4_102_444_800_000_000
"""... and before 2100-01-01."""
JUMP_REPORT_US = 1_000_000
NEAR_US = 3 * 86_400_000_000
ZERO_RUN_MIN = 64
NO_TIME = -(1 << 62)
"""``last_t`` before the first good record (any record time minus it is > every threshold)."""
OUTLIER_RUN = 4
"""At most this many records in a row with damaged timestamps are recognised as outliers."""

CHUNK_BYTES = 8 << 20
"""A file is read in chunks of this size (memory does not grow with the file)."""
LOOKAHEAD = 2048
"""The walk looks at most this far past a record's start: the record (<= 288 bytes) and the
``OUTLIER_RUN`` records after it that the damaged-timestamp checks read."""
PROBE_BYTES = 1 << 20
"""A file without a good record in its first MiB is not a tlog (``check_is_tlog``)."""

_TS = struct.Struct(">Q")
_HEAD_V2 = struct.Struct(">QBBBBBBBBBB")
"""Record head, MAVLink 2: time, magic, len, incompat, compat, seq, sysid, compid, msgid x3."""
_HEAD_V1 = struct.Struct(">QBBBBBB")
"""Record head, MAVLink 1: time, magic, len, seq, sysid, compid, msgid."""


def _zeros(data: bytes, a: int, b: int) -> int:
    """Zero bytes in ``data[a:b]`` (numpy for long runs: ten times faster than ``count``)."""
    if b - a < 1 << 20:
        return data.count(0, a, b)
    import numpy as np

    return b - a - int(np.count_nonzero(np.frombuffer(data, np.uint8, b - a, a)))


class _ProbeEnd(Exception):
    """A probe's walk went past its limit."""


class TlogMessage(NamedTuple):
    """One good record. ``values`` in the codec's field order, None if not decoded."""

    t_us: int
    """Recorded UNIX time in us (low 2 bits: link id, as pymavlink's ``_timestamp``)."""
    msgid: int
    sysid: int
    compid: int
    seq: int
    values: tuple[Any, ...] | None
    version: int
    offset: int
    """Byte offset of the record in the file."""

    @property
    def link_id(self) -> int:
        return self.t_us & 3


@dataclass
class ReadStats:
    """What a read found; filled in while iterating."""

    bytes_total: int = 0
    messages: int = 0
    by_msgid: Counter[int] = field(default_factory=Counter)
    skipped: Counter[str] = field(default_factory=Counter)
    unknown: Counter[int] = field(default_factory=Counter)
    bad_crc_by_msgid: Counter[int] = field(default_factory=Counter)
    signed: int = 0
    v1: int = 0
    v2: int = 0
    t_first_us: int | None = None
    t_last_us: int | None = None
    t_min_us: int | None = None
    t_max_us: int | None = None
    time_backwards: int = 0
    time_jumps: list[tuple[int, int, int]] = field(default_factory=list)
    """(offset, from_us, to_us) for backwards jumps over 1 s."""
    gaps: list[tuple[int, int]] = field(default_factory=list)
    """(from_us, to_us) of forward gaps over ``gap_s``."""
    time_outliers: list[tuple[int, int]] = field(default_factory=list)
    """(offset, recorded_us) of records whose isolated, damaged timestamp was replaced."""

    def skipped_bytes(self) -> int:
        return sum(self.skipped.values())


class TlogReader:
    """Iterate the good records of a tlog; ``stats`` is complete once iteration ends.

    ``decode``: ``"all"`` (every message the dialect knows), a collection of msgids, or None
    (frames are CRC-checked and counted but not decoded). ``progress(done_bytes, total_bytes)``
    is called about every 256 kB.
    """

    def __init__(self, source: str | Path | bytes, *, dialect: str = "all",
                 codec: Codec | None = None, decode: str | Collection[int] | None = "all",
                 gap_s: float = 2.0,
                 progress: Callable[[int, int], None] | None = None,
                 chunk_bytes: int = CHUNK_BYTES) -> None:
        if chunk_bytes < 2 * LOOKAHEAD:
            raise ValueError(f"chunk_bytes must be >= {2 * LOOKAHEAD}, got {chunk_bytes}")
        self.chunk_bytes = chunk_bytes
        self._data: bytes | None
        if isinstance(source, bytes | bytearray | memoryview):
            self.path: Path | None = None
            self._data = bytes(source)
            size = len(self._data)
        else:
            self.path = Path(source)
            self._data = None
            try:  # the file is read in chunks by each iteration; here only its size
                with open(self.path, "rb") as f:
                    size = os.fstat(f.fileno()).st_size
            except OSError as exc:
                raise LogFormatError(f"cannot read tlog {self.path}: {exc}") from None
        self.codec = codec or Codec(dialect)
        self.decode = decode
        self.gap_us = int(gap_s * 1e6)
        self.progress = progress
        self.stats = ReadStats(bytes_total=size)
        # the window onto the file that the iteration works on: _buf holds the bytes from
        # file offset _base; _eof when it reaches the end (the whole input for bytes)
        self._buf = b""
        self._base = 0
        self._eof = True
        self._file: BinaryIO | None = None
        self._left = 0
        """Bytes of the file not read into the window yet."""
        self._stop: int | None = None
        """A probe's limit (:meth:`first_record_offset`): the walk ends past this offset."""

    # --- the window ------------------------------------------------------------------------------

    def _open_window(self) -> None:
        """Start the window at the beginning of the input (re-opening a file)."""
        self._close_window()
        self._base = 0
        if self._data is not None:
            self._buf, self._eof = self._data, True
            return
        assert self.path is not None
        try:
            self._file = open(self.path, "rb")  # noqa: SIM115 (closed by _close_window)
            self._left = os.fstat(self._file.fileno()).st_size
        except OSError as exc:
            raise LogFormatError(f"cannot read tlog {self.path}: {exc}") from None
        self._buf, self._eof = b"", False
        self._refill(0)

    def _refill(self, keep: int) -> None:
        """Drop the window's bytes before ``keep`` and append the next chunk of the file."""
        more = b""
        if self._file is not None and self._left > 0:
            try:
                more = self._file.read(min(self.chunk_bytes, self._left))
            except OSError as exc:
                raise LogFormatError(f"cannot read tlog {self.path}: {exc}") from None
            self._left -= len(more)
        self._buf = self._buf[keep:] + more
        self._base += keep
        if not more:  # the end (or the file shrank under us)
            self._eof = True
            self._close_window()

    def _close_window(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def first_record_offset(self, limit: int = PROBE_BYTES) -> int | None:
        """Byte offset of the first good record if one starts within the first ``limit`` bytes,
        else None: the reader's own walk (with nothing decoded), stopped past ``limit``."""
        saved = self.decode, self.progress, self.stats
        self.decode, self.progress, self._stop = None, None, limit
        it = self.records()
        try:
            for rec in it:
                off: int = rec[7]
                return off if off < limit else None
            return None
        except _ProbeEnd:
            return None
        finally:
            it.close()
            self.decode, self.progress, self.stats = saved
            self._stop = None

    def frame(self, offset: int) -> bytes:
        """The raw MAVLink frame of the record at ``offset`` that :meth:`records` has just
        yielded (the window holds it until the iteration moves on)."""
        q = offset - self._base + 8
        n = frame_length(self._buf, q) if 8 <= q < len(self._buf) else None
        if n is None:
            raise LogFormatError(f"no record at offset {offset} in the reader's window")
        return self._buf[q:q + n]

    def check_is_tlog(self, limit: int = PROBE_BYTES) -> None:
        """Raise :class:`LogFormatError` (one line) unless a good record starts within the
        first ``limit`` bytes: a file that is not a tlog is refused at once, not scanned to its
        end. An empty file passes (an empty log)."""
        size = self.stats.bytes_total
        if size == 0 or self.first_record_offset(limit) is not None:
            return
        what = (f"its first {limit >> 20} MiB" if size > limit else f"its {size} bytes")
        raise LogFormatError(
            f"{self.path or 'the input'} is not a tlog: no MAVLink record (8-byte time + a "
            f"frame with a good CRC) in {what} (a raw MAVLink stream without timestamps or a "
            "DataFlash .bin looks like this)")

    # --- helpers -------------------------------------------------------------------------------

    def _frame_ok(self, q: int, last_t: int = -1) -> int:
        """Length of the good record at ``q`` (plausible time: 2000-2100 or within 3 days of
        the last good record, as pymavlink; known msgid; CRC), else 0. The window holds
        ``LOOKAHEAD`` bytes from ``q`` unless it reaches the end."""
        data = self._buf
        n = len(data)
        if n - q < 16:
            return 0
        t = _TS.unpack_from(data, q)[0]
        if not (T_MIN_US <= t <= T_MAX_US or (last_t >= 0 and abs(t - last_t) <= NEAR_US)):
            return 0
        m = data[q + 8]
        if m == 0xFD:
            if n - q < 20:  # shorter than any MAVLink 2 record (its msgid bytes run past)
                return 0
            plen, inc = data[q + 9], data[q + 10]
            if inc & 0xFE:
                return 0
            hdr = 10
            msgid = data[q + 15] | data[q + 16] << 8 | data[q + 17] << 16
            rec = 8 + 12 + plen + (13 if inc & 1 else 0)
        elif m == 0xFE:
            plen, hdr, msgid = data[q + 9], 6, data[q + 13]
            rec = 8 + 8 + plen
        else:
            return 0
        if q + rec > n:
            return 0
        xb = self.codec._extra_bytes.get(msgid)
        if xb is None:
            nxt = q + rec
            return rec if nxt == n or (n - nxt >= 9 and data[nxt + 8] in (0xFD, 0xFE)) else 0
        ce = q + 8 + hdr + plen
        ok = crc_x25(xb, crc_x25(data[q + 9:ce])) == (data[ce] | data[ce + 1] << 8)
        return rec if ok else 0

    def _resync(self, p: int, reason: str, last_t: int = -1) -> int:
        """Skip from ``p`` to the next good record (or the end); account the bytes; return its
        position in the window (which may have moved on: the run can be longer than a chunk).
        """
        start = self._base + p
        zeros = 0
        counted = p  # zeros counted in the window before here
        data = self._buf
        n = len(data)
        q = p + 1
        a = b = -2  # next 0xFD / 0xFE at or after q + 8 (found once, kept while still ahead)
        while True:
            if self._stop is not None and self._base + q >= self._stop:
                raise _ProbeEnd
            top = n if self._eof else n - LOOKAHEAD  # a record starting below has its bytes
            if a < q + 8 and a != -1:
                a = data.find(b"\xfd", q + 8)
            if b < q + 8 and b != -1:
                b = data.find(b"\xfe", q + 8)
            c = a if b < 0 or (0 <= a < b) else b
            if c < 0 or c - 8 >= top:
                if self._eof:
                    q = n
                    break
                keep = max(q, n - 8) if c < 0 else c - 8  # no record starts before it
                zeros += _zeros(data, counted, keep)
                self._refill(keep)
                data = self._buf
                n = len(data)
                q = counted = 0  # the old q <= keep
                a = b = -2
                continue
            q = c - 8
            if self._frame_ok(q, last_t):
                break
            q += 1
        length = self._base + q - start
        zeros += _zeros(data, counted, q)
        if length >= ZERO_RUN_MIN and zeros >= 0.9 * length:
            reason = "zero_fill"
        elif q == n and self._eof and reason not in ("bad_crc", "bad_header"):
            reason = "truncated" if self._base + n - start <= 8 + 280 else reason
        self.stats.skipped[reason] += length
        return q

    def _time_comes_back(self, q: int, last_t: int, t: int) -> bool:
        """Whether one of the next ``OUTLIER_RUN`` records, back to back from ``q``, is stamped
        within 1 s of ``last_t`` (then the ones before it are isolated outliers). At the end of
        the file nothing can come back: a record stamped ``t`` more than 3 days away from
        ``last_t`` is then an outlier too."""
        data = self._buf
        n = len(data)
        for _ in range(OUTLIER_RUN):
            if n - q < 11:
                return q >= n and abs(t - last_t) > NEAR_US
            m = data[q + 8]
            if m == 0xFD:
                rec = 8 + 12 + data[q + 9] + (13 if data[q + 10] & 1 else 0)
            elif m == 0xFE:
                rec = 8 + 8 + data[q + 9]
            else:
                return False
            if abs(_TS.unpack_from(data, q)[0] - last_t) <= JUMP_REPORT_US:
                return True
            q += rec
        return False

    def _first_time_damaged(self, q: int, t: int) -> int | None:
        """For the first good record (stamped ``t``): the next record's time when the next two
        records, back to back from ``q``, agree within 1 s and are more than 3 days away from
        ``t`` (a damaged first timestamp has no predecessor to compare with); else None."""
        data = self._buf
        n = len(data)
        times = []
        for _ in range(2):
            if n - q < 11 or data[q + 8] not in (0xFD, 0xFE):
                return None
            times.append(_TS.unpack_from(data, q)[0])
            q += (8 + 12 + data[q + 9] + (13 if data[q + 10] & 1 else 0) if data[q + 8] == 0xFD
                  else 8 + 8 + data[q + 9])
        a, b = times
        return a if abs(a - t) > NEAR_US and abs(b - a) <= JUMP_REPORT_US else None

    def _table(self) -> dict[int, tuple[bytes, int, Any, Any]]:
        """msgid -> (crc_extra byte, payload size, unpack_from, unpack); size -1 = no decode."""
        codec = self.codec
        if self.decode is None:
            wanted: Collection[int] = ()
        elif self.decode == "all":
            wanted = codec.crc_extras.keys()
        else:
            wanted = self.decode  # type: ignore[assignment]
        table: dict[int, tuple[bytes, int, Any, Any]] = {
            msgid: (xb, -1, None, None) for msgid, xb in codec._extra_bytes.items()}
        for msgid in wanted:
            if codec.knows(msgid):
                s = codec.spec(msgid)
                table[msgid] = (codec._extra_bytes[msgid], s.size, s.unpack_from, s.unpack)
        return table

    # --- iteration -----------------------------------------------------------------------------

    def __iter__(self) -> Iterator[TlogMessage]:
        """The good records as :class:`TlogMessage`."""
        return map(TlogMessage._make, self.records())

    def records(self) -> Generator[tuple[Any, ...], None, None]:
        """The good records as plain tuples in :class:`TlogMessage` field order (faster).

        Each iteration starts from the beginning of the file and refills ``stats``. A file is
        read in chunks of ``chunk_bytes`` (the memory used does not grow with its size).
        """
        self._open_window()
        try:
            yield from self._walk()
        finally:
            self._close_window()

    def _walk(self) -> Iterator[tuple[Any, ...]]:
        size = self.stats.bytes_total if self._data is None else len(self._data)
        st = self.stats = ReadStats(bytes_total=size)
        tget = self._table().get
        by_msgid = st.by_msgid
        head2 = _HEAD_V2.unpack_from
        head1 = _HEAD_V1.unpack_from
        crc = crc_x25
        gap_us = self.gap_us
        progress = self.progress
        next_progress = 1 << 18 if progress is not None else size + 1  # window-relative
        last_t = NO_TIME
        fast_us = min(JUMP_REPORT_US, gap_us)
        t_min = T_MAX_US
        t_max = 0
        v1 = signed = 0
        p = 0
        while True:
            # the window: records starting up to ``limit`` have all their bytes and those of
            # the records the outlier checks look at after them
            data = self._buf
            n = len(data)
            base = self._base
            limit = n - 16 if self._eof else n - LOOKAHEAD
            while p <= limit:
                if p >= next_progress:
                    progress(base + p, size)  # type: ignore[misc]
                    next_progress = p + (1 << 18)
                m = data[p + 8]
                if m == 0xFD:
                    if n - p < 20:
                        p = self._resync(p, "truncated", last_t)
                        break
                    # one call for the record head: time (big-endian) + single-byte fields
                    t, _m, plen, inc, _c, seq, sysid, compid, m0, m1, m2 = head2(data, p)
                    start = p + 18
                    end = start + plen + 2
                    if inc:
                        if inc & 0xFE:
                            p = self._resync(p, "bad_header", last_t)
                            break
                        end += 13
                    msgid = m0 | m1 << 8 | m2 << 16
                    version = 2
                elif m == 0xFE:
                    t, _m, plen, seq, sysid, compid, msgid = head1(data, p)
                    start = p + 14
                    end = start + plen + 2
                    version = 1
                    inc = 0
                else:
                    p = self._resync(p, "garbage", last_t)
                    break
                if end > n:
                    p = self._resync(p, "truncated", last_t)
                    break
                e = tget(msgid)
                ce = start + plen
                if e is None:
                    if end == n or (n - end >= 9 and data[end + 8] in (0xFD, 0xFE)):
                        st.unknown[msgid] += 1
                        st.skipped["unknown_msgid"] += end - p
                        p = end
                        if self._stop is not None and base + p >= self._stop:
                            raise _ProbeEnd
                        continue
                    p = self._resync(p, "garbage", last_t)
                    break
                if crc(e[0], crc(data[p + 9:ce])) != (data[ce] | data[ce + 1] << 8):
                    st.bad_crc_by_msgid[msgid] += 1
                    p = self._resync(p, "bad_crc", last_t)
                    break
                dt = t - last_t
                if dt > fast_us or dt < 0:  # the common case costs these two comparisons
                    if last_t < 0:
                        tn = self._first_time_damaged(end, t)
                        if tn is not None:
                            st.time_outliers.append((base + p, t))
                            t = (tn & ~3) | (t & 3)
                        st.t_first_us = t_min = t
                    else:
                        if not -JUMP_REPORT_US <= dt <= JUMP_REPORT_US and \
                                self._time_comes_back(end, last_t, t):
                            # an isolated outlier (a record soon after is back near the last):
                            # a damaged time
                            st.time_outliers.append((base + p, t))
                            t = (last_t & ~3) | (t & 3)
                            if t < last_t:
                                t += 4
                            dt = t - last_t
                        if dt < 0:
                            st.time_backwards += 1
                            if last_t > t_max:  # the end of a rising run: the only place a max is
                                t_max = last_t
                            if -dt > JUMP_REPORT_US:
                                st.time_jumps.append((base + p, last_t, t))
                            if t < t_min:
                                t_min = t
                        elif dt > gap_us:
                            st.gaps.append((last_t, t))
                last_t = t
                if version == 1:
                    v1 += 1
                elif inc:
                    signed += 1
                by_msgid[msgid] += 1
                size_ = e[1]
                if size_ == plen:
                    values = e[2](data, start)
                elif size_ < 0:
                    values = None
                elif plen > size_:
                    values = e[2](data, start)
                else:
                    values = e[3](data[start:ce] + bytes(size_ - plen))
                yield (t, msgid, sysid, compid, seq, values, version, base + p)
                p = end
            else:  # past the window's safe part: move it on, or the end of the input
                if self._eof:
                    break
                next_progress -= p
                self._refill(p)
                p = 0
                continue
            # a resync moved the window (its position is in the current window)
            next_progress -= self._base - base
        n = len(self._buf)
        if p < n:
            st.skipped["truncated"] += n - p
        st.bytes_total = self._base + n
        st.messages = sum(by_msgid.values())
        st.v1, st.signed = v1, signed
        st.v2 = st.messages - v1
        if last_t >= 0:
            st.t_last_us, st.t_min_us, st.t_max_us = last_t, t_min, max(t_max, last_t)
        if progress is not None:
            progress(size, size)
