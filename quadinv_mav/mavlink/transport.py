"""Byte transports on asyncio: UDP (in/out), TCP (client/server) and serial.

Every transport delivers received bytes to ``on_bytes(data)`` from the event loop (no polling,
no blocking reads) and offers ``write(data)``, which never blocks: UDP ``sendto``, TCP and
serial buffered writes. Stream transports (TCP client, serial) reconnect after a loss with
jittered exponential backoff; a TCP server accepts the next client.

``last_source`` is the source address of the bytes being delivered (UDP: ``(host, port)``;
stream and serial transports: None, they have one peer). A UDP transport locked on one peer
(:meth:`UdpTransport.lock_peer`, after discovery) drops datagrams from any other address
(counted in ``foreign_datagrams``) and keeps replying to that peer: a stray sender can no
longer redirect our setpoints to itself.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import os
import random
import termios
from collections.abc import Callable
from typing import Any

from quadinv_mav.errors import LinkError
from quadinv_mav.mavlink.connection import ConnectionSpec

log = logging.getLogger(__name__)

OnBytes = Callable[[bytes], None]

BACKOFF_INITIAL_S = 0.25
BACKOFF_MAX_S = 5.0


def backoff_delays(initial_s: float = BACKOFF_INITIAL_S, max_s: float = BACKOFF_MAX_S,
                   rng: random.Random | None = None) -> Any:
    """Infinite generator of reconnect delays: doubling, capped, with +-25 % jitter."""
    r = rng or random.Random()
    d = initial_s
    while True:
        yield d * r.uniform(0.75, 1.25)
        d = min(d * 2.0, max_s)


def os_error_text(exc: OSError) -> str:
    """What went wrong, never "None": asyncio raises some OSErrors with a message only (no
    errno, ``strerror`` None), e.g. "getaddrinfo() returned empty list"."""
    return exc.strerror or str(exc) or type(exc).__name__


def explain_bind_error(spec: ConnectionSpec, exc: OSError) -> LinkError:
    """A clear message for a failed bind, naming the usual culprits of EADDRINUSE."""
    where = f"{spec.bind_host()}:{spec.port}"
    name = spec.label()
    if exc.errno == errno.EADDRINUSE:
        proto = "u" if spec.kind.startswith("udp") else "t"
        return LinkError(
            f"{name}: address {where} is already in use. Another program is bound to it - "
            f"usually QGroundControl (it listens on 14550 and can grab 14540), MAVROS or "
            f"mavlink-router, MAVProxy, a PX4 SITL of another instance, or a second quadinv-mav. "
            f"Find it with `ss -{proto}lpn 'sport = :{spec.port}'`, stop it or pick another port."
        )
    if exc.errno == errno.EACCES:
        return LinkError(f"{name}: no permission to bind {where} (ports below 1024 need root)")
    if exc.errno == errno.EADDRNOTAVAIL:
        return LinkError(f"{name}: {spec.bind_host()} is not an address of this machine")
    return LinkError(f"{name}: cannot bind {where}: {os_error_text(exc)}")


class Transport:
    """Base: ``open()``, ``write(bytes)``, ``close()``, a ``connected`` flag and byte counters."""

    def __init__(self, spec: ConnectionSpec, on_bytes: OnBytes) -> None:
        self.spec = spec
        self.on_bytes = on_bytes
        self.bytes_in = 0
        self.bytes_out = 0
        self.dropped_writes = 0
        self.last_source: Any = None
        """Source address of the bytes being delivered (None: the one peer of the stream)."""

    @property
    def connected(self) -> bool:
        raise NotImplementedError

    async def open(self) -> None:
        raise NotImplementedError

    def write(self, data: bytes) -> None:
        raise NotImplementedError

    async def close(self) -> None:
        raise NotImplementedError

    def _deliver(self, data: bytes) -> None:
        self.bytes_in += len(data)
        try:
            self.on_bytes(data)
        except Exception:  # a consumer bug must not kill the transport
            log.exception("%s: receive handler failed", self.spec)


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, owner: UdpTransport) -> None:
        self.owner = owner
        self.closed: asyncio.Future[None] = asyncio.get_running_loop().create_future()

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.closed.done():
            self.closed.set_result(None)

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self.owner._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable on udpout while the peer is not up yet: normal, keep going.
        log.debug("%s: %s", self.owner.spec, exc)


class UdpTransport(Transport):
    """``udpin`` binds and replies to the latest sender; ``udpout`` sends to a fixed address."""

    def __init__(self, spec: ConnectionSpec, on_bytes: OnBytes) -> None:
        super().__init__(spec, on_bytes)
        self._tr: asyncio.DatagramTransport | None = None
        self._proto: _UdpProtocol | None = None
        self.peer: tuple[str, int] | None = None
        if spec.kind == "udpout":
            self.peer = (spec.host, spec.port)
        self.locked_peer: tuple[str, int] | None = None
        self.foreign_datagrams = 0
        """Datagrams dropped because they did not come from the locked peer."""

    def lock_peer(self, addr: tuple[str, int]) -> None:
        """Accept datagrams from ``addr`` only and send to it (see module docstring)."""
        self.locked_peer = self.peer = (addr[0], addr[1])

    @property
    def connected(self) -> bool:
        return self._tr is not None and self.peer is not None

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            if self.spec.kind == "udpin":
                tr, proto = await loop.create_datagram_endpoint(
                    lambda: _UdpProtocol(self), local_addr=(self.spec.bind_host(), self.spec.port))
            else:
                tr, proto = await loop.create_datagram_endpoint(
                    lambda: _UdpProtocol(self), remote_addr=None,
                    local_addr=("0.0.0.0", 0))
        except OSError as exc:
            raise explain_bind_error(self.spec, exc) from None
        self._tr, self._proto = tr, proto

    def _on_datagram(self, data: bytes, addr: tuple[Any, int]) -> None:
        source = (addr[0], addr[1])
        locked = self.locked_peer
        if locked is not None:
            if source != locked:
                self.foreign_datagrams += 1
                return
        elif self.spec.kind == "udpin":
            self.peer = source
        self.last_source = source
        self._deliver(data)

    def write(self, data: bytes) -> None:
        if self._tr is None or self.peer is None:
            self.dropped_writes += 1
            return
        self._tr.sendto(data, self.peer)
        self.bytes_out += len(data)

    async def close(self) -> None:
        """Close and wait until the socket is released (asyncio closes it a loop iteration
        later), so the same port can be bound again right after ``async with`` ends."""
        if self._tr is not None:
            self._tr.close()
            self._tr = None
            if self._proto is not None:
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(1.0):
                        await asyncio.shield(self._proto.closed)
                self._proto = None


class _StreamProtocol(asyncio.Protocol):
    def __init__(self, owner: StreamTransport) -> None:
        self.owner = owner

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.owner._attach(transport)  # type: ignore[arg-type]

    def data_received(self, data: bytes) -> None:
        self.owner._deliver(data)

    def connection_lost(self, exc: Exception | None) -> None:
        self.owner._detach(self, exc)


class StreamTransport(Transport):
    """TCP client (reconnects with backoff) or TCP server (serves the newest client)."""

    def __init__(self, spec: ConnectionSpec, on_bytes: OnBytes) -> None:
        super().__init__(spec, on_bytes)
        self._tr: asyncio.WriteTransport | None = None
        self._server: asyncio.Server | None = None
        self._reconnect: asyncio.Task[None] | None = None
        self._closing = False
        self.reconnects = 0

    @property
    def connected(self) -> bool:
        return self._tr is not None

    def _attach(self, tr: asyncio.WriteTransport) -> None:
        if self._tr is not None and self.spec.kind == "tcpin":
            self._tr.close()  # one client at a time: the newest wins
        self._tr = tr
        log.info("%s: connected", self.spec)

    def _detach(self, proto: _StreamProtocol, exc: Exception | None) -> None:
        self._tr = None
        log.warning("%s: connection lost%s", self.spec, f" ({exc})" if exc else "")
        if self.spec.kind == "tcpout" and not self._closing:
            self._reconnect = asyncio.get_running_loop().create_task(
                self._reconnect_loop(), name=f"reconnect {self.spec}")

    async def _connect_once(self) -> None:
        loop = asyncio.get_running_loop()
        await loop.create_connection(lambda: _StreamProtocol(self), self.spec.host, self.spec.port)

    async def _reconnect_loop(self) -> None:
        for delay in backoff_delays():
            if self._closing:
                return
            await asyncio.sleep(delay)
            try:
                await self._connect_once()
                self.reconnects += 1
                return
            except OSError as exc:
                log.info("%s: reconnect failed (%s), retrying", self.spec, exc.strerror or exc)

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        if self.spec.kind == "tcpin":
            try:
                self._server = await loop.create_server(
                    lambda: _StreamProtocol(self), self.spec.bind_host(), self.spec.port)
            except OSError as exc:
                raise explain_bind_error(self.spec, exc) from None
            return
        try:
            await self._connect_once()
        except OSError as exc:
            raise LinkError(f"{self.spec.label()}: cannot connect to {self.spec.host}:"
                            f"{self.spec.port}: {os_error_text(exc)} (is the autopilot or "
                            "simulator running?)"
                            ) from None

    def write(self, data: bytes) -> None:
        if self._tr is None:
            self.dropped_writes += 1
            return
        self._tr.write(data)
        self.bytes_out += len(data)

    async def close(self) -> None:
        self._closing = True
        if self._reconnect is not None:
            self._reconnect.cancel()
        if self._tr is not None:
            self._tr.close()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()


_BAUDS = {b: getattr(termios, f"B{b}") for b in (
    9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000,
    1500000, 2000000, 3000000) if hasattr(termios, f"B{b}")}


class SerialTransport(Transport):
    """A serial device in raw mode, read through ``loop.add_reader`` (non-blocking fd)."""

    def __init__(self, spec: ConnectionSpec, on_bytes: OnBytes) -> None:
        super().__init__(spec, on_bytes)
        self._fd: int | None = None
        self._closing = False
        self._reconnect: asyncio.Task[None] | None = None

    @property
    def connected(self) -> bool:
        return self._fd is not None

    def _open_fd(self) -> int:
        if self.spec.baud not in _BAUDS:
            raise LinkError(f"{self.spec.label()}: unsupported baud {self.spec.baud} "
                            f"(supported: {', '.join(map(str, sorted(_BAUDS)))})")
        fd = os.open(self.spec.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            attrs = termios.tcgetattr(fd)
            speed = _BAUDS[self.spec.baud]
            attrs[0] = 0  # iflag: raw
            attrs[1] = 0  # oflag
            attrs[2] = termios.CS8 | termios.CREAD | termios.CLOCAL
            attrs[3] = 0  # lflag
            attrs[4] = attrs[5] = speed
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
        except termios.error:
            pass  # a pty or a USB CDC device that ignores line settings
        return fd

    async def open(self) -> None:
        try:
            self._fd = self._open_fd()
        except OSError as exc:
            raise LinkError(f"{self.spec.label()}: cannot open {self.spec.device}: "
                            f"{exc.strerror or exc}") from None
        asyncio.get_running_loop().add_reader(self._fd, self._readable)

    def _readable(self) -> None:
        assert self._fd is not None
        try:
            data = os.read(self._fd, 4096)
        except BlockingIOError:
            return
        except OSError as exc:
            self._lost(exc)
            return
        if not data:
            self._lost(None)
            return
        self._deliver(data)

    def _lost(self, exc: Exception | None) -> None:
        loop = asyncio.get_running_loop()
        if self._fd is not None:
            loop.remove_reader(self._fd)
            os.close(self._fd)
            self._fd = None
        log.warning("%s: device lost (%s)", self.spec, exc)
        if not self._closing:
            self._reconnect = loop.create_task(self._reconnect_loop(),
                                               name=f"reconnect {self.spec}")

    async def _reconnect_loop(self) -> None:
        for delay in backoff_delays():
            await asyncio.sleep(delay)
            if self._closing:
                return
            try:
                await self.open()
                return
            except LinkError as exc:
                log.info("%s", exc)

    def write(self, data: bytes) -> None:
        if self._fd is None:
            self.dropped_writes += 1
            return
        try:
            n = os.write(self._fd, data)
        except BlockingIOError:
            n = 0
        except OSError as exc:
            self._lost(exc)
            return
        if n < len(data):
            self.dropped_writes += 1  # UART buffer full: a stale setpoint is worse than none
        self.bytes_out += n

    async def close(self) -> None:
        self._closing = True
        if self._reconnect is not None:
            self._reconnect.cancel()
        if self._fd is not None:
            asyncio.get_running_loop().remove_reader(self._fd)
            os.close(self._fd)
            self._fd = None


def make_transport(spec: ConnectionSpec, on_bytes: OnBytes) -> Transport:
    if spec.kind in ("udpin", "udpout"):
        return UdpTransport(spec, on_bytes)
    if spec.kind in ("tcpin", "tcpout"):
        return StreamTransport(spec, on_bytes)
    return SerialTransport(spec, on_bytes)
