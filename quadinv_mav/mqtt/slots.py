"""Latest-value slots with a per-slot publish rate (the control loop's side never waits).

``put`` stores the newest payload for a slot and returns at once (latest value wins; a value
replaced before it was sent is counted in ``superseded``). The publisher takes each slot at
most at its rate: ``take_due(now)`` yields the slots whose value is new and whose due time has
come. ``put`` may be called from any thread (the flight's), the rest from the publisher's
event loop: the slots are guarded by a lock, and the publisher is woken through ``notify``
(``loop.call_soon_threadsafe(wake.set)``, set by the link when it runs), only when a slot
turns fresh, so a put costs a dict store and, a few times a second, one wake-up.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any


@dataclass
class _Slot:
    period_s: float
    retain: bool
    value: Mapping[str, Any] | None = None
    fresh: bool = False
    next_due_s: float = 0.0
    superseded: int = 0
    taken: int = 0


class LatestSlots:
    def __init__(self, rates_hz: Mapping[str, float], retain: Mapping[str, bool]) -> None:
        self._slots: dict[str, _Slot] = {}
        for name, hz in rates_hz.items():
            if not hz > 0.0:
                raise ValueError(f"{name}: rate must be > 0 Hz, got {hz!r}")
            self._slots[name] = _Slot(1.0 / hz, retain.get(name, False))
        self.wake = asyncio.Event()
        self.notify: Callable[[], None] = self.wake.set
        """Wakes the publisher; the link replaces it with a thread-safe call into its loop."""
        self.unknown = 0
        self._lock = threading.Lock()

    def put(self, name: str, value: Mapping[str, Any]) -> None:
        slot = self._slots.get(name)
        if slot is None:
            self.unknown += 1
            return
        with self._lock:
            was_fresh = slot.fresh
            if was_fresh:
                slot.superseded += 1
            slot.fresh = True
            slot.value = value
        if not was_fresh:
            self.notify()

    def take_due(self, now_s: float) -> list[tuple[str, Mapping[str, Any], bool]]:
        """``(name, value, retain)`` for every new value that may go out now."""
        out = []
        with self._lock:
            for name, slot in self._slots.items():
                if slot.fresh and slot.value is not None and now_s >= slot.next_due_s:
                    out.append((name, slot.value, slot.retain))
                    slot.fresh = False
                    slot.taken += 1
                    # Keep the rate's grid while on time; after a gap start a new grid.
                    if now_s - slot.next_due_s < slot.period_s:
                        slot.next_due_s += slot.period_s
                    else:
                        slot.next_due_s = now_s + slot.period_s
        return out

    def delay_s(self, now_s: float) -> float | None:
        """Seconds until the next new value may go out, or None if no value is waiting."""
        with self._lock:
            waits = [max(0.0, s.next_due_s - now_s) for s in self._slots.values() if s.fresh]
        return min(waits) if waits else None

    def counts(self) -> dict[str, dict[str, int]]:
        return {n: {"taken": s.taken, "superseded": s.superseded} for n, s in self._slots.items()}
