"""PX4-console-like printing of emulator events (for `quadinv-mav sim`)."""

from __future__ import annotations

import sys
from typing import TextIO

from sim_bridge.commander import SEV_CRITICAL, SEV_WARNING, Event

_TAGS = {SEV_CRITICAL: "ERROR", SEV_WARNING: "WARN"}


class Console:
    """Prints one line per event, ``INFO  [commander] Armed by external command`` style."""

    def __init__(self, sim_time: object = None, out: TextIO | None = None) -> None:
        self._time = sim_time
        self._out = out or sys.stdout

    def __call__(self, ev: Event) -> None:
        tag = _TAGS.get(ev.severity, "INFO")
        if ev.severity <= SEV_WARNING and tag == "INFO":
            tag = "WARN"
        who = {"mode": "commander", "arm": "commander", "disarm": "commander",
               "failsafe": "failsafe"}.get(ev.kind, "sim")
        t = ""
        if callable(self._time):
            t = f"[{self._time():9.3f}] "
        print(f"{t}{tag:5s} [{who}] {ev.text}", file=self._out, flush=True)
