"""An async MAVLink endpoint: a transport, pymavlink's ``parse_buffer``, heartbeat, waiters.

``MavLink`` is an async context manager. Received bytes are parsed with pymavlink's
``MAVLink.parse_buffer`` on the event loop, and every message is handed synchronously to the
registered listeners (newest-value consumers such as the telemetry tracker) and to pending
``wait_for`` futures. Our own HEARTBEAT goes out at 1 Hz on the injected clock (simulated time
in lockstep, so the emulator's data-link-loss check sees 1 Hz too).

Identity: sysid 1 (the vehicle's own system, as a companion computer) and compid 191
(MAV_COMP_ID_ONBOARD_COMPUTER), HEARTBEAT type MAV_TYPE_ONBOARD_CONTROLLER, autopilot INVALID.
Messages from our own (sysid, compid) are dropped (an echo); a message is never dropped only
because its sysid equals ours.

Locked target (:meth:`MavLink.lock_target`, called by discovery): once locked, only frames from
the target's (sysid, compid) arriving from its source address are handled; every other frame is
counted in ``rx_foreign`` (per source in ``foreign``) and ignored, and a UDP link no longer
follows a new sender with its replies (transport.py ``lock_peer``).

Signing (``signing=`` a :class:`~quadinv_mav.mavlink.signing.SigningState`): every frame we
send is signed (MAVLink 2); a received frame is handled only when its signature, stream and
timestamp check out (signing.py), except the unsigned messages in ``UNSIGNED_ALLOWED_CLIENT``
(RADIO_STATUS). Rejected frames are counted in ``rx_rejected`` by reason and neither tapped
nor handed on; taps see accepted frames as received, signature included.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from quadinv_mav.errors import LinkError
from quadinv_mav.mavlink.codec import Codec
from quadinv_mav.mavlink.connection import ConnectionSpec, parse_connection
from quadinv_mav.mavlink.dialect import DEFAULT_COMPID, DEFAULT_SYSID, MAVLink, mavlink2
from quadinv_mav.mavlink.signing import UNSIGNED_ALLOWED_CLIENT, SigningState, Verdict
from quadinv_mav.mavlink.transport import Transport, UdpTransport, make_transport

log = logging.getLogger(__name__)

Listener = Callable[[Any], None]
Tap = Callable[[str, bytes], None]
"""``tap(direction, frame)`` with direction ``"in"`` or ``"out"``: one whole MAVLink frame per
call (tlog recording); received bytes that do not parse are not tapped."""


class LinkClock(Protocol):
    """What the link needs from a clock: a sleep on the flight's time base."""

    async def sleep(self, seconds: float) -> None: ...


_CODEC = Codec("common")
MAX_SOURCES = 32
"""Heartbeat sources and foreign sources remembered (the oldest are forgotten beyond this)."""


class _MonotonicSleep:
    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(seconds)


class MavLink:
    """One MAVLink connection (see module docstring). Use ``async with MavLink(url) as link``."""

    def __init__(self, connection: str | ConnectionSpec, *, sysid: int = DEFAULT_SYSID,
                 compid: int = DEFAULT_COMPID, heartbeat_hz: float = 1.0,
                 clock: LinkClock | None = None, tap: Tap | None = None,
                 signing: SigningState | None = None) -> None:
        if not 1 <= sysid <= 255 or not 1 <= compid <= 255:
            raise LinkError(f"own sysid/compid {sysid}/{compid} must be in 1..255")
        self.spec = (connection if isinstance(connection, ConnectionSpec)
                     else parse_connection(connection))
        self.sysid = sysid
        self.compid = compid
        self.heartbeat_hz = heartbeat_hz
        self.clock: LinkClock = clock or _MonotonicSleep()
        self.taps: list[Tap] = [tap] if tap else []
        self.mav = MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.transport: Transport = make_transport(self.spec, self._on_bytes)
        self._listeners: list[Listener] = []
        self._waiters: list[tuple[Callable[[Any], bool], asyncio.Future[Any]]] = []
        self._tasks: list[asyncio.Task[None]] = []
        self.rx_count: dict[str, int] = {}
        self.rx_bad = 0
        self.tx_count = 0
        self.last_rx_mono: float | None = None
        self.last_tx_mono = 0.0
        """time.monotonic() right after the newest frame was handed to the transport."""
        self.heartbeats: dict[tuple[int, int], Any] = {}
        """Newest HEARTBEAT per (sysid, compid) of the peers."""
        self.heartbeat_sources: dict[tuple[int, int, Any], Any] = {}
        """Newest HEARTBEAT per (sysid, compid, source address) (discovery tells two
        autopilots with the same ids apart by their address)."""
        self.rx_source: Any = None
        """Source address of the bytes being handled now (UDP: (host, port); else None)."""
        self.signing = signing
        self.rx_rejected: dict[str, int] = {}
        """Signing: reason -> received frames rejected (unsigned, bad_signature, replay...)."""
        self.rx_unsigned_accepted = 0
        self.locked: tuple[int, int, Any] | None = None
        """(sysid, compid, source address) of the locked target, None before the lock."""
        self.rx_foreign = 0
        """Frames ignored because they are not from the locked target."""
        self.foreign: dict[tuple[int, int, Any], int] = {}
        """(sysid, compid, source address) -> frames ignored from it."""

    # --- lifecycle ---------------------------------------------------------------------------
    async def __aenter__(self) -> MavLink:
        await self.transport.open()
        log.info("link %s open as %d/%d", self.spec, self.sysid, self.compid)
        if self.heartbeat_hz > 0:
            self._tasks.append(asyncio.get_running_loop().create_task(
                self._heartbeat_loop(), name="mavlink heartbeat"))
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self.rx_foreign:
            log.warning("link %s: ignored %d frames not from the locked target %s (%s)",
                        self.spec, self.rx_foreign, describe_source(self.locked),
                        ", ".join(f"{describe_source(k)}: {n}" for k, n in self.foreign.items()))
        if self.rx_rejected:
            log.warning("link %s: rejected received frames (signing): %s", self.spec,
                        ", ".join(f"{k} {n}" for k, n in sorted(self.rx_rejected.items())))
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        for _, fut in self._waiters:
            if not fut.done():
                fut.cancel()
        await self.transport.close()

    # --- receive -----------------------------------------------------------------------------
    def add_listener(self, listener: Listener) -> None:
        self._listeners.append(listener)

    def remove_listener(self, listener: Listener) -> None:
        with contextlib.suppress(ValueError):
            self._listeners.remove(listener)

    def lock_target(self, sysid: int, compid: int, source: Any) -> None:
        """From now on handle only frames of (``sysid``, ``compid``) from ``source`` (the
        address discovery heard it from; None for a stream or serial link)."""
        self.locked = (sysid, compid, source)
        if source is not None and isinstance(self.transport, UdpTransport):
            self.transport.lock_peer(source)
        log.info("link %s: locked on %s", self.spec, describe_source(self.locked))

    def _on_bytes(self, data: bytes) -> None:
        self.last_rx_mono = time.monotonic()
        self.rx_source = self.transport.last_source
        msgs = self.mav.parse_buffer(data)
        if not msgs:
            return
        for msg in msgs:
            self._dispatch(msg)

    def _dispatch(self, msg: Any) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA" or mtype == "UNKNOWN":
            self.rx_bad += 1
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src[0] == self.sysid and src[1] == self.compid:
            return
        locked = self.locked
        if locked is not None and (src[0] != locked[0] or src[1] != locked[1]
                                   or self.rx_source != locked[2]):
            self._foreign((src[0], src[1], self.rx_source))
            return
        frame: bytes | None = None
        if self.signing is not None:
            frame = bytes(msg.get_msgbuf())
            if not self._signature_ok(frame, msg, mtype):
                return
        if self.taps:
            self._tap("in", frame if frame is not None else bytes(msg.get_msgbuf()))
        self.rx_count[mtype] = self.rx_count.get(mtype, 0) + 1
        if mtype == "HEARTBEAT":
            self.heartbeats[src] = msg
            hs = self.heartbeat_sources
            hs.pop((src[0], src[1], self.rx_source), None)
            hs[(src[0], src[1], self.rx_source)] = msg
            if len(hs) > MAX_SOURCES:
                del hs[next(iter(hs))]
        for listener in self._listeners:
            listener(msg)
        if self._waiters:
            keep = []
            for pred, fut in self._waiters:
                if fut.done():
                    continue
                try:
                    hit = pred(msg)
                except Exception as exc:
                    fut.set_exception(exc)
                    continue
                if hit:
                    fut.set_result(msg)
                else:
                    keep.append((pred, fut))
            self._waiters = keep

    def _foreign(self, who: tuple[int, int, Any]) -> None:
        self.rx_foreign += 1
        n = self.foreign.get(who)
        if n is None:
            log.warning("link %s: ignoring frames from %s (locked on %s)", self.spec,
                        describe_source(who), describe_source(self.locked))
            if len(self.foreign) >= MAX_SOURCES:
                del self.foreign[next(iter(self.foreign))]
            n = 0
        self.foreign[who] = n + 1

    def _signature_ok(self, frame: bytes, msg: Any, mtype: str) -> bool:
        """Signing: whether a received ``frame`` may be handled (counts the rejected)."""
        assert self.signing is not None
        verdict = self.signing.check(frame)
        if verdict is Verdict.OK:
            return True
        if verdict is Verdict.UNSIGNED and msg.get_msgId() in UNSIGNED_ALLOWED_CLIENT:
            self.rx_unsigned_accepted += 1
            return True
        reason = verdict.value
        n = self.rx_rejected.get(reason, 0)
        if n == 0:
            log.warning("link %s: rejected %s %s from %d/%d (first of its kind; counted)",
                        self.spec, reason.replace("_", " "), mtype, msg.get_srcSystem(),
                        msg.get_srcComponent())
        self.rx_rejected[reason] = n + 1
        return False

    def expect(self, predicate: Callable[[Any], bool]) -> asyncio.Future[Any]:
        """A future for the next message satisfying ``predicate`` (register before sending)."""
        fut: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        self._waiters.append((predicate, fut))
        return fut

    async def wait_for(self, predicate: Callable[[Any], bool], timeout_s: float) -> Any:
        """The next matching message; ``TimeoutError`` after ``timeout_s`` wall seconds."""
        fut = self.expect(predicate)
        try:
            async with asyncio.timeout(timeout_s):
                return await fut
        finally:
            fut.cancel()

    # --- send --------------------------------------------------------------------------------
    def send(self, msg: Any) -> None:
        """Pack with our identity and sequence number (signed when signing) and write (never
        blocks)."""
        frame = msg.pack(self.mav)
        if self.signing is not None:
            frame = _CODEC.sign(frame, self.signing)
        self.send_bytes(frame)

    def send_values(self, msgid: int, values: Sequence[Any]) -> None:
        """Encode with the fast codec (field values in pymavlink's order) and write: the
        setpoint hot path (about 4x cheaper than building and packing a pymavlink message)."""
        mav = self.mav
        frame = _CODEC.encode(msgid, values, seq=mav.seq, sysid=self.sysid, compid=self.compid,
                              signer=self.signing)
        mav.seq = (mav.seq + 1) % 256
        self.send_bytes(frame)

    def encode_values(self, msgid: int, values: Sequence[Any]) -> bytes:
        """A frame with our identity and the current sequence number, not sent and the
        number not advanced (safe from another thread: the setpoint watchdog's keep-alive;
        signing's timestamp counter takes a lock)."""
        return _CODEC.encode(msgid, values, seq=self.mav.seq, sysid=self.sysid,
                             compid=self.compid, signer=self.signing)

    def udp_socket(self) -> tuple[Any, Callable[[], tuple[str, int] | None]] | None:
        """(the socket, a function giving the current peer) of a UDP link, else None."""
        tr = self.transport
        if not isinstance(tr, UdpTransport) or tr._tr is None:
            return None
        return tr._tr.get_extra_info("socket"), lambda: tr.peer

    def send_bytes(self, frame: bytes) -> None:
        self.transport.write(frame)
        self.last_tx_mono = time.monotonic()
        self.tx_count += 1
        if self.taps:
            self._tap("out", frame)

    def _tap(self, direction: str, frame: bytes) -> None:
        """Hand ``frame`` to every tap. A tap that raises is removed, logged once: a recorder's
        bug must not drop a received message or break a send."""
        for tap in list(self.taps):
            try:
                tap(direction, frame)
            except Exception:
                log.exception("link tap %r failed: removed, the link goes on without it", tap)
                self.taps.remove(tap)

    def setup_signing(self, target_sysid: int, target_compid: int, state: SigningState,
                      initial_timestamp: int | None = None) -> None:
        """Provision a peer with ``state``'s key (SETUP_SIGNING, signed when this link already
        signs, as an autopilot with a key requires) and sign with it from now on, as
        MAVProxy's ``signing setup`` does. Send it only over a link you trust: the key
        travels in clear."""
        ts = state.next_timestamp() if initial_timestamp is None else initial_timestamp
        self.send(self.mav.setup_signing_encode(target_sysid, target_compid,
                                                list(state.key.secret), ts))
        self.signing = state

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink2.MAV_STATE_ACTIVE))

    async def _heartbeat_loop(self) -> None:
        period = 1.0 / self.heartbeat_hz
        while True:
            self.heartbeat()
            await self.clock.sleep(period)

    def rx_age_s(self) -> float:
        """Wall seconds since anything was received (inf before the first byte)."""
        return float("inf") if self.last_rx_mono is None else time.monotonic() - self.last_rx_mono


def describe_source(who: tuple[int, int, Any] | None) -> str:
    """``1/1 at 127.0.0.1:14580`` for (sysid, compid, source address)."""
    if who is None:
        return "nothing"
    sysid, compid, source = who
    at = f" at {source[0]}:{source[1]}" if isinstance(source, tuple) else ""
    return f"{sysid}/{compid}{at}"
