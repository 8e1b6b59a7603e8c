"""Reading autopilot parameters by name (PARAM_REQUEST_READ -> PARAM_VALUE), PX4 INT32 decoding."""

from __future__ import annotations

import struct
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


async def read_param(link: MavLink, target: Target, name: str, *, timeout_s: float = 0.5,
                     retries: int = 3) -> float | int | None:
    """The parameter's value, or None when the autopilot does not answer (unknown name)."""
    wanted = name.encode()[:16]

    def match(m: Any) -> bool:
        if m.get_type() != "PARAM_VALUE":
            return False
        pid = m.param_id.encode() if isinstance(m.param_id, str) else bytes(m.param_id)
        return bool(pid.rstrip(b"\0") == wanted)

    for _ in range(retries):
        fut = link.expect(match)
        link.send(link.mav.param_request_read_encode(target.sysid, target.compid, wanted, -1))
        try:
            import asyncio
            async with asyncio.timeout(timeout_s):
                return decode_param_value(await fut)
        except TimeoutError:
            continue
        finally:
            fut.cancel()
    return None


def encode_param_value(value: float | int, param_type: int) -> float:
    """The float that carries ``value`` for ``param_type`` (PX4 bytewise INT32)."""
    if param_type in _INT_TYPES:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


async def set_param(link: MavLink, target: Target, name: str, value: float | int, *,
                    timeout_s: float = 0.5, retries: int = 3) -> float | int | None:
    """PARAM_SET by name (type taken from a PARAM_VALUE read first); the echoed value or None."""
    import asyncio

    wanted = name.encode()[:16]

    def match(m: Any) -> bool:
        if m.get_type() != "PARAM_VALUE":
            return False
        pid = m.param_id.encode() if isinstance(m.param_id, str) else bytes(m.param_id)
        return bool(pid.rstrip(b"\0") == wanted)

    ptype: int | None = None
    for _ in range(retries):
        fut = link.expect(match)
        link.send(link.mav.param_request_read_encode(target.sysid, target.compid, wanted, -1))
        try:
            async with asyncio.timeout(timeout_s):
                ptype = int((await fut).param_type)
                break
        except TimeoutError:
            continue
        finally:
            fut.cancel()
    if ptype is None:
        return None
    for _ in range(retries):
        fut = link.expect(match)
        link.send(link.mav.param_set_encode(target.sysid, target.compid, wanted,
                                            encode_param_value(value, ptype), ptype))
        try:
            async with asyncio.timeout(timeout_s):
                return decode_param_value(await fut)
        except TimeoutError:
            continue
        finally:
            fut.cancel()
    return None
