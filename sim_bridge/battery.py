"""PX4 SITL's simulated battery (src/modules/simulation/battery_simulator, BatterySimulator::Run)
and its warning levels (src/lib/battery, Battery::determineWarning). Pure, simulated time.

Armed: the charge falls linearly, full to empty in SIM_BAT_DRAIN seconds, never below
SIM_BAT_MIN_PCT (PX4's defaults 60 s and 50 %: the stock SITL battery never runs low).
Disarmed: full again. Voltage: linear between BAT1_V_EMPTY and BAT1_V_CHARGED per cell,
BAT1_N_CELLS cells (4 in SITL's rcS). The warning only rises while armed.
"""

from __future__ import annotations

from collections.abc import Mapping

from sim_bridge.failsafe import (
    BAT_WARNING_CRITICAL,
    BAT_WARNING_EMERGENCY,
    BAT_WARNING_LOW,
    BAT_WARNING_NONE,
    since_s,
)


class SimBattery:
    def __init__(self, params: Mapping[str, float]) -> None:
        self.params = params
        self.remaining = 1.0
        """State of charge, 0..1."""
        self.warning = BAT_WARNING_NONE
        self._last_t: float | None = None

    def update(self, t: float, armed: bool) -> None:
        p = self.params
        if armed:
            if self._last_t is not None:
                self.remaining -= since_s(t, self._last_t) / p["SIM_BAT_DRAIN"]
            self._last_t = t
        else:
            self.remaining = 1.0
            self._last_t = None
        self.remaining = max(self.remaining, p["SIM_BAT_MIN_PCT"] / 100.0)
        level = self.level()
        self.warning = max(self.warning, level) if armed else level

    def level(self) -> int:
        p = self.params
        r = self.remaining
        if r < p["BAT_EMERGEN_THR"]:
            return BAT_WARNING_EMERGENCY
        if r < p["BAT_CRIT_THR"]:
            return BAT_WARNING_CRITICAL
        if r < p["BAT_LOW_THR"]:
            return BAT_WARNING_LOW
        return BAT_WARNING_NONE

    def voltage_v(self) -> float:
        p = self.params
        empty, full = p["BAT1_V_EMPTY"], p["BAT1_V_CHARGED"]
        return (empty + (full - empty) * self.remaining) * p["BAT1_N_CELLS"]
