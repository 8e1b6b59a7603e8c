"""A recording UDP relay: lets a client that owns its own MAVLink stack (MAVSDK) be logged.

``TapRelay(vehicle_spec, tap)`` opens the vehicle-side connection with this package's
transports and a loopback UDP port for the client (``client_url``, MAVSDK syntax, e.g.
``udpout://127.0.0.1:PORT``); bytes are forwarded both ways unchanged and every whole frame is
handed to ``tap("in" | "out", frame)`` ("out" = from the client to the vehicle), as
:class:`~quadinv_mav.mavlink.link.MavLink` does. Frames are split by their header length
(``codec.frame_length``); bytes that do not start a frame are forwarded but not tapped.
"""

from __future__ import annotations

import socket
from collections.abc import Callable

from quadinv_mav.mavlink.codec import frame_length
from quadinv_mav.mavlink.connection import ConnectionSpec
from quadinv_mav.mavlink.transport import Transport, UdpTransport, make_transport

Tap = Callable[[str, bytes], None]


def split_frames(data: bytes) -> list[bytes]:
    """Whole MAVLink frames at the start of ``data``, back to back (stops at garbage)."""
    out = []
    i = 0
    while i < len(data):
        n = frame_length(data, i)
        if n is None or i + n > len(data):
            break
        out.append(data[i:i + n])
        i += n
    return out


def _free_loopback_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class TapRelay:
    """Async context manager; see the module docstring."""

    def __init__(self, vehicle: ConnectionSpec, tap: Tap) -> None:
        self.tap = tap
        self.port = _free_loopback_port()
        self.vehicle: Transport = make_transport(vehicle, self._from_vehicle)
        self.client = UdpTransport(ConnectionSpec("udpin", "127.0.0.1", self.port),
                                   self._from_client)

    @property
    def client_url(self) -> str:
        """Where the client connects (it sends first; the relay answers its address)."""
        return f"udpout://127.0.0.1:{self.port}"

    def _from_vehicle(self, data: bytes) -> None:
        for f in split_frames(data):
            self.tap("in", f)
        self.client.write(data)

    def _from_client(self, data: bytes) -> None:
        for f in split_frames(data):
            self.tap("out", f)
        self.vehicle.write(data)

    async def __aenter__(self) -> TapRelay:
        await self.client.open()
        try:
            await self.vehicle.open()
        except BaseException:
            await self.client.close()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.vehicle.close()
        await self.client.close()
