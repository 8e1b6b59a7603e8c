"""The emulator in this process, and MAVLink between it and the controller in memory.

Wiring (the controller side never imports sim_bridge): :class:`InProcessLink` holds a
``SimBridge`` that opened no socket, with one API link whose transport is a list. What the
controller sends is framed exactly as ``MavLink.send_values`` frames it and handed to the
link's ``datagram_received``, so the emulator handles it as it handles a UDP datagram (the
lockstep fast path for the setpoint, COMMAND_LONG / PARAM_* / SET_MESSAGE_INTERVAL through the
bridge's handlers, fault injection included). What the emulator sends comes back as the same
datagrams it would put on the socket; :meth:`InProcessLink.receive` splits them into frames
and decodes, with the codec's struct unpacking (as pymavlink's: float32 fields become the same
Python floats), only the messages the flight reads. Everything else is skipped undecoded.

Simulated time advances only by :meth:`InProcessLink.setpoint` (one lockstep quantum, then
the tick acknowledgement) and :meth:`InProcessLink.idle_quantum` (what the emulator's idle
clock does while no client streams): no sockets, no event loop, no wall clock.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

from quadinv_mav.mavlink.codec import Codec, frame_length
from quadinv_mav.mavlink.dialect import DEFAULT_COMPID, DEFAULT_SYSID

CLIENT_ADDR = ("127.0.0.1", 14540)
"""The controller's address as the emulator sees it (nothing is bound there)."""
READ_MSGS: tuple[str, ...] = (
    "HEARTBEAT", "SYS_STATUS", "SYSTEM_TIME", "ATTITUDE", "ATTITUDE_QUATERNION",
    "LOCAL_POSITION_NED", "HIGHRES_IMU", "ODOMETRY", "EXTENDED_SYS_STATE", "BATTERY_STATUS",
    "AUTOPILOT_VERSION", "STATUSTEXT", "COMMAND_ACK", "PARAM_VALUE")
"""What the flight's listeners read (the telemetry tracker's handlers, the lockstep clock's
tick, command and parameter answers); other messages are not decoded."""


class Message:
    """A decoded message with pymavlink's interface as the flight uses it (``get_type``,
    ``get_srcSystem``, ``get_srcComponent``, ``get_msgId``, fields as attributes): one
    subclass per message id (:func:`message_class`) with its fields as slots."""

    __slots__ = ("_compid", "_sysid")
    _type = ""
    _msgid = -1
    _fields: tuple[str, ...] = ()

    def __init__(self, sysid: int, compid: int, values: Sequence[Any]) -> None:
        self._sysid = sysid
        self._compid = compid
        for name, v in zip(self._fields, values, strict=True):
            setattr(self, name, v)

    def get_type(self) -> str:
        return self._type

    def get_msgId(self) -> int:
        return self._msgid

    def get_srcSystem(self) -> int:
        return self._sysid

    def get_srcComponent(self) -> int:
        return self._compid


def message_class(name: str, msgid: int, fields: tuple[str, ...]) -> type[Message]:
    return type(name, (Message,), {"__slots__": fields, "_type": name, "_msgid": msgid,
                                   "_fields": fields})


Decoders = dict[int, tuple[type[Message], Callable[[bytes], tuple[Any, ...]]]]


@functools.cache
def _decoders() -> tuple[Codec, Decoders]:
    """The codec and, per message id the flight reads, its message class and decoder (built
    once per process: a campaign worker flies many flights)."""
    codec = Codec("common")
    read: Decoders = {}
    for name in READ_MSGS:
        mid = codec.msgid(name)
        read[mid] = (message_class(name, mid, codec.fieldnames(mid)),
                     functools.partial(codec.decode, mid))
    return codec, read


class _Memory:
    """The link's transport: datagrams the emulator sends, in order."""

    def __init__(self) -> None:
        self.datagrams: list[bytes] = []

    def sendto(self, data: bytes, addr: Any = None) -> None:
        self.datagrams.append(data)

    def is_closing(self) -> bool:
        return False


class InProcessLink:
    """The emulator (a socketless ``SimBridge`` of ``config``) and the controller's side of
    its API link (see the module docstring). ``sysid``/``compid``: the controller's identity
    (``MavLink``'s defaults)."""

    def __init__(self, config: Any, *, sysid: int = DEFAULT_SYSID,
                 compid: int = DEFAULT_COMPID) -> None:
        from sim_bridge.bridge import SimBridge, _Link
        from sim_bridge.telemetry import API_RATES_HZ

        if not config.lockstep:
            raise ValueError("an in-process flight is a lockstep flight (SimConfig.lockstep)")
        self.sim = SimBridge(config)
        link = _Link(self.sim, "api", CLIENT_ADDR, API_RATES_HZ)
        self._memory = _Memory()
        link.transport = self._memory  # type: ignore[assignment]
        link.set_interval(2, -1, 0)  # lockstep: every SYSTEM_TIME is a tick (as __aenter__)
        self.sim.links.append(link)
        self.sim.api = link
        self._link = link
        self.sysid = sysid
        self.compid = compid
        self.seq = 0
        self.codec, self._read = _decoders()

    @property
    def autopilot(self) -> Any:
        return self.sim.autopilot

    # --- to the emulator ---------------------------------------------------------------------
    def encode(self, msgid: int, values: Sequence[Any]) -> bytes:
        """One frame with our identity and the next sequence number (``send_values``)."""
        frame = self.codec.encode(msgid, values, seq=self.seq, sysid=self.sysid,
                                  compid=self.compid)
        self.seq = (self.seq + 1) % 256
        return frame

    def send(self, msgid: int, values: Sequence[Any]) -> None:
        """A datagram of one message to the emulator, handled at once (between quanta unless
        it is a lockstep setpoint, which runs its quantum)."""
        self._link.datagram_received(self.encode(msgid, values), CLIENT_ADDR)

    def idle_quantum(self) -> None:
        """One quantum granted by the emulator itself (its idle clock, no tick)."""
        sim = self.sim
        sim.lockstep.release()
        sim.run_quantum()
        sim.mission_link.tick()
        sim.flush()

    # --- from the emulator -------------------------------------------------------------------
    def receive(self) -> list[Message]:
        """The messages the flight reads among what the emulator sent since the last call,
        in order."""
        mem = self._memory
        if not mem.datagrams:
            return []
        datagrams, mem.datagrams = mem.datagrams, []
        out: list[Message] = []
        read = self._read
        for data in datagrams:
            off, n = 0, len(data)
            while off < n:
                ln = frame_length(data, off)
                if ln is None or off + ln > n:
                    break  # the emulator sends whole frames only
                if data[off] == 0xFD:
                    plen = data[off + 1]
                    mid = data[off + 7] | data[off + 8] << 8 | data[off + 9] << 16
                    r = read.get(mid)
                    if r is not None:
                        cls, decode = r
                        out.append(cls(data[off + 5], data[off + 6],
                                       decode(data[off + 10:off + 10 + plen])))
                off += ln
        return out
