"""Connection strings in pymavlink and MAVSDK syntax, parsed into one normalized form.

Accepted (``HOST`` may be empty for "all interfaces" on a listening end):

=======================  ==========================  ===================================
pymavlink                MAVSDK                      meaning
=======================  ==========================  ===================================
``udpin:HOST:PORT``      ``udpin://HOST:PORT``       bind HOST:PORT, reply to the sender
``udp:HOST:PORT``        ``udp://HOST:PORT``         same as udpin (both libraries' legacy)
``udpout:HOST:PORT``     ``udpout://HOST:PORT``      send to HOST:PORT from an ephemeral port
``tcp:HOST:PORT``        ``tcp://`` / ``tcpout://``  connect to a TCP server
``tcpin:HOST:PORT``      ``tcpin://HOST:PORT``       accept one TCP client
``/dev/ttyUSB0[,BAUD]``  ``serial:///dev/X[:BAUD]``  serial device (default 57600 baud);
                                                     the bare form also takes ``:BAUD``
=======================  ==========================  ===================================

:func:`parse_connection` raises :class:`~quadinv_mav.errors.LinkError` with the accepted forms
on anything else, quoting the scheme the user typed (``udp``, not the ``udpin`` it means).
``str(spec)`` is the normalized MAVSDK-style form, ``spec.label()`` the text as given (what
error messages quote);
:meth:`ConnectionSpec.pymavlink` and :meth:`ConnectionSpec.mavsdk` give each library's string.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from typing import Literal

from quadinv_mav.errors import LinkError

Kind = Literal["udpin", "udpout", "tcpout", "tcpin", "serial"]
DEFAULT_BAUD = 57600
MIN_BAUD, MAX_BAUD = 50, 20_000_000

_FORMS = (
    "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, /dev/ttyX,BAUD "
    "(pymavlink) or udpin://HOST:PORT, udpout://HOST:PORT, tcpout://HOST:PORT, "
    "tcpin://HOST:PORT, serial:///dev/ttyX:BAUD (MAVSDK)"
)
_ALIASES: dict[str, Kind] = {
    "udp": "udpin", "udpin": "udpin", "udpout": "udpout",
    "tcp": "tcpout", "tcpout": "tcpout", "tcpin": "tcpin",
    "serial": "serial",
}
_SERIAL_RE = re.compile(r"^(/dev/|COM)\S")


@dataclass(frozen=True)
class ConnectionSpec:
    """A parsed connection: transport kind, host/port for sockets, device/baud for serial."""

    kind: Kind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD
    given: str = field(default="", compare=False, repr=False)
    """The connection string as the user typed it ("" when built in code)."""

    def label(self) -> str:
        """The connection as the user wrote it, for messages (else the normalized form)."""
        return self.given or str(self)

    @property
    def listens(self) -> bool:
        return self.kind in ("udpin", "tcpin")

    def bind_host(self) -> str:
        return self.host or "0.0.0.0"

    def mavsdk(self) -> str:
        """MAVSDK 2.x/3.x syntax (``udpin://0.0.0.0:14540``)."""
        if self.kind == "serial":
            return f"serial://{self.device}:{self.baud}"
        host = self.bind_host() if self.listens else self.host
        return f"{self.kind}://{host}:{self.port}"

    def pymavlink(self) -> str:
        """pymavlink ``mavutil.mavlink_connection`` syntax (``udpin:0.0.0.0:14540``)."""
        if self.kind == "serial":
            return f"{self.device},{self.baud}"
        kind = "tcp" if self.kind == "tcpout" else self.kind
        host = self.bind_host() if self.listens else self.host
        return f"{kind}:{host}:{self.port}"

    def __str__(self) -> str:
        return self.mavsdk()


def _port(text: str, url: str) -> int:
    if not text.isdigit() or not 0 < int(text) < 65536:
        raise LinkError(f"connection {url!r}: port {text!r} is not a number in 1..65535")
    return int(text)


def _host_port(rest: str, url: str, kind: Kind, scheme: str, sep: str) -> ConnectionSpec:
    """``HOST:PORT`` after ``scheme`` + ``sep`` (``:`` or ``://``); messages quote what the user
    typed."""
    host, colon, port = rest.rpartition(":")
    if not colon:
        hint = ""
        if rest.isdigit() and kind in ("udpin", "tcpin"):
            example = f"{scheme}://:{rest}" if sep == "://" else f"{scheme}:0.0.0.0:{rest}"
            hint = f" (to listen on every interface: {example})"
        raise LinkError(f"connection {url!r}: expected HOST:PORT after {scheme}{sep}{hint}")
    host = host.strip("[]")
    if not host and kind in ("udpout", "tcpout"):
        raise LinkError(f"connection {url!r}: {scheme} needs a host to send to")
    return ConnectionSpec(kind, host=host, port=_port(port, url))


def _serial(rest: str, url: str, baud_seps: str) -> ConnectionSpec:
    """``DEVICE[<sep>BAUD]``: the baud is the digits after the last of ``baud_seps`` (a
    device path may hold a colon itself, e.g. ``/dev/serial/by-path/pci-0000:00:14.0-...``)."""
    dev, baud = rest, ""
    for sep in baud_seps:
        head, found, tail = rest.rpartition(sep)
        if found and tail.isdigit():
            dev, baud = head, tail
            break
    if not dev:
        raise LinkError(f"connection {url!r}: no serial device")
    b = int(baud) if baud else DEFAULT_BAUD
    if not MIN_BAUD <= b <= MAX_BAUD:
        raise LinkError(f"connection {url!r}: baud {b} out of range {MIN_BAUD}..{MAX_BAUD}")
    return ConnectionSpec("serial", device=dev, baud=b)


def parse_connection(url: str, *, baud: int | None = None) -> ConnectionSpec:
    """Parse a pymavlink or MAVSDK connection string; ``baud`` overrides a serial rate."""
    text = url.strip()
    if not text:
        raise LinkError(f"empty connection string; expected one of: {_FORMS}")
    if "://" in text:
        scheme, rest = text.split("://", 1)
        kind = _ALIASES.get(scheme.lower())
        if kind is None:
            raise LinkError(
                f"connection {url!r}: unknown scheme {scheme!r}; expected one of: {_FORMS}")
        spec = (_serial(rest, url, ":") if kind == "serial"
                else _host_port(rest, url, kind, scheme, "://"))
    elif _SERIAL_RE.match(text):
        spec = _serial(text, url, ",:")
    else:
        scheme, sep, rest = text.partition(":")
        kind = _ALIASES.get(scheme.lower())
        if not sep or kind is None or kind == "serial":
            raise LinkError(f"connection {url!r} not understood; expected one of: {_FORMS}")
        spec = _host_port(rest, url, kind, scheme, ":")
    if baud is not None:
        if spec.kind != "serial":
            raise LinkError(f"connection {url!r}: a baud rate only applies to a serial device")
        if not MIN_BAUD <= baud <= MAX_BAUD:
            raise LinkError(f"connection {url!r}: baud {baud} out of range "
                            f"{MIN_BAUD}..{MAX_BAUD}")
        spec = ConnectionSpec("serial", device=spec.device, baud=baud)
    return dataclasses.replace(spec, given=text)
