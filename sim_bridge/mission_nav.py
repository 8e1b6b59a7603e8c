"""AUTO.MISSION for a multicopter: PX4's navigator (``src/modules/navigator/mission.cpp``,
``mission_block.cpp``) reduced to what the emulator flies. Pure: no sockets, no clocks.

:class:`MissionNavigator` turns the active mission's items into position / velocity /
acceleration setpoints for the position controller, one outer-loop step at a time, and reports
its progress (``current``, ``reached``, ``finished``) as PX4's ``mission_result`` does.

Items (the phase machine of each is in :meth:`MissionNavigator.update`):

- NAV_TAKEOFF: climb at MPC_TKO_SPEED above the position where the item started to the item's
  altitude (at least MIS_TAKEOFF_ALT).
- NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM: a straight line from where the item started
  to the item's position, speed MPC_XY_CRUISE (or DO_CHANGE_SPEED's), accelerating and braking
  at MPC_ACC_HOR; reached when the line is flown and the vehicle is within the acceptance
  radius (the item's param2, NAV_ACC_RAD when 0 or not set) and NAV_MC_ALT_RAD
  (MissionBlock::is_mission_item_reached_or_completed); then the hold time (param1 of a
  waypoint or LOITER_TIME); LOITER_UNLIM holds for ever.
- NAV_LAND: fly to the item's position (latitude/longitude 0: where it is) at the current
  altitude, then descend at MPC_LAND_SPEED; done when the commander detects the landing.
- NAV_RETURN_TO_LAUNCH: asks the caller to switch to Return (PX4 sends itself
  VEHICLE_CMD_NAV_RETURN_TO_LAUNCH).
- DO_CHANGE_SPEED sets the cruise speed (param2 > 0); the other DO_/CONDITION_ items are
  accepted and completed at once (not emulated).

Started on the ground with no NAV_TAKEOFF first, the vehicle climbs vertically to the first
position item's altitude before flying to it, as PX4 does (MissionBase "vertical takeoff").
After the last item PX4 loiters at its position (mission finished).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim_bridge.mission import (
    FRAME_GLOBAL,
    FRAME_GLOBAL_INT,
    FRAME_MISSION,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    MissionItem,
)

Vec3 = tuple[float, float, float]
NAN = float("nan")
EARTH_R_M = 6371000.0
"""The same flat-earth projection as the emulator's telemetry (sim_bridge/telemetry.py)."""
DO_CHANGE_SPEED = 178
POSITION_COMMANDS = frozenset((NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_LAND,
                               NAV_TAKEOFF))


@dataclass(frozen=True)
class NavItem:
    """A mission item in the local NED frame of home (NaN: not given)."""

    seq: int
    command: int
    position_ned_m: Vec3
    acceptance_radius_m: float
    hold_s: float
    yaw_rad: float
    param2: float = NAN


def nav_item(it: MissionItem, home: tuple[float, float, float]) -> NavItem:
    """``it`` -> NED metres from ``home`` (latitude, longitude deg, altitude AMSL m)."""
    lat0, lon0, alt0 = home
    pos: Vec3 = (NAN, NAN, NAN)
    if it.frame != FRAME_MISSION:
        north = math.radians(it.x - lat0) * EARTH_R_M
        east = math.radians(it.y - lon0) * EARTH_R_M * math.cos(math.radians(lat0))
        if it.command == NAV_LAND and it.x == 0.0 and it.y == 0.0:
            north = east = NAN
        down = -(it.z - alt0) if it.frame in (FRAME_GLOBAL, FRAME_GLOBAL_INT) else -it.z
        pos = (north, east, down)
    yaw = math.radians(it.param4) if math.isfinite(it.param4) and it.command in (
        NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LAND, NAV_TAKEOFF) else NAN
    hold = it.param1 if it.command in (NAV_WAYPOINT, NAV_LOITER_TIME) else 0.0
    radius = it.param2 if it.command == NAV_WAYPOINT else NAN
    return NavItem(it.seq, it.command, pos, radius if math.isfinite(radius) else NAN,
                   hold if math.isfinite(hold) and hold > 0 else 0.0, yaw, it.param2)


@dataclass(frozen=True)
class NavParams:
    cruise_m_s: float
    acc_hor_m_s2: float
    z_up_m_s: float
    z_down_m_s: float
    takeoff_speed_m_s: float
    land_speed_m_s: float
    acceptance_radius_m: float
    alt_radius_m: float
    takeoff_alt_m: float


class _Line:
    """A straight segment flown with a trapezoidal speed profile (the emulator's flight task)."""

    def __init__(self, start: Vec3, end: Vec3, speed: float, acc: float) -> None:
        self.start = start
        self.end = end
        d = (end[0] - start[0], end[1] - start[1], end[2] - start[2])
        self.length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        n = self.length if self.length > 1e-9 else 1.0
        self.dir: Vec3 = (d[0] / n, d[1] / n, d[2] / n)
        self.speed = speed
        self.acc = acc
        self.s = 0.0
        self.v = 0.0

    @property
    def done(self) -> bool:
        return self.s >= self.length

    def step(self, dt: float) -> tuple[Vec3, Vec3, Vec3]:
        """Advance by ``dt``: (position, velocity, acceleration) setpoints."""
        left = self.length - self.s
        left = max(left, 0.0)
        # brake at acc, and over the last metres no faster than 1 m/s per metre left (at
        # least 0.5 m/s): the vehicle settles onto the point instead of being dragged past it
        v_goal = min(self.speed, math.sqrt(2.0 * self.acc * left), max(left, 0.5))
        dv = max(-self.acc * dt, min(self.acc * dt, v_goal - self.v))
        self.v = max(0.0, self.v + dv)
        self.s = min(self.length, self.s + self.v * dt)
        if self.s >= self.length:
            self.v = 0.0
            dv = 0.0
        a = dv / dt if dt > 0 else 0.0
        d = self.dir
        pos = (self.start[0] + d[0] * self.s, self.start[1] + d[1] * self.s,
               self.start[2] + d[2] * self.s)
        return pos, (d[0] * self.v, d[1] * self.v, d[2] * self.v), (d[0] * a, d[1] * a, d[2] * a)


class MissionNavigator:
    """Flies the active mission (see module docstring). ``update`` once per outer step."""

    def __init__(self) -> None:
        self.items: tuple[NavItem, ...] = ()
        self.current = 0
        self.reached = -1
        self.finished = False
        self.want_rtl = False
        """Set when a NAV_RETURN_TO_LAUNCH item is reached: the caller switches to Return."""
        self.changed = False
        """Set when current / reached / finished changed (cleared by the caller)."""
        self._line: _Line | None = None
        self._takeoff_first = False
        self._hold_left_s = 0.0
        self._in_hold = False
        self._landing = False
        self._cruise = NAN
        self._sp: Vec3 = (0.0, 0.0, 0.0)
        self.yaw_rad = NAN

    # --- the mission -------------------------------------------------------------------------

    def load(self, items: tuple[NavItem, ...], current: int) -> None:
        """A new active mission (or a new current item): restart from ``current``."""
        self.items = items
        self.current = current if 0 <= current < len(items) else 0
        self.reached = -1
        self.finished = False
        self._line = None
        self.changed = True

    def activate(self, pos: Vec3, landed: bool) -> None:
        """Entering Mission mode at ``pos``."""
        if self.finished:
            self.current = 0
            self.reached = -1
            self.finished = False
            self.changed = True
        self._sp = pos
        self._line = None
        self._in_hold = False
        self._landing = False
        self._cruise = NAN
        first = self._next_position_item(self.current)
        self._takeoff_first = landed and first is not None and first.command != NAV_TAKEOFF \
            and first.command != NAV_LAND

    @property
    def landing(self) -> bool:
        """Descending (NAV_LAND) or done: the motors may idle once landed."""
        return self._landing or self.finished

    def _next_position_item(self, i: int) -> NavItem | None:
        for it in self.items[i:]:
            if it.command in POSITION_COMMANDS:
                return it
        return None

    # --- one step ----------------------------------------------------------------------------

    def update(self, dt: float, pos: Vec3, landed: bool, p: NavParams
               ) -> tuple[Vec3, Vec3, Vec3]:
        """(position, velocity, acceleration) setpoints NED for this step (NaN = free)."""
        zero: Vec3 = (0.0, 0.0, 0.0)
        if self.finished or not self.items:
            return self._sp, zero, zero
        # items completed at once (DO_*, RTL) in one go
        while self.current < len(self.items):
            it = self.items[self.current]
            if it.command in POSITION_COMMANDS:
                break
            if it.command == DO_CHANGE_SPEED and it.param2 > 0 and math.isfinite(it.param2):
                self._cruise = it.param2
            if it.command == NAV_RETURN_TO_LAUNCH:
                self.want_rtl = True
            self._advance()
            if self.want_rtl or self.finished:
                return self._sp, zero, zero
        if self.finished:
            return self._sp, zero, zero
        it = self.items[self.current]
        if self._takeoff_first:  # vertical climb to the first item's altitude
            target_z = min(it.position_ned_m[2], -p.takeoff_alt_m) \
                if math.isfinite(it.position_ned_m[2]) else -p.takeoff_alt_m
            target = (self._sp[0], self._sp[1], target_z)
            out = self._fly(dt, target, p, p.takeoff_speed_m_s)
            if self._arrived(pos, target, p.acceptance_radius_m, p):
                self._takeoff_first = False
                self._line = None
            return out
        if it.command == NAV_TAKEOFF:
            z = it.position_ned_m[2]
            target_z = min(z, -p.takeoff_alt_m) if math.isfinite(z) else -p.takeoff_alt_m
            if self._line is None and landed:
                self._sp = pos
            origin = self._line.start if self._line is not None else self._sp
            target = (origin[0], origin[1], target_z)
            out = self._fly(dt, target, p, p.takeoff_speed_m_s)
            if self._arrived(pos, target, p.acceptance_radius_m, p):
                self._advance()
            return out
        if it.command == NAV_LAND:
            n, e, _ = it.position_ned_m
            if not self._landing:
                target = (n if math.isfinite(n) else self._sp[0],
                          e if math.isfinite(e) else self._sp[1], self._sp[2])
                out = self._fly(dt, target, p, NAN)
                if self._arrived(pos, target, p.acceptance_radius_m, p):
                    self._landing = True
                return out
            if landed:
                self._advance()
                return (self._sp[0], self._sp[1], pos[2]), zero, zero
            return (self._sp[0], self._sp[1], NAN), (0.0, 0.0, p.land_speed_m_s), zero
        # waypoints and loiters
        target = it.position_ned_m
        target = (target[0] if math.isfinite(target[0]) else self._sp[0],
                  target[1] if math.isfinite(target[1]) else self._sp[1],
                  target[2] if math.isfinite(target[2]) else self._sp[2])
        radius = it.acceptance_radius_m if it.acceptance_radius_m > 0 else p.acceptance_radius_m
        if math.isfinite(it.yaw_rad):
            self.yaw_rad = it.yaw_rad
        out = self._fly(dt, target, p, NAN)
        if self._in_hold:
            self._hold_left_s -= dt
            if self._hold_left_s <= 0.0 and it.command != NAV_LOITER_UNLIM:
                self._advance()
        elif self._arrived(pos, target, radius, p):
            self._in_hold = True
            self._hold_left_s = it.hold_s
            if it.command == NAV_LOITER_UNLIM:
                self._mark_reached()
            elif self._hold_left_s <= 0.0:
                self._advance()
        return out

    def _fly(self, dt: float, target: Vec3, p: NavParams, speed: float
             ) -> tuple[Vec3, Vec3, Vec3]:
        line = self._line
        if line is None or line.end != target:
            if not math.isfinite(speed):
                speed = self._cruise if math.isfinite(self._cruise) else p.cruise_m_s
            start = self._sp
            dz = target[2] - start[2]
            d = math.dist(start, target)
            if d > 1e-6 and abs(dz) > 1e-6:  # keep the vertical part within the auto limits
                vz_max = p.z_down_m_s if dz > 0 else p.z_up_m_s
                speed = min(speed, vz_max * d / abs(dz))
            line = self._line = _Line(start, target, speed, p.acc_hor_m_s2)
        pos_sp, vel_sp, acc_sp = line.step(dt)
        self._sp = pos_sp
        return pos_sp, vel_sp, acc_sp

    def _arrived(self, pos: Vec3, target: Vec3, radius: float, p: NavParams) -> bool:
        """The line is flown and the vehicle within ``radius`` and NAV_MC_ALT_RAD of it."""
        if self._line is None or not self._line.done:
            return False
        return math.hypot(pos[0] - target[0], pos[1] - target[1]) <= radius and \
            abs(pos[2] - target[2]) <= p.alt_radius_m

    def _mark_reached(self) -> None:
        if self.reached != self.current:
            self.reached = self.current
            self.changed = True

    def _advance(self) -> None:
        self._mark_reached()
        self._line = None
        self._in_hold = False
        self._landing = False
        if self.current + 1 >= len(self.items):
            self.finished = True
        else:
            self.current += 1
        self.changed = True
