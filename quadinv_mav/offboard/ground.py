"""Pipeline stage: ground contact at lift-off (what the integrators must forget).

While the ground holds the vehicle its commands have no effect, so the integrators and the
disturbance observer learn a bias; PX4 freezes its own on its landed state. Lift-off is judged
on the position (every tick: the 5 Hz EXTENDED_SYS_STATE would make the reset's tick depend
on its phase, and lockstep runs would not repeat): ``LIFTOFF_HEIGHT_M`` above the mission's
start. Pure; the place of a touchdown detector (landing as PX4 does it).
"""

from __future__ import annotations

Vec3 = tuple[float, float, float]

LIFTOFF_HEIGHT_M = 0.05
"""Height above the mission's start at which the vehicle counts as lifted off, m."""


class LiftoffDetector:
    """True once, at the first position ``LIFTOFF_HEIGHT_M`` above home, if it started on
    the ground."""

    def __init__(self, home_z_ned_m: float, on_ground: bool) -> None:
        self.home_z_ned_m = home_z_ned_m
        self.grounded = on_ground

    def lifted_off(self, pos_ned_m: Vec3) -> bool:
        if self.grounded and self.home_z_ned_m - pos_ned_m[2] > LIFTOFF_HEIGHT_M:
            self.grounded = False
            return True
        return False
