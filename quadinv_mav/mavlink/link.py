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


class _MonotonicSleep:
    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(seconds)


class MavLink:
    """One MAVLink connection (see module docstring). Use ``async with MavLink(url) as link``."""

    def __init__(self, connection: str | ConnectionSpec, *, sysid: int = DEFAULT_SYSID,
                 compid: int = DEFAULT_COMPID, heartbeat_hz: float = 1.0,
                 clock: LinkClock | None = None, tap: Tap | None = None) -> None:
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

    # --- lifecycle ---------------------------------------------------------------------------
    async def __aenter__(self) -> MavLink:
        await self.transport.open()
        log.info("link %s open as %d/%d", self.spec, self.sysid, self.compid)
        if self.heartbeat_hz > 0:
            self._tasks.append(asyncio.get_running_loop().create_task(
                self._heartbeat_loop(), name="mavlink heartbeat"))
        return self

    async def __aexit__(self, *exc: object) -> None:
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

    def _on_bytes(self, data: bytes) -> None:
        self.last_rx_mono = time.monotonic()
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
        if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == self.compid:
            return
        if self.taps:
            self._tap("in", bytes(msg.get_msgbuf()))
        self.rx_count[mtype] = self.rx_count.get(mtype, 0) + 1
        if mtype == "HEARTBEAT":
            self.heartbeats[(msg.get_srcSystem(), msg.get_srcComponent())] = msg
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
        """Pack with our identity and sequence number and write (never blocks)."""
        self.send_bytes(msg.pack(self.mav))

    def send_values(self, msgid: int, values: Sequence[Any]) -> None:
        """Encode with the fast codec (field values in pymavlink's order) and write: the
        setpoint hot path (about 4x cheaper than building and packing a pymavlink message)."""
        mav = self.mav
        frame = _CODEC.encode(msgid, values, seq=mav.seq, sysid=self.sysid, compid=self.compid)
        mav.seq = (mav.seq + 1) % 256
        self.send_bytes(frame)

    def encode_values(self, msgid: int, values: Sequence[Any]) -> bytes:
        """A frame with our identity and the current sequence number, not sent and the
        number not advanced (safe from another thread: the setpoint watchdog's keep-alive)."""
        return _CODEC.encode(msgid, values, seq=self.mav.seq, sysid=self.sysid,
                             compid=self.compid)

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
