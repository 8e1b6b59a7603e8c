"""PX4 flight modes as (main_mode, sub_mode) and their custom_mode encoding."""

from __future__ import annotations

from enum import Enum


class Mode(Enum):
    """PX4 modes the emulator flies. Value: (main_mode, sub_mode) of PX4's custom_mode."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    READY = (4, 1)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)
    MISSION = (4, 4)
    RTL = (4, 5)
    LAND = (4, 6)
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return main << 16 | sub << 24

    @property
    def label(self) -> str:
        """PX4's console / QGroundControl name."""
        return _LABELS[self]

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> Mode | None:
        for m in cls:
            if m.value == (main, sub):
                return m
        if main == 4 and sub == 0:
            return cls.HOLD
        return None


_LABELS = {
    Mode.MANUAL: "Manual", Mode.ALTCTL: "Altitude", Mode.POSCTL: "Position",
    Mode.READY: "Ready", Mode.TAKEOFF: "Takeoff", Mode.HOLD: "Hold", Mode.MISSION: "Mission",
    Mode.RTL: "Return", Mode.LAND: "Land", Mode.ACRO: "Acro", Mode.OFFBOARD: "Offboard",
    Mode.STABILIZED: "Stabilized",
}
