"""Frame scanner over a raw MAVLink byte stream (serial, TCP, concatenated datagrams).

``FrameScanner(codec).feed(data) -> list[Frame]`` returns every complete frame whose CRC checks
and keeps an incomplete tail for the next call. Bytes that are not part of a good frame are
counted in ``skipped`` by reason, attributed to the first problem seen in each run of skipped
bytes:

* ``garbage``: no frame starts here (wrong magic byte),
* ``bad_crc``: a frame header was found but its CRC does not match,
* ``unknown_msgid``: a well-formed frame (the next byte starts a frame, or the stream ends) of a
  message the dialect lacks, so its CRC cannot be checked; also counted in ``unknown``,
* ``truncated``: an incomplete frame at the end of the stream (only after :meth:`flush`).

Signed MAVLink 2 frames are returned with ``signed=True``; the signature is not verified.
"""

from __future__ import annotations

from collections import Counter

from quadinv_mav.mavlink.codec import (
    HEADER_LEN_V1,
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MAGIC_V1,
    MAGIC_V2,
    SIGNATURE_LEN,
    Codec,
    Frame,
    crc_x25,
)

MAX_PENDING = 1 << 16
"""Bytes kept between feeds at most (a frame is at most 280 bytes)."""


class FrameScanner:
    """Incremental, resynchronising frame scanner; never raises on bad input."""

    def __init__(self, codec: Codec) -> None:
        self.codec = codec
        self.skipped: Counter[str] = Counter()
        """reason -> bytes skipped."""
        self.unknown: Counter[int] = Counter()
        """msgid -> frames of messages the dialect does not define."""
        self.frames = 0
        self._buf = b""
        self._reason: str | None = None

    def feed(self, data: bytes) -> list[Frame]:
        """Append ``data`` and return the complete good frames it finishes.

        A frame start whose claimed length runs past the data waits for the next feed (it
        may be real); :meth:`flush` at the end of the stream settles it.
        """
        return self._scan(self._buf + bytes(data) if self._buf else bytes(data), eof=False)

    def flush(self) -> list[Frame]:
        """End of stream: the pending bytes are scanned as final (incomplete = ``truncated``)."""
        return self._scan(self._buf, eof=True)

    def _scan(self, buf: bytes, eof: bool) -> list[Frame]:
        out: list[Frame] = []
        extras = self.codec._extra_bytes
        n = len(buf)
        p = 0
        skip_from = 0
        while True:
            # next candidate start
            i2 = buf.find(b"\xfd", p)
            i1 = buf.find(b"\xfe", p)
            q = i2 if i1 < 0 or (0 <= i2 < i1) else i1
            if q < 0:
                self._skip(n - skip_from, None)
                skip_from = p = n
                break
            if q > p and self._reason is None:
                self._reason = "garbage"
            p = q
            if n - p < 3:
                if eof:
                    self._skip(p - skip_from, None)
                    self._skip(n - p, "truncated")
                    skip_from = p = n
                    break
                self._skip(p - skip_from, None)
                skip_from = p
                break
            magic = buf[p]
            if magic == MAGIC_V2:
                plen = buf[p + 1]
                signed = bool(buf[p + 2] & IFLAG_SIGNED)
                end = p + HEADER_LEN_V2 + plen
                total = HEADER_LEN_V2 + plen + 2 + (SIGNATURE_LEN if signed else 0)
                if n - p < total:
                    if eof:
                        self._reason = self._reason or "truncated"
                        p += 1
                        continue
                    self._skip(p - skip_from, None)
                    skip_from = p
                    break
                msgid = buf[p + 7] | buf[p + 8] << 8 | buf[p + 9] << 16
                start = p + HEADER_LEN_V2
                seq, sysid, compid, version = buf[p + 4], buf[p + 5], buf[p + 6], 2
                if buf[p + 2] & ~IFLAG_SIGNED:
                    xb = None  # incompatible flags we do not understand: not a frame for us
                    msgid = -1
                else:
                    xb = extras.get(msgid)
            else:  # MAGIC_V1
                plen = buf[p + 1]
                end = p + HEADER_LEN_V1 + plen
                total = HEADER_LEN_V1 + plen + 2
                signed = False
                if n - p < total:
                    if eof:
                        self._reason = self._reason or "truncated"
                        p += 1
                        continue
                    self._skip(p - skip_from, None)
                    skip_from = p
                    break
                seq, sysid, compid, msgid = buf[p + 2], buf[p + 3], buf[p + 4], buf[p + 5]
                start, version = p + HEADER_LEN_V1, 1
                xb = extras.get(msgid)
            if xb is None:
                nxt = p + total
                if nxt == n and not eof and msgid >= 0:
                    # whether the next byte starts a frame is for the next feed to tell (a
                    # good frame may start inside this one): wait, as a frame running past does
                    self._skip(p - skip_from, None)
                    skip_from = p
                    break
                plausible = msgid >= 0 and (nxt == n or buf[nxt] in (MAGIC_V1, MAGIC_V2))
                if plausible:
                    self._skip(p - skip_from, None)
                    self._skip(total, "unknown_msgid")
                    self.unknown[msgid] += 1
                    skip_from = p = nxt
                else:
                    if self._reason is None:
                        self._reason = "garbage"
                    p += 1
                continue
            crc = crc_x25(xb, crc_x25(buf[p + 1:end]))
            if crc != (buf[end] | buf[end + 1] << 8):
                if self._reason is None:
                    self._reason = "bad_crc"
                p += 1
                continue
            self._skip(p - skip_from, None)
            out.append(Frame(msgid, sysid, compid, seq, buf[start:end], version, signed, True))
            self.frames += 1
            skip_from = p = p + total
        tail = buf[skip_from:]
        if len(tail) > MAX_PENDING:
            self._skip(len(tail) - MAX_PENDING, None)
            tail = tail[-MAX_PENDING:]
        self._buf = tail
        return out

    def _skip(self, nbytes: int, reason: str | None) -> None:
        """Account ``nbytes`` to ``reason`` (or the pending reason of this skipped run)."""
        if nbytes <= 0:
            if reason is None:
                return
        else:
            self.skipped[reason or self._reason or "garbage"] += nbytes
        self._reason = None
