"""Safety supervisor: stale telemetry -> hold, then land; geofence, altitude and tilt -> land.

Pure decisions on the flight's clock; the flight carries them out (PX4 Hold / Land modes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from quadinv_mav.offboard.params import OffboardParams

Action = Literal["ok", "hold", "land"]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Verdict:
    action: Action
    reason: str = ""


OK = Verdict("ok")


class SafetySupervisor:
    """Checks one tick's telemetry; remembers when the telemetry went stale."""

    def __init__(self, params: OffboardParams, home_ned_m: Vec3) -> None:
        self.p = params
        self.home = home_ned_m
        self.max_tilt_rad = math.radians(params.max_tilt_deg)
        self.stale_since: float | None = None

    def check(self, now: float, age_s: float, pos_ned_m: Vec3 | None, tilt_rad: float) -> Verdict:
        p = self.p
        if age_s > p.telemetry_timeout_s or pos_ned_m is None:
            if self.stale_since is None:
                self.stale_since = now
            if now - self.stale_since >= p.stale_land_after_s:
                return Verdict("land", f"telemetry stale for {age_s:.2f} s "
                                       f"(> {p.telemetry_timeout_s:g} s, then "
                                       f"{p.stale_land_after_s:g} s on hold)")
            return Verdict("hold", f"telemetry stale ({age_s:.2f} s > "
                                   f"{p.telemetry_timeout_s:g} s)")
        self.stale_since = None
        dn, de = pos_ned_m[0] - self.home[0], pos_ned_m[1] - self.home[1]
        height = self.home[2] - pos_ned_m[2]
        if math.hypot(dn, de) > p.geofence_radius_m:
            return Verdict("land", f"geofence: {math.hypot(dn, de):.1f} m from the start "
                                   f"(> {p.geofence_radius_m:g} m)")
        if height > p.max_altitude_m:
            return Verdict("land", f"altitude limit: {height:.1f} m above the start "
                                   f"(> {p.max_altitude_m:g} m)")
        if tilt_rad > self.max_tilt_rad:
            return Verdict("land", f"tilt {math.degrees(tilt_rad):.0f} deg "
                                   f"(> {p.max_tilt_deg:g} deg)")
        return OK
