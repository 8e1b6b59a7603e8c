"""The flight's injected clock: wall time against a real vehicle, simulated time in lockstep.

Both clocks offer ``now() -> s``, ``sleep(s)`` and ``wait_tick(timeout_s) -> bool``, the pacing
of the control loop:

* :class:`WallClock`: ``time.monotonic()``; a tick is the arrival of the pacing telemetry
  message (``trigger()``, called by the telemetry tracker), so a setpoint follows fresh state
  by microseconds; without one the tick comes at the deadline (``False``).
* :class:`LockstepClock`: the emulator's simulated time, from the ``time_boot_ms`` of each
  SYSTEM_TIME tick acknowledgement (docs/ARCHITECTURE.md); a tick is the next acknowledgement
  that advances the time (the periodic 1 Hz SYSTEM_TIME carries the same time and is not a
  second tick), ``timeout_s`` is a wall-time guard. ``wait_grant`` is the lockstep loop's
  wait: one tick per setpoint, with late acknowledgements of re-sent setpoints matched.
"""

from __future__ import annotations

import asyncio
import time
from collections import deque
from typing import Any

STEP_LOG = 4096
"""Tick-to-tick steps a LockstepClock keeps (the pre-stream's rate check reads them)."""


class WallClock:
    lockstep = False

    def __init__(self) -> None:
        self._t0 = time.monotonic()
        self._event = asyncio.Event()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def trigger(self) -> None:
        self._event.set()

    def on_message(self, msg: Any) -> None:
        """Wall time ignores message times."""

    async def sleep(self, seconds: float, wall_timeout_s: float | None = None) -> None:
        await asyncio.sleep(seconds)

    async def wait_tick(self, timeout_s: float) -> bool:
        if not self._event.is_set():
            try:
                async with asyncio.timeout(max(timeout_s, 0.0)):
                    await self._event.wait()
            except TimeoutError:
                return False
        self._event.clear()
        return True


class LockstepClock:
    lockstep = True

    def __init__(self) -> None:
        self._t_s = 0.0
        self._event = asyncio.Event()
        self._sleepers: list[tuple[float, asyncio.Event]] = []
        self.acks = 0
        self.steps_s: deque[float] = deque(maxlen=STEP_LOG)
        """Simulated time from each tick acknowledgement to the next (the newest STEP_LOG):
        one quantum each, unless the emulator granted itself time in between."""
        self.resends_in_flight = 0
        """Setpoints re-sent after a tick timeout whose acknowledgement may still come (if
        the first one was only late, not lost): :meth:`wait_grant` waits them out."""

    def now(self) -> float:
        return self._t_s

    def trigger(self) -> None:
        """Telemetry does not pace the loop in lockstep."""

    def on_message(self, msg: Any) -> None:
        if msg.get_type() != "SYSTEM_TIME":
            return
        t = msg.time_boot_ms * 1e-3
        if t <= self._t_s:
            # the 1 Hz SYSTEM_TIME stream repeats the quantum's time: one tick per quantum,
            # or every extra setpoint would grant an extra quantum and the state would lag
            return
        if self.acks:
            self.steps_s.append(t - self._t_s)
        self._t_s = t
        self.acks += 1
        self._event.set()
        if self._sleepers:
            due = [s for s in self._sleepers if s[0] <= self._t_s]
            for s in due:
                s[1].set()
                self._sleepers.remove(s)

    async def sleep(self, seconds: float, wall_timeout_s: float | None = None) -> None:
        """Until ``seconds`` of simulated time passed, or ``wall_timeout_s`` (default: as long)
        of wall time, whichever comes first (the heartbeat must go out even while simulated
        time stands still)."""
        ev = asyncio.Event()
        entry = (self._t_s + seconds, ev)
        self._sleepers.append(entry)
        try:
            async with asyncio.timeout(seconds if wall_timeout_s is None else wall_timeout_s):
                await ev.wait()
        except TimeoutError:
            pass
        finally:
            if entry in self._sleepers:
                self._sleepers.remove(entry)

    async def wait_tick(self, timeout_s: float) -> bool:
        if not self._event.is_set():
            try:
                async with asyncio.timeout(timeout_s):
                    await self._event.wait()
            except TimeoutError:
                if not self._event.is_set():
                    return False
                # the acknowledgement was parsed in the same loop iteration as the timer
                # fired (a stalled process): it did come, do not re-send
        self._event.clear()
        return True

    def resync(self) -> None:
        """Make the next :meth:`wait_grant` wait for one tick more than it knows of (at most
        ``timeout_s`` of wall time when none comes). While disarmed, the emulator grants
        itself time when no setpoint came for 20 ms of wall time (a stalled process): that
        tick is taken for ours, and a second setpoint stays in flight. Called on arming
        (from then on only setpoints grant time), it drains such a setpoint before the
        mission instead of the whole mission flying on a state a quantum old."""
        self.resends_in_flight += 1

    async def wait_grant(self, timeout_s: float) -> bool:
        """Right after sending one setpoint: until as many ticks came as setpoints are in
        flight (that one and every re-sent one whose acknowledgement may still come): True,
        and exactly nothing is in flight when the next setpoint goes out.

        ``False``: no tick at all within ``timeout_s``; the caller re-sends, and the re-send
        is counted in :attr:`resends_in_flight`. If the first setpoint was only late, its
        acknowledgement and the re-send's both come and both are waited for here (ticks are
        counted, so two parsed in one loop iteration count twice), instead of a second
        setpoint staying in flight and the state being a quantum older from then on. If it
        was lost, the wait for the missing tick times out and nothing more is in flight.
        """
        want = self.acks + 1 + self.resends_in_flight
        first = self.acks
        while self.acks < want:
            if await self.wait_tick(timeout_s):
                continue
            if self.acks == first:
                self.resends_in_flight += 1
                return False
            break  # some came: the missing ones were lost
        self.resends_in_flight = 0
        self._event.clear()  # ticks already counted
        return True

Clock = WallClock | LockstepClock
