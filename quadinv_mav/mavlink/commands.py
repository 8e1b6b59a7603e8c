"""COMMAND_LONG with ACK: re-sent every 0.5 s like MAVSDK, results named in errors."""

from __future__ import annotations

import math
from typing import Any

from quadinv_mav.errors import LinkError
from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.mavlink.link import MavLink

RESULT_NAMES: dict[int, str] = {
    k: v.name.removeprefix("MAV_RESULT_") for k, v in mavlink2.enums["MAV_RESULT"].items()}


def result_name(result: int) -> str:
    return RESULT_NAMES.get(result, str(result))


def command_name(command: int) -> str:
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else str(command)


async def command_long(link: MavLink, target: Target, command: int, *params: float,
                       retries: int = 4, resend_s: float = 0.5) -> Any:
    """Send a COMMAND_LONG and return its COMMAND_ACK (any result; IN_PROGRESS is waited out).

    Raises :class:`LinkError` when no ACK comes after ``retries`` sends.
    """
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    p = [0.0 if (math.isnan(x) and i >= 7) else x for i, x in enumerate(p)]

    def is_ack(m: Any) -> bool:
        return (m.get_type() == "COMMAND_ACK" and m.command == command
                and m.get_srcSystem() == target.sysid)

    for attempt in range(retries):
        fut = link.expect(is_ack)
        link.send(link.mav.command_long_encode(target.sysid, target.compid, command,
                                               attempt, *p[:7]))
        try:
            while True:
                ack = await _wait(fut, resend_s)
                if ack.result != mavlink2.MAV_RESULT_IN_PROGRESS:
                    return ack
                fut = link.expect(is_ack)
        except TimeoutError:
            continue
        finally:
            fut.cancel()
    raise LinkError(f"{command_name(command)}: no COMMAND_ACK from {target.sysid}/{target.compid} "
                    f"after {retries} tries")


async def _wait(fut: Any, timeout_s: float) -> Any:
    import asyncio
    async with asyncio.timeout(timeout_s):
        return await asyncio.shield(fut)
