"""Deadline monitor of the setpoint stream: missed periods, period jitter, latency.

``record_send(t_clock, t_wall, latency_s)`` is called for every setpoint sent. A gap between
two sends longer than ``deadline_factor`` periods on the flight's clock counts as
``gap / period - 1`` missed periods (rounded down, at least one). Period jitter
``|interval - period|`` is measured on the wall clock when the flight runs on it
(``wall_jitter``), on the flight clock in lockstep (where wall intervals only say how fast the
simulation runs); the telemetry-to-setpoint latency is wall time.

:meth:`DeadlineMonitor.late_note` says when to log missed deadlines (:class:`LateLog`): the first
at once, then one line with the count at growing intervals (2, 4, ... up to 60 s of wall time),
not a line every second; the flight's summary has the total.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DeadlineStats:
    sent: int
    missed_deadlines: int
    rate_hz: float
    """Setpoints per second of flight clock."""
    jitter_p50_ms: float
    jitter_p99_ms: float
    latency_p50_us: float
    latency_p99_us: float
    watchdog_sends: int


class LateLog:
    """Rate limit of the missed-deadline warning: the first miss at once, then at most one
    line per interval, the interval doubling from ``first_s`` to ``max_s`` (wall seconds)."""

    def __init__(self, first_s: float = 2.0, max_s: float = 60.0) -> None:
        self.first_s = first_s
        self.max_s = max_s
        self.reported = 0
        self.lines = 0
        self._last_wall = -math.inf
        self._interval_s = first_s

    def note(self, missed: int, deadline_s: float, wall_s: float) -> str | None:
        """The line to log now, or None (nothing new, or too soon after the last one)."""
        if missed <= self.reported:
            return None
        if self.lines == 0:
            text = (f"setpoint stream late: {missed} missed deadline{'s' if missed > 1 else ''}"
                    f" (deadline {deadline_s * 1e3:.1f} ms); further misses are counted and "
                    "reported at growing intervals")
        elif wall_s - self._last_wall >= self._interval_s:
            text = (f"setpoint stream late: {missed - self.reported} more missed deadlines in "
                    f"the last {wall_s - self._last_wall:.0f} s ({missed} in total)")
            self._interval_s = min(self._interval_s * 2.0, self.max_s)
        else:
            return None
        self.reported = missed
        self.lines += 1
        self._last_wall = wall_s
        return text


class DeadlineMonitor:
    def __init__(self, period_s: float, deadline_factor: float, capacity: int = 1 << 20,
                 *, wall_jitter: bool = True) -> None:
        self.wall_jitter = wall_jitter
        self.period_s = period_s
        self.deadline_s = period_s * deadline_factor
        self.capacity = capacity
        self.t_first: float | None = None
        self.t_last: float | None = None
        self.wall_last: float | None = None
        self.sent = 0
        self.missed = 0
        self.watchdog_sends = 0
        self._intervals: list[float] = []
        self._latency: list[float] = []
        self.late_log = LateLog()

    def record_send(self, t_clock: float, t_wall: float, latency_s: float | None = None,
                    *, pace: bool = True) -> None:
        """One setpoint out; ``pace=False`` for extra sends that are not loop periods."""
        self.sent += 1
        if not pace:
            return
        if self.t_last is not None:
            gap = t_clock - self.t_last
            if gap > self.deadline_s:
                self.missed += max(1, math.floor(gap / self.period_s) - 1)
        if self.wall_last is not None and len(self._intervals) < self.capacity:
            assert self.t_last is not None
            self._intervals.append(t_wall - self.wall_last if self.wall_jitter
                                   else t_clock - self.t_last)
        if latency_s is not None and len(self._latency) < self.capacity:
            self._latency.append(latency_s)
        if self.t_first is None:
            self.t_first = t_clock
        self.t_last = t_clock
        self.wall_last = t_wall

    def late_note(self, wall_s: float) -> str | None:
        """The missed-deadline line to log after a send at ``wall_s``, if one is due."""
        return self.late_log.note(self.missed, self.deadline_s, wall_s)

    def overdue(self, t_clock: float) -> bool:
        return self.t_last is not None and t_clock - self.t_last > self.deadline_s

    def stats(self) -> DeadlineStats:
        span = (self.t_last or 0.0) - (self.t_first or 0.0)
        n_paced = len(self._intervals) + (1 if self.t_first is not None else 0)
        rate = (n_paced - 1) / span if span > 0 and n_paced > 1 else 0.0
        if self._intervals:
            jit = np.abs(np.asarray(self._intervals) - self.period_s) * 1e3
            j50, j99 = float(np.percentile(jit, 50)), float(np.percentile(jit, 99))
        else:
            j50 = j99 = 0.0
        if self._latency:
            lat = np.asarray(self._latency) * 1e6
            l50, l99 = float(np.percentile(lat, 50)), float(np.percentile(lat, 99))
        else:
            l50 = l99 = 0.0
        return DeadlineStats(self.sent, self.missed, rate, j50, j99, l50, l99,
                             self.watchdog_sends)

    def wall_intervals_since(self, index: int) -> list[float]:
        """The send intervals (s; wall, or flight clock in lockstep) from ``index`` on."""
        return self._intervals[index:]

    def stats_window(self, intervals: list[float]) -> dict[str, float]:
        """Rate (Hz), mean / max period and p50 / p99 jitter (ms) of some intervals."""
        if not intervals:
            return {"rate_hz": 0.0, "period_mean_ms": 0.0, "period_max_ms": 0.0,
                    "jitter_p50_ms": 0.0, "jitter_p99_ms": 0.0}
        a = np.asarray(intervals)
        mean = float(a.mean())
        jit = np.abs(a - self.period_s) * 1e3
        return {"rate_hz": 1.0 / mean if mean > 0 else 0.0, "period_mean_ms": mean * 1e3,
                "period_max_ms": float(a.max()) * 1e3,
                "jitter_p50_ms": float(np.percentile(jit, 50)),
                "jitter_p99_ms": float(np.percentile(jit, 99))}

    def wall_intervals_s(self) -> list[float]:
        return list(self._intervals)
