"""Helpers shared by the test folders (tests/ is on sys.path through tests/conftest.py)."""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Callable
from typing import Any


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def short_hop_toml(hover_s: float = 1.0) -> str:
    """A mission file's text: 1 m up in 2 s, hover ``hover_s``, land at 0.5 m/s."""
    return f"""
[mission]
name = "short_hop"
description = "1 m up in 2 s, hover {hover_s:g} s, land"

[[mission.segment]]
to_position_ned_m = [0.0, 0.0, -1.0]
duration_s = 2.0

[[mission.segment]]
hover_s = {hover_s!r}

[[mission.segment]]
land = true
speed_m_s = 0.5
"""


class LockstepPause:
    """Drives a lockstep flight's simulated time from a test: fly to a flight state, paused
    there, at a tick (never after so many wall seconds).

    A listener on the flight's link sees each tick acknowledgement right after the flight's
    clock took it, before the control loop steps at that instant. :meth:`fly_until` lets the
    flight go on until a condition holds at such a tick, then holds the setpoint stream
    (``SetpointStream.hold``): armed, the emulator waits for the next setpoint, so simulated
    time stands still at that instant, the state there, until the next :meth:`fly_until` or
    :meth:`resume`. A remote command sent meanwhile is applied between two ticks at that
    instant (``Flight.submit`` runs in the flight's loop, the trajectory starts at the clock's
    time), whatever the broker's round trip took in wall time. ``on_tick`` callables run at
    every tick (per-tick samples of a flight that flies unobserved otherwise).

    The flight's own wall guard on a stream hold (``ControlLoops.hold_guard_s``, 3 s, for a
    MAVLink command whose answer never comes) would end a pause on a starved host: it is
    raised to ``max_pause_s`` for the flight paused from here."""

    def __init__(self, flight: Any, *, max_pause_s: float = 600.0) -> None:
        self.flight = flight
        self.paused = False
        self.on_tick: list[Callable[[], None]] = []
        self._until: Callable[[], bool] | None = None
        self._reached = asyncio.Event()
        self._acks = flight.clock.acks
        flight.loops.hold_guard_s = max_pause_s
        flight.link.add_listener(self._on_message)

    @property
    def mission_ms(self) -> int | None:
        """Whole milliseconds since the mission's first tick at the current tick (the
        instant the next control step runs at), None before the mission."""
        run = self.flight.seq.run
        if run is None:
            return None
        return round((self.flight.clock.now() - run.t0_s) * 1e3)

    def _on_message(self, msg: Any) -> None:
        clock = self.flight.clock
        if msg.get_type() != "SYSTEM_TIME" or clock.acks == self._acks:
            return  # not a tick (the 1 Hz SYSTEM_TIME repeats the quantum's time)
        self._acks = clock.acks
        for sample in self.on_tick:
            sample()
        if self._until is not None and self._until():
            self._until = None
            self.flight.stream.hold()
            self.paused = True
            self._reached.set()

    def resume(self) -> None:
        """Let the flight go on (no pause pending)."""
        self._until = None
        if self.paused:
            self.paused = False
            self.flight.stream.release()

    async def fly_until(self, until: Callable[[], bool] | None = None, *,
                        mission_s: float | None = None, task: asyncio.Future[Any] | None = None,
                        timeout_s: float = 120.0) -> None:
        """Fly on until ``until()`` holds (or the mission time reaches ``mission_s``, whole
        ms) at a tick; paused there. ``task`` (the flight's): its failure or end is raised
        here instead of waiting for the time-out; ``timeout_s`` of wall time only guards a
        hang."""
        if mission_s is not None:
            ms = round(mission_s * 1e3)
            cond = until

            def until() -> bool:
                m = self.mission_ms
                return m is not None and m >= ms and (cond is None or cond())
        assert until is not None
        self._reached.clear()
        self._until = until
        if self.paused:
            self.paused = False
            self.flight.stream.release()
        reached = asyncio.ensure_future(self._reached.wait())
        waits: set[asyncio.Future[Any]] = {reached} if task is None else {reached, task}
        try:
            async with asyncio.timeout(timeout_s):
                await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
        finally:
            reached.cancel()
        if not self._reached.is_set():
            assert task is not None and task.done()
            self._until = None
            task.result()  # the flight's error, if it failed
            raise AssertionError("the flight ended before the condition held")
