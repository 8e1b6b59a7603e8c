"""Reading autopilot parameters by name (PARAM_REQUEST_READ -> PARAM_VALUE), PX4 INT32 decoding."""

from __future__ import annotations

import asyncio
import struct
from collections.abc import Callable
from typing import Any

from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.mavlink.link import MavLink

_INT_TYPES = {mavlink2.MAV_PARAM_TYPE_INT8, mavlink2.MAV_PARAM_TYPE_INT16,
              mavlink2.MAV_PARAM_TYPE_INT32, mavlink2.MAV_PARAM_TYPE_UINT8,
              mavlink2.MAV_PARAM_TYPE_UINT16, mavlink2.MAV_PARAM_TYPE_UINT32}


def decode_param_value(msg: Any) -> float | int:
    """PX4 sends integers bytewise in the float field (int 2 travels as 2.8e-45)."""
    if msg.param_type in _INT_TYPES:
        return int(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
    return float(msg.param_value)


def _param_value_of(name: str) -> tuple[bytes, Callable[[Any], bool]]:
    """The wire name (at most 16 bytes) and a predicate for its PARAM_VALUE."""
    wanted = name.encode()[:16]

    def match(m: Any) -> bool:
        if m.get_type() != "PARAM_VALUE":
            return False
        pid = m.param_id.encode() if isinstance(m.param_id, str) else bytes(m.param_id)
        return bool(pid.rstrip(b"\0") == wanted)

    return wanted, match


async def _request(link: MavLink, msg: Any, match: Callable[[Any], bool], timeout_s: float,
                   retries: int, on_sent: Callable[[], None] | None = None) -> Any | None:
    """Send ``msg`` up to ``retries`` times; the first reply matching, or None. ``on_sent``
    runs right after the first send."""
    for i in range(retries):
        fut = link.expect(match)
        link.send(msg)
        if i == 0 and on_sent is not None:
            on_sent()
        try:
            async with asyncio.timeout(timeout_s):
                return await fut
        except TimeoutError:
            continue
        finally:
            fut.cancel()
    return None


async def read_param(link: MavLink, target: Target, name: str, *, timeout_s: float = 0.5,
                     retries: int = 3) -> float | int | None:
    """The parameter's value, or None when the autopilot does not answer (unknown name)."""
    wanted, match = _param_value_of(name)
    reply = await _request(
        link, link.mav.param_request_read_encode(target.sysid, target.compid, wanted, -1),
        match, timeout_s, retries)
    return None if reply is None else decode_param_value(reply)


def encode_param_value(value: float | int, param_type: int) -> float:
    """The float that carries ``value`` for ``param_type`` (PX4 bytewise INT32)."""
    if param_type in _INT_TYPES:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


async def read_param_type(link: MavLink, target: Target, name: str, *, timeout_s: float = 0.5,
                          retries: int = 3) -> int | None:
    """The parameter's MAV_PARAM_TYPE, or None when the autopilot does not answer."""
    wanted, match = _param_value_of(name)
    reply = await _request(
        link, link.mav.param_request_read_encode(target.sysid, target.compid, wanted, -1),
        match, timeout_s, retries)
    return None if reply is None else int(reply.param_type)


async def set_param(link: MavLink, target: Target, name: str, value: float | int, *,
                    timeout_s: float = 0.5, retries: int = 3, param_type: int | None = None,
                    on_sent: Callable[[], None] | None = None) -> float | int | None:
    """PARAM_SET by name; the echoed value or None. The type is taken from a PARAM_VALUE read
    first unless ``param_type`` is given (then the PARAM_SET is the first thing sent, and
    ``on_sent`` runs right after it: a lockstep stream held for it can flow again)."""
    wanted, match = _param_value_of(name)
    if param_type is None:
        param_type = await read_param_type(link, target, name, timeout_s=timeout_s,
                                           retries=retries)
        if param_type is None:
            return None
    ptype = param_type
    reply = await _request(
        link, link.mav.param_set_encode(target.sysid, target.compid, wanted,
                                        encode_param_value(value, ptype), ptype),
        match, timeout_s, retries, on_sent)
    return None if reply is None else decode_param_value(reply)
