"""The emulator's telemetry streams: which are due at a physics step, and their MAVLink 2 frames.

The hot path of the emulator's compute (run for every physics step with a stream due): typed
for mypyc and compiled by setup.py (quadinv_mav/native.py chooses the twin). ``Streams`` is one
link's table (message id -> interval and next due time, simulated us); ``Framer`` frames the
emulator's own, well-formed telemetry values exactly as ``Codec.encode`` does (MAVLink 2,
component 1, zero trimming; signed when it has a signer) without its argument checks;
``send_due`` builds, frames and queues every due stream of every link. The links
(``bridge._Link``: asyncio protocols, not compiled) are duck-typed: ``seq`` (int), ``streams``
(:class:`Streams`), ``out`` (addr -> list of queued frames) and ``destinations()``.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

from fastcrc import crc16

from quadinv_mav import native
from sim_bridge.telemetry import odometry_payload

_HEADER_V2 = struct.Struct("<BBBBBBBHB").pack  # MAVLink 2 header, as quadinv_mav's codec
_CRC = struct.Struct("<H").pack
_ODOMETRY = 331
_SYSTEM_TIME = 2
_SYSTEM_TIME_PAYLOAD = struct.Struct("<QI").pack  # time_unix_usec, time_boot_ms (the tick)
_FAR_US = 10_000_000
"""How far ahead the next due time is looked for when no stream is due sooner (us)."""


class Streams:
    """One link's streams: message id -> interval (us, 0 = every physics step) and next due
    time (simulated us)."""

    def __init__(self) -> None:
        self.intervals_us: dict[int, int] = {}
        self.next_due_us: dict[int, int] = {}

    def set_interval(self, msgid: int, interval_us: int, now_us: int) -> None:
        """Stream ``msgid`` every ``interval_us`` from ``now_us`` on (< 0: stop it)."""
        if interval_us < 0:
            self.intervals_us.pop(msgid, None)
            self.next_due_us.pop(msgid, None)
            return
        self.intervals_us[msgid] = interval_us
        self.next_due_us[msgid] = now_us


class Framer:
    """MAVLink 2 frames of the emulator's telemetry (``sysid``, component 1).

    ``packers``: msgid -> values (pymavlink field order) -> full payload (the codec's specs);
    ``crc_extra``: msgid -> the one-byte CRC seed. ``signer``: None (unsigned frames, the
    default) or a quadinv_mav.mavlink.signing.SigningState that signs every frame.
    """

    def __init__(self, sysid: int, packers: dict[int, Callable[[list[Any]], bytes]],
                 crc_extra: dict[int, bytes]) -> None:
        self.sysid = sysid
        self.packers = packers
        self.crc_extra = crc_extra
        self.signer: Any = None

    def frame(self, seq: int, msgid: int, values: list[Any]) -> bytes:
        """The frame of ``values`` with sequence number ``seq`` (0..255)."""
        payload: bytes | None = None
        if msgid == _ODOMETRY:
            payload = odometry_payload(values)
        elif msgid == _SYSTEM_TIME:
            payload = _SYSTEM_TIME_PAYLOAD(values[0], values[1])
        if payload is None:
            payload = self.packers[msgid](values)
        payload = payload.rstrip(b"\x00") or b"\x00"
        signer = self.signer
        body = _HEADER_V2(0xFD, len(payload), 0 if signer is None else 1, 0, seq, self.sysid, 1,
                          msgid & 0xFFFF, msgid >> 16) + payload
        crc: int = crc16.mcrf4xx(body[1:])
        crc = crc16.mcrf4xx(self.crc_extra[msgid], crc)
        if signer is None:
            return body + _CRC(crc)
        body = body + _CRC(crc)
        sig: bytes = signer.signature(body)
        return body + sig

    def frame_on(self, link: Any, msgid: int, values: list[Any]) -> bytes:
        """:meth:`frame` with the link's next sequence number (advances ``link.seq``)."""
        seq: int = (link.seq + 1) & 0xFF
        link.seq = seq
        return self.frame(seq, msgid, values)


def send_due(links: list[Any], now_us: int, dt_us: int,
             builders: dict[int, Callable[[], list[Any]]], framer: Framer,
             faulty_send: Callable[[Any, int, list[Any]], None] | None) -> int:
    """Build, frame and queue every stream of ``links`` due at ``now_us``; returns the next due
    time (us). ``faulty_send(link, msgid, values)``, when given, sends through the fault
    injection instead of queueing on the link directly."""
    nxt = now_us + _FAR_US
    for link in links:
        streams: Streams = link.streams
        due = streams.next_due_us
        dests: list[Any] | None = None
        for mid, interval in streams.intervals_us.items():
            t = due[mid]
            if t <= now_us:
                if interval == 0:
                    interval = dt_us
                if faulty_send is not None:
                    faulty_send(link, mid, builders[mid]())
                else:
                    data = framer.frame_on(link, mid, builders[mid]())
                    if dests is None:
                        dests = link.destinations()
                    out: dict[Any, list[bytes]] = link.out
                    for d in dests:
                        q = out.get(d)
                        if q is None:
                            out[d] = [data]
                        else:
                            q.append(data)
                t += interval
                if t <= now_us:
                    t = now_us + interval
                due[mid] = t
            if t < nxt:
                nxt = t
    return nxt


# The compiled twin (mypyc, built by setup.py from this very file) when it is present and
# current; this module's own definitions otherwise (quadinv_mav/native.py).
NATIVE = native.bind_twin(globals(), ("Streams", "Framer", "send_due"))
