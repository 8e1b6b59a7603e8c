"""AUTO.MISSION for a multicopter: PX4's navigator (``src/modules/navigator/mission.cpp``,
``mission_block.cpp``) reduced to what the emulator flies. Pure: no sockets, no clocks.

:class:`MissionNavigator` turns the active mission's items into position / velocity /
acceleration setpoints for the position controller, one outer-loop step at a time, and reports
its progress (``current``, ``reached``, ``finished``) as PX4's ``mission_result`` does.

Items (the phase machine of each is in :meth:`MissionNavigator.update`):

- NAV_TAKEOFF: climb at MPC_TKO_SPEED (up to MPC_LAND_ALT1, then MPC_Z_V_AUTO_UP) above the
  position where the item started to the item's altitude (at least MIS_TAKEOFF_ALT); reached
  on altitude alone, within NAV_MC_ALT_RAD (half the takeoff altitude when that is smaller),
  as MissionBlock::is_mission_item_reached for a multicopter.
- NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM: PX4's auto trajectory
  (sim_bridge/mission_traj.py) from the previous waypoint to the item's position at
  MPC_XY_CRUISE (or DO_CHANGE_SPEED's), towards the next waypoint when the item flies through
  (no hold time, the next item a waypoint: the triplet's ``next``; MissionBase gives no next
  to an item with a hold time, so the vehicle stops there); reached as soon as the *vehicle* is
  within the acceptance radius (the item's param2, NAV_ACC_RAD when 0 or not set) and
  NAV_MC_ALT_RAD (mission_block.cpp, MissionBlock::is_mission_item_reached); then the hold
  time (param1 of a waypoint or LOITER_TIME); LOITER_UNLIM holds for ever.
- NAV_LAND: fly to the item's position (latitude/longitude 0: where it is) at the current
  altitude, then descend at MPC_LAND_SPEED; done when the commander detects the landing.
- NAV_RETURN_TO_LAUNCH: asks the caller to switch to Return (PX4 sends itself
  VEHICLE_CMD_NAV_RETURN_TO_LAUNCH).
- DO_CHANGE_SPEED sets the cruise speed (param2 > 0); the other DO_/CONDITION_ items are
  accepted and completed at once (not emulated).

Started on the ground with no NAV_TAKEOFF first, the vehicle climbs vertically to the first
position item's altitude before flying to it, as PX4 does (MissionBase "vertical takeoff").
After the last item PX4 loiters at the last position setpoint (MissionBase's end-of-mission
loiter item): the trajectory goes on to the last item's position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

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
from sim_bridge.mission_traj import TrajLimits, WaypointTrajectory

if TYPE_CHECKING:
    from sim_bridge.params import ParamStore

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
    xy_vel_max_m_s: float
    acc_hor_m_s2: float
    jerk_m_s3: float
    xy_traj_p: float
    z_up_m_s: float
    z_down_m_s: float
    acc_up_m_s2: float
    acc_down_m_s2: float
    xy_err_max_m: float
    takeoff_speed_m_s: float
    land_alt1_m: float
    land_speed_m_s: float
    acceptance_radius_m: float
    alt_radius_m: float
    takeoff_alt_m: float

    @classmethod
    def from_params(cls, p: ParamStore) -> NavParams:
        return cls(p["MPC_XY_CRUISE"], p["MPC_XY_VEL_MAX"], p["MPC_ACC_HOR"], p["MPC_JERK_AUTO"],
                   p["MPC_XY_TRAJ_P"], p["MPC_Z_V_AUTO_UP"], p["MPC_Z_V_AUTO_DN"],
                   p["MPC_ACC_UP_MAX"], p["MPC_ACC_DOWN_MAX"], p["MPC_XY_ERR_MAX"],
                   p["MPC_TKO_SPEED"], p["MPC_LAND_ALT1"], p["MPC_LAND_SPEED"], p["NAV_ACC_RAD"],
                   p["NAV_MC_ALT_RAD"], p["MIS_TAKEOFF_ALT"])

    def limits(self, cruise_m_s: float) -> TrajLimits:
        """FlightTaskAuto's constraints (the cruise speed at most MPC_XY_VEL_MAX)."""
        return TrajLimits(min(cruise_m_s, self.xy_vel_max_m_s), self.acc_hor_m_s2,
                          self.jerk_m_s3, self.xy_traj_p, self.z_up_m_s, self.z_down_m_s,
                          self.acc_up_m_s2, self.acc_down_m_s2, self.xy_err_max_m,
                          self.alt_radius_m)


_THROUGH = (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM)
"""Items the trajectory may turn towards as the triplet's next (FlightTaskAuto: not Land)."""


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
        self._traj: WaypointTrajectory | None = None
        self._start: Vec3 = (0.0, 0.0, 0.0)
        """Where Mission mode was entered."""
        self._prev: Vec3 | None = None
        """The triplet's previous: the last item's target (None: the trajectory's position)."""
        self._target: Vec3 | None = None
        """The current item's target (fixed when the item starts)."""
        self._item_start: Vec3 = (0.0, 0.0, 0.0)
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
        self._target = None
        self._in_hold = False
        self._landing = False
        self.changed = True

    def activate(self, pos: Vec3, landed: bool) -> None:
        """Entering Mission mode at ``pos``."""
        if self.finished:
            self.current = 0
            self.reached = -1
            self.finished = False
            self.changed = True
        self._sp = self._start = pos
        self._traj = None
        self._prev = None
        self._target = None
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

    def _next_waypoint(self, target: Vec3) -> Vec3:
        """The triplet's next for the current item (``target`` when there is none)."""
        it = self.items[self.current]
        if it.command != NAV_WAYPOINT or it.hold_s > 0.0:
            return target
        for nxt in self.items[self.current + 1:]:
            if nxt.command in _THROUGH:
                return _filled(nxt.position_ned_m, target)
            if nxt.command < 100:  # another NAV_ command (land, takeoff, return): no next
                return target
        return target

    # --- one step ----------------------------------------------------------------------------

    def update(self, dt: float, pos: Vec3, vel: Vec3, landed: bool, p: NavParams
               ) -> tuple[Vec3, Vec3, Vec3]:
        """(position, velocity, acceleration) setpoints NED for this step (NaN = free)."""
        zero: Vec3 = (0.0, 0.0, 0.0)
        if self._traj is None:
            self._traj = WaypointTrajectory(pos, zero if landed else vel)
        if not self.items:
            return self._sp, zero, zero
        if self.finished:  # loiter at the last position setpoint
            if self._target is None:
                return self._sp, zero, zero
            return self._fly(dt, pos, self._target, self._target, p, NAN)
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
            target = (self._start[0], self._start[1], target_z)
            out = self._fly(dt, pos, target, target, p, _takeoff_z_max(pos, self._start, p))
            if _takeoff_reached(pos, target, self._start, p):
                self._takeoff_first = False
                self._prev = target
            return out
        if it.command == NAV_TAKEOFF:
            if self._target is None:
                z = it.position_ned_m[2]
                origin = pos if landed else self._sp
                self._item_start = origin
                self._target = (origin[0], origin[1],
                                min(z, -p.takeoff_alt_m) if math.isfinite(z)
                                else -p.takeoff_alt_m)
            target = self._target
            out = self._fly(dt, pos, target, target, p,
                            _takeoff_z_max(pos, self._item_start, p))
            if _takeoff_reached(pos, target, self._item_start, p):
                self._advance()
            return out
        if it.command == NAV_LAND:
            if self._target is None:
                self._target = _filled((it.position_ned_m[0], it.position_ned_m[1], NAN),
                                       self._sp)
            target = self._target
            if not self._landing:
                out = self._fly(dt, pos, target, target, p, NAN)
                if math.hypot(pos[0] - target[0], pos[1] - target[1]) <= p.acceptance_radius_m:
                    self._landing = True
                return out
            if landed:
                self._advance()
                self._target = None  # done: the setpoint stays on the ground
                self._sp = (target[0], target[1], pos[2])
                return self._sp, zero, zero
            return (target[0], target[1], NAN), (0.0, 0.0, p.land_speed_m_s), zero
        # waypoints and loiters
        if self._target is None:
            self._target = _filled(it.position_ned_m, self._sp)
        target = self._target
        radius = it.acceptance_radius_m if it.acceptance_radius_m > 0 else p.acceptance_radius_m
        if math.isfinite(it.yaw_rad):
            self.yaw_rad = it.yaw_rad
        out = self._fly(dt, pos, target, self._next_waypoint(target), p, NAN, radius)
        if self._in_hold:
            self._hold_left_s -= dt
            if self._hold_left_s <= 0.0 and it.command != NAV_LOITER_UNLIM:
                self._advance()
        elif math.hypot(pos[0] - target[0], pos[1] - target[1]) <= radius \
                and abs(pos[2] - target[2]) <= p.alt_radius_m:
            self._in_hold = True
            self._hold_left_s = it.hold_s
            if it.command == NAV_LOITER_UNLIM:
                self._mark_reached()
            elif self._hold_left_s <= 0.0:
                self._advance()
        return out

    def _fly(self, dt: float, pos: Vec3, target: Vec3, nxt: Vec3, p: NavParams, z_max: float,
             radius: float = NAN) -> tuple[Vec3, Vec3, Vec3]:
        traj = self._traj
        assert traj is not None
        cruise = self._cruise if math.isfinite(self._cruise) else p.cruise_m_s
        prev = self._prev if self._prev is not None else self._start
        accept = radius if math.isfinite(radius) else p.acceptance_radius_m
        out = traj.step(dt, pos, prev, target, nxt, accept, p.limits(cruise), z_max)
        self._sp = out[0]
        return out

    def _mark_reached(self) -> None:
        if self.reached != self.current:
            self.reached = self.current
            self.changed = True

    def _advance(self) -> None:
        self._mark_reached()
        if self._target is not None:
            self._prev = self._target
        self._in_hold = False
        self._landing = False
        if self.current + 1 >= len(self.items):
            self.finished = True  # the trajectory goes on to the last target (loiter)
        else:
            self.current += 1
            self._target = None
        self.changed = True


def _filled(v: Vec3, fallback: Vec3) -> Vec3:
    """``v`` with its NaN components from ``fallback``."""
    return (v[0] if math.isfinite(v[0]) else fallback[0],
            v[1] if math.isfinite(v[1]) else fallback[1],
            v[2] if math.isfinite(v[2]) else fallback[2])


def _takeoff_reached(pos: Vec3, target: Vec3, start: Vec3, p: NavParams) -> bool:
    """MissionBlock::is_mission_item_reached, a multicopter's takeoff: altitude only, within
    NAV_MC_ALT_RAD (half the takeoff altitude when that is smaller)."""
    height = start[2] - target[2]
    rad = p.alt_radius_m
    if 0.0 < height < rad:
        rad = height / 2.0
    return pos[2] < target[2] + rad


def _takeoff_z_max(pos: Vec3, start: Vec3, p: NavParams) -> float:
    """FlightTaskAuto::_updateTrajConstraints: a takeoff climbs at MPC_TKO_SPEED while below
    MPC_LAND_ALT1 above where it started, then at MPC_Z_V_AUTO_UP (NaN: the auto limit)."""
    return p.takeoff_speed_m_s if start[2] - pos[2] < p.land_alt1_m else NAN
