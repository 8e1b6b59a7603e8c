"""SET_MESSAGE_INTERVAL for the streams the controller needs, and the rates actually achieved.

Achieved rates are measured from the messages' own timestamps (``time_boot_ms`` or
``time_usec``), so the figure is right on the wall clock and in lockstep alike.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Any

from quadinv_mav.mavlink.commands import command_long, result_name
from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.mavlink.link import MavLink


@dataclass(frozen=True)
class StreamRate:
    name: str
    requested_hz: float
    result: str
    """COMMAND_ACK result (ACCEPTED, UNSUPPORTED, ...) or NO_ACK."""
    achieved_hz: float
    """Measured from message timestamps; 0 when none arrived."""


def message_time_s(msg: Any) -> float | None:
    """The message's own timestamp in seconds, when it has one."""
    t_ms = getattr(msg, "time_boot_ms", None)
    if t_ms is not None:
        return float(t_ms) * 1e-3
    t_us = getattr(msg, "time_usec", None)
    if t_us:
        return float(t_us) * 1e-6
    return None


class RateMeter:
    """Counts messages by type and their timestamp span: rate = (n - 1) / span."""

    def __init__(self, names: set[str]) -> None:
        self.names = names
        self.first: dict[str, float] = {}
        self.last: dict[str, float] = {}
        self.count: dict[str, int] = {}

    def __call__(self, msg: Any) -> None:
        name = msg.get_type()
        if name not in self.names:
            return
        t = message_time_s(msg)
        if t is None:
            return
        if name in self.last and t <= self.last[name]:
            return  # duplicate or reordered
        self.first.setdefault(name, t)
        self.last[name] = t
        self.count[name] = self.count.get(name, 0) + 1

    def rate_hz(self, name: str) -> float:
        n = self.count.get(name, 0)
        span = self.last.get(name, 0.0) - self.first.get(name, 0.0)
        return (n - 1) / span if n > 1 and span > 0 else 0.0


async def set_message_intervals(link: MavLink, target: Target, rates_hz: dict[str, float],
                                *, measure_s: float = 1.0) -> list[StreamRate]:
    """Request each stream at its rate, then measure ``measure_s`` (message time) of traffic."""
    results: dict[str, str] = {}
    for name, hz in rates_hz.items():
        msgid = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")
        interval_us = 1e6 / hz if hz > 0 else -1.0
        try:
            ack = await command_long(link, target, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                                     msgid, interval_us)
            results[name] = result_name(ack.result)
        except Exception as exc:  # reported per stream; the flight decides
            results[name] = f"NO_ACK ({exc})"
    meter = RateMeter(set(rates_hz))
    link.add_listener(meter)
    try:
        await _wait_span(meter, measure_s, timeout_s=max(3.0, 5 * measure_s))
    finally:
        link.remove_listener(meter)
    return [StreamRate(n, hz, results[n], meter.rate_hz(n)) for n, hz in rates_hz.items()]


async def _wait_span(meter: RateMeter, span_s: float, timeout_s: float) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while loop.time() < deadline:
        spans = [meter.last.get(n, 0.0) - meter.first.get(n, 0.0) for n in meter.names]
        if spans and min(spans) >= span_s:
            return
        await asyncio.sleep(0.02)
