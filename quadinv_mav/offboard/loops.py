"""The flight's loops: the control loop (lockstep or wall clock), the watchdog task, the stall
watchdog thread. They pace the steps and send; what a step computes is the flight's
(``Flight._step``), what it sends leaves through ``Flight._send`` (the setpoint stream).

- Lockstep: one setpoint per granted quantum; a control step every period, the last setpoint
  re-sent between steps; a held stream (a command taking effect at this simulated instant)
  waits with a wall-time guard; no tick acknowledgement for ``lockstep_silence_s`` of wall
  time ends the flight (simulated time would stand still for ever).
- Wall clock: the pacing telemetry message steps and sends right in its listener
  (:meth:`ControlLoops.on_pacing`, no task switch between fresh state and setpoint); the
  fallback loop steps on the newest (older) state when it is late by a quarter period.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from typing import TYPE_CHECKING, Any

from quadinv_mav.errors import FlightError
from quadinv_mav.offboard.clock import LockstepClock
from quadinv_mav.offboard.sequence import State
from quadinv_mav.offboard.watchdog import StallWatchdog

if TYPE_CHECKING:
    from quadinv_mav.offboard.flight import Flight

log = logging.getLogger(__name__)

_CONNECT = State.CONNECT
STREAM_HOLD_GUARD_S = 3.0
"""Lockstep: the longest wall time the stream stays held for a command (held until the command
is sent, so that it takes effect at that quantum; its answer comes while the stream flows)."""


class ControlLoops:
    def __init__(self, flight: Flight) -> None:
        self.f = flight
        self.period_s = 1.0 / flight.cfg.params.rate_hz
        self.stop = False
        self.tasks: list[asyncio.Task[Any]] = []
        self._next_control_t = -math.inf
        self.hold_guard_s = STREAM_HOLD_GUARD_S
        """Lockstep: the longest wall time a stream hold lasts before streaming on (a test
        that pauses a lockstep flight by holding the stream raises it)."""

    def on_pacing(self) -> None:
        """Wall clock: the pacing telemetry message just arrived; step and send right here.
        At most one step per quarter period; the control loop task covers late or missing
        telemetry."""
        f = self.f
        if self.stop or f.seq.machine.state is _CONNECT or f.autopilot.target is None:
            return
        if time.monotonic() - f.stream.last_send_wall < 0.25 * self.period_s:
            return
        t = f.clock.now()
        f._send(f._step(t), t, pace=True, fresh=True)

    async def control_loop(self) -> None:
        f = self.f
        if not f.clock.lockstep:
            await self._wall_fallback_loop()
            return
        clock, period = f.clock, self.period_s
        assert isinstance(clock, LockstepClock)
        tick_timeout = f.p.tick_timeout_s
        gate, stream = f.stream.gate, f.stream
        silent_since, silence_s = 0.0, f.p.lockstep_silence_s
        while not self.stop:
            if not gate.is_set():
                # a command is taking effect at this simulated instant (stream.hold); a
                # wall-time guard keeps the stream alive if its answer never comes
                try:
                    async with asyncio.timeout(self.hold_guard_s):
                        await gate.wait()
                except TimeoutError:
                    log.warning("lockstep stream held %.1f s for a command: streaming on",
                                self.hold_guard_s)
                if self.stop:
                    break
            t = clock.now()
            if clock.acks == 0:
                f._send(stream.idle, t, pace=False)  # no simulated time yet
            elif t >= self._next_control_t - 1e-9:
                self._next_control_t = (t + period if self._next_control_t == -math.inf
                                        or t - self._next_control_t > period
                                        else self._next_control_t + period)
                sp = f._step(t)
                f._send(sp, t, pace=True)
            else:
                f._send(stream.last_sp, t, pace=False)  # lockstep: hold between steps
            if not await clock.wait_grant(tick_timeout):
                # a lost setpoint (or a stalled emulator): send again; if it was only late,
                # wait_grant waits for both acknowledgements, so one setpoint stays in flight
                log.debug("no tick acknowledgement within %.2f s: re-sending", tick_timeout)
                now_wall = time.monotonic()
                silent_since = silent_since or now_wall
                if now_wall - silent_since > silence_s:
                    # simulated time would stand still for ever: nothing, staleness
                    # included, could end the flight
                    raise FlightError(
                        f"lockstep: no tick acknowledgement for {silence_s:g} s of wall "
                        "time: the emulator stopped (or is no longer in --lockstep)")
            else:
                silent_since = 0.0

    async def _wall_fallback_loop(self) -> None:
        """Wall clock: steps come from :meth:`on_pacing`; when the pacing telemetry is late
        by a quarter period, step on the newest (older) state so the stream keeps its rate."""
        f, period = self.f, self.period_s
        while not self.stop:
            due = f.stream.last_send_wall + 1.25 * period
            wait = due - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
                continue
            t = f.clock.now()
            f._send(f._step(t), t, pace=True)
            await asyncio.sleep(0)

    async def watchdog(self) -> None:
        f = self.f
        deadline = f.p.deadline_factor * self.period_s
        while not self.stop:
            await asyncio.sleep(deadline)
            last = f.stream.last_send_wall
            if self.stop or last == 0.0:
                continue
            late = time.monotonic() - last
            if late > max(deadline, 0.005) * 2 and not f.clock.lockstep:
                sp = f.stream.hover if f.seq.machine.state.flying else f.stream.idle
                f._send(sp, f.clock.now(), pace=False)
                f.monitor.watchdog_sends += 1
                if f.monitor.watchdog_sends == 1:
                    log.warning("control loop late by %.1f ms: watchdog sent a hold setpoint",
                                late * 1e3)

    def start_stall_watchdog(self) -> StallWatchdog | None:
        """Wall clock over UDP: the thread that keeps the stream alive while the event loop
        is blocked (offboard/watchdog.py); None otherwise."""
        f = self.f
        udp = None if f.clock.lockstep else f.link.udp_socket()
        if udp is None:
            return None
        sock, peer = udp
        mon = f.monitor

        def counted() -> None:
            mon.watchdog_sends += 1

        def frame() -> bytes:
            return f.stream.keepalive_frame(f.seq.machine.state.flying, f.clock.now())

        wd = StallWatchdog(sock, peer, lambda: f.stream.last_send_wall, frame,
                           period_s=self.period_s,
                           late_s=2 * max(f.p.deadline_factor * self.period_s, 0.005),
                           on_send=counted)
        wd.start()
        return wd
