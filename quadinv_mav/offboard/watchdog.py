"""A setpoint watchdog thread: keeps the stream alive while the event loop is blocked.

The control step runs on the event loop (in the pacing telemetry's listener), so a step that
blocks (a stalled controller, a long GC pause, a blocking write) stops every asyncio task,
the flight's own watchdog task included. This thread does not need the event loop: when no
setpoint went out for ``late_s`` (wall), it sends one every ``period_s`` itself, straight
on a duplicate of the UDP socket's descriptor, until the loop sends again. It runs whenever
the blocked code lets go of the GIL (sleeps and I/O at once, pure Python within the
interpreter's switch interval, 5 ms); compiled code that never releases it stalls it too.

Only for UDP links (a second writer on a TCP stream or a serial line would interleave bytes
with asyncio's buffered writes) and only on the wall clock (in lockstep, simulated time
stands still while nothing is sent). Its frames do not reach the tlog tap (the tap is not
thread-safe); they are counted in ``DeadlineMonitor.watchdog_sends``.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)

Frame = Callable[[], bytes]
"""Builds the keep-alive frame (MAVLink 2, our identity) at the moment it is sent."""


class StallWatchdog:
    """``start()`` / ``stop()``; ``last_send_wall()`` is the flight's newest send
    (``time.monotonic()``), ``peer()`` the UDP address to send to (None: not known yet)."""

    def __init__(self, sock: Any, peer: Callable[[], tuple[str, int] | None],
                 last_send_wall: Callable[[], float], frame: Frame, *, period_s: float,
                 late_s: float, on_send: Callable[[], None]) -> None:
        # a duplicate descriptor of the link's socket (asyncio's transport socket): same
        # local port, so the autopilot sees one peer; closed on its own at stop()
        self._sock = socket.fromfd(sock.fileno(), sock.family, sock.type, sock.proto)
        self._sock.setblocking(False)
        self._peer = peer
        self._last_send_wall = last_send_wall
        self._frame = frame
        self.period_s = period_s
        self.late_s = late_s
        self._on_send = on_send
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="setpoint watchdog",
                                        daemon=True)
        self.sends = 0

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        self._sock.close()

    def _run(self) -> None:
        last_own = 0.0
        wait = self.late_s
        while not self._stop.wait(wait):
            last = self._last_send_wall()
            now = time.monotonic()
            if last == 0.0 or now - last <= self.late_s:
                # wake when the stream would be late (about every late_s while it flows:
                # few wake-ups, each one a GIL hand-over that the loop would pay for)
                wait = max(self.period_s, last + self.late_s - now + 1e-4) if last else \
                    self.late_s
                continue
            wait = self.period_s  # blocked: one hold setpoint per period
            peer = self._peer()
            if peer is None or now - last_own < 0.9 * self.period_s:
                continue
            try:
                self._sock.sendto(self._frame(), peer)
            except OSError as exc:  # EAGAIN with a full buffer, the link going away
                log.debug("watchdog send: %s", exc)
                continue
            last_own = now
            self.sends += 1
            self._on_send()
            if self.sends == 1:
                log.warning("event loop blocked %.1f ms: the watchdog thread keeps the "
                            "setpoint stream alive (hold setpoints)", (now - last) * 1e3)
