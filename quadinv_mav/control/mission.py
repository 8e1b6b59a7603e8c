"""Missions (`configs/missions/*.toml`, schema in docs/ARCHITECTURE.md) and their trajectories.

Positions are PX4 local NED (m), yaw in degrees clockwise from north (= the paper's psi);
:meth:`Mission.trajectory` turns them into a NWU ``Trajectory`` (control/trajectory.py).
``mission_from_mapping`` validates a mapping (from TOML or JSON) fully and raises ConfigError
naming the field (``mission.segment[2].speed_m_s: ...``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quadinv_mav import frames
from quadinv_mav.config.spec import ConfigError, load_dataclass, param, read_toml
from quadinv_mav.control.paths import (
    descent,
    figure_eight,
    minimum_jerk_spline,
    waypoint_durations_s,
)
from quadinv_mav.control.trajectory import (
    Piece,
    Trajectory,
    circle_piece,
    piece_end_nwu_m,
    speed_segment_duration_s,
    unwrap_to,
)
from quadinv_mav.control.types import Vec3

MAX_SEGMENTS = 1000
POS_LIMIT_M = 1e5
DISTURBANCES = ("none", "paper_case3")


@dataclass(frozen=True)
class MissionHeader:
    name: str = param("Mission name")
    description: str = param("What the mission does", default="")
    start_position_ned_m: tuple[float, float, float] | None = param(
        "Start position, PX4 local NED (default: where the vehicle is)", unit="m",
        default=None, min=-POS_LIMIT_M, max=POS_LIMIT_M)
    start_yaw_deg: float | None = param("Start yaw, clockwise from north (default: current)",
                                        unit="deg", default=None, min=-360.0, max=360.0)
    disturbance: str | None = param("Emulator-applied input disturbance", default=None,
                                    choices=DISTURBANCES)
    ground_z_ned_m: float = param(
        "Where the ground is expected, PX4 local NED z: a land segment descends past it by "
        "LAND_BEYOND_M until touchdown is detected (the estimate's ground drifts)", unit="m",
        default=0.0, min=-POS_LIMIT_M, max=POS_LIMIT_M)


MIN_SEGMENT_S = 0.05
"""Shortest move or hover (s): a min-jerk move's peak acceleration grows as 1/T^2, and a
vanishing duration would divide by zero when the trajectory is built."""
MIN_SPEED_M_S = 0.01
"""Slowest speed-given move (m/s): below it a move of any length would last for days."""


@dataclass(frozen=True)
class MoveSegment:
    to_position_ned_m: tuple[float, float, float] = param(
        "Segment end position, PX4 local NED", unit="m", min=-POS_LIMIT_M, max=POS_LIMIT_M)
    duration_s: float | None = param("Segment duration", unit="s", default=None,
                                     min=MIN_SEGMENT_S, max=86400.0)
    speed_m_s: float | None = param(
        "Mean speed along the segment (it lasts at least 1 s and turns yaw at most 0.5 rad/s "
        "on average)", unit="m/s", default=None, min=MIN_SPEED_M_S, max=100.0)
    yaw_deg: float | None = param("Yaw at the end of the segment (default: unchanged)",
                                  unit="deg", default=None, min=-360.0, max=360.0)

    def __post_init__(self) -> None:
        if (self.duration_s is None) == (self.speed_m_s is None):
            raise ConfigError("duration_s: give exactly one of duration_s or speed_m_s")


@dataclass(frozen=True)
class HoverSegment:
    hover_s: float = param("Hover time", unit="s", min=MIN_SEGMENT_S, max=86400.0)
    yaw_deg: float | None = param("Yaw during the hover (turned to in min-jerk)", unit="deg",
                                  default=None, min=-360.0, max=360.0)


LAND_SPEED_MIN_M_S = 0.3
"""Slowest land segment (m/s): touchdown is told from the end of vertical motion (below
0.25 m/s, PX4's LNDMC_Z_VEL_MAX), so the descent must be faster (PX4 counts ground contact
only while its setpoint descends at 1.1 x LNDMC_Z_VEL_MAX or more)."""
LAND_BEYOND_M = 2.0
"""A land segment's reference descends this far past the mission's ground height (m): the
landing ends at the touchdown the flight detects, wherever the estimate puts the ground; a
descent that ends without one is handed to PX4's AUTO.LAND."""


@dataclass(frozen=True)
class LandSegment:
    land: bool = param("Descend at the current horizontal position until touchdown (the last "
                       "segment)")
    speed_m_s: float = param("Descent speed (ramped in over 1 s)", unit="m/s", default=0.5,
                             min=LAND_SPEED_MIN_M_S, max=5.0)

    def __post_init__(self) -> None:
        if not self.land:
            raise ConfigError("land: must be true (omit the segment otherwise)")


@dataclass(frozen=True)
class CircleSegment:
    circle_radius_m: float = param("Radius of a horizontal circle through the current point "
                                   "(centre that far south of it)", unit="m", min=0.1, max=1000.0)
    speed_m_s: float = param("Cruise speed along the circle", unit="m/s", min=0.05, max=50.0)
    turns: float = param("Number of turns", min=0.0, min_exclusive=True, max=1000.0,
                         default=1.0)
    ramp_s: float = param("Time to reach (and to leave) the cruise speed", unit="s", min=0.1,
                          max=600.0, default=3.0)
    clockwise: bool = param("Clockwise seen from above (default counter-clockwise)",
                            default=False)


@dataclass(frozen=True)
class FigureEightSegment:
    figure_eight_length_m: float = param(
        "Length (north-south extent) of a horizontal figure-eight centred on the current "
        "point, which it crosses twice per turn", unit="m", min=0.2, max=2000.0)
    width_m: float = param("Width (east-west extent)", unit="m", min=0.1, max=2000.0)
    speed_m_s: float = param("Peak speed (at the crossing)", unit="m/s", min=0.05, max=50.0)
    turns: float = param("Number of figure-eights", min=0.0, min_exclusive=True, max=1000.0,
                         default=1.0)
    ramp_s: float = param("Time to reach (and to leave) the cruise", unit="s", min=0.1,
                          max=600.0, default=3.0)


@dataclass(frozen=True)
class WaypointsSegment:
    waypoints_ned_m: tuple[tuple[float, float, float], ...] = param(
        "Points flown through on a minimum-jerk spline (PX4 local NED), from the current "
        "point, stopping at the last", unit="m", min=-POS_LIMIT_M, max=POS_LIMIT_M)
    speed_m_s: float = param("Mean speed between points", unit="m/s", min=MIN_SPEED_M_S,
                             max=50.0)

    def __post_init__(self) -> None:
        if not 1 <= len(self.waypoints_ned_m) <= MAX_WAYPOINTS:
            raise ConfigError(f"waypoints_ned_m: expected 1 to {MAX_WAYPOINTS} points, got "
                              f"{len(self.waypoints_ned_m)}")


MAX_WAYPOINTS = 200
"""Most points in one waypoints segment (the spline solves a 6n x 6n system once)."""

Segment = (MoveSegment | HoverSegment | LandSegment | CircleSegment | FigureEightSegment
           | WaypointsSegment)


@dataclass(frozen=True)
class Mission:
    header: MissionHeader
    segments: tuple[Segment, ...]

    @property
    def name(self) -> str:
        return self.header.name

    @property
    def disturbance(self) -> str | None:
        return self.header.disturbance

    def trajectory(self, current_position_ned_m: Vec3 | None = None,
                   current_yaw_rad: float | None = None) -> Trajectory:
        """The mission as a NWU trajectory starting at t = 0.

        Start = ``start_position_ned_m`` if given, else ``current_position_ned_m`` (one of
        them is required); the same for yaw (default 0).
        """
        h = self.header
        start = h.start_position_ned_m
        if start is None:
            start = current_position_ned_m
        if start is None:
            raise ConfigError("mission.start_position_ned_m: not given and no current position")
        if len(start) != 3 or not all(math.isfinite(v) for v in start):
            raise ConfigError(f"current_position_ned_m: expected 3 finite values, got {start!r}")
        if h.start_yaw_deg is not None:
            psi = math.radians(h.start_yaw_deg)
        else:
            psi = current_yaw_rad if current_yaw_rad is not None else 0.0
        pos = frames.ned_to_nwu((float(start[0]), float(start[1]), float(start[2])))
        t = 0.0
        pieces: list[Piece] = []
        for i, seg in enumerate(self.segments):
            if isinstance(seg, MoveSegment):
                target = frames.ned_to_nwu(seg.to_position_ned_m)
                psi1 = psi if seg.yaw_deg is None else unwrap_to(psi, math.radians(seg.yaw_deg))
                if seg.duration_s is not None:
                    dur = seg.duration_s
                else:
                    assert seg.speed_m_s is not None
                    dur = speed_segment_duration_s(math.dist(pos, target), seg.speed_m_s,
                                                   psi1 - psi)
                pieces.append(Piece(f"move{i}", t, dur, pos, target, psi, psi1))
            elif isinstance(seg, CircleSegment):
                pieces.append(circle_piece(f"circle{i}", t, pos, psi, seg.circle_radius_m,
                                           seg.speed_m_s, seg.turns, seg.ramp_s, seg.clockwise))
                psi1 = psi
                # a fractional number of turns ends elsewhere on the circle
                target = piece_end_nwu_m(pieces[-1])
            elif isinstance(seg, FigureEightSegment):
                curve, dur = figure_eight(pos, seg.figure_eight_length_m, seg.width_m,
                                          seg.speed_m_s, seg.turns, seg.ramp_s)
                psi1 = psi
                target = curve.sample(dur, dur)[0]
                pieces.append(Piece(f"eight{i}", t, dur, pos, target, psi, psi, curve=curve))
            elif isinstance(seg, WaypointsSegment):
                pts = [pos, *(frames.ned_to_nwu(w) for w in seg.waypoints_ned_m)]
                durs = waypoint_durations_s(pts, seg.speed_m_s, MIN_SEGMENT_S * 20)
                psi1 = psi
                t_k = t
                for k, (spl, d) in enumerate(zip(minimum_jerk_spline(pts, durs), durs,
                                                 strict=True)):
                    pieces.append(Piece(f"waypoints{i}.{k}", t_k, d, pts[k], pts[k + 1], psi,
                                        psi, curve=spl))
                    t_k += d
                target = pts[-1]
            elif isinstance(seg, HoverSegment):
                psi1 = psi if seg.yaw_deg is None else unwrap_to(psi, math.radians(seg.yaw_deg))
                target = pos
                pieces.append(Piece(f"hover{i}", t, seg.hover_s, pos, pos, psi, psi1))
            else:
                # at the land speed until touchdown, past the expected ground (LAND_BEYOND_M)
                depth = max(pos[2] + h.ground_z_ned_m, 0.0) + LAND_BEYOND_M
                down, dur = descent(pos, seg.speed_m_s, depth)
                psi1 = psi
                target = down.sample(dur, dur)[0]
                pieces.append(Piece(f"land{i}", t, dur, pos, target, psi, psi1, curve=down))
            t = pieces[-1].t1_s
            pos, psi = target, psi1
        return Trajectory(pieces)


_KINDS = ("to_position_ned_m", "hover_s", "land", "circle_radius_m", "figure_eight_length_m",
          "waypoints_ned_m")
"""The key that says which kind a segment is."""


def _segment(path: str, seg: Any) -> Segment:
    if not isinstance(seg, Mapping):
        raise ConfigError(f"{path}: expected a table, got {type(seg).__name__}")
    kinds = [k for k in _KINDS if k in seg]
    if len(kinds) != 1:
        raise ConfigError(f"{path}: a segment needs exactly one of {', '.join(_KINDS)} "
                          f"(got {', '.join(kinds) or 'none'})")
    if kinds[0] == "figure_eight_length_m":
        return load_dataclass(FigureEightSegment, seg, path=path)
    if kinds[0] == "waypoints_ned_m":
        return load_dataclass(WaypointsSegment, seg, path=path)
    if kinds[0] == "to_position_ned_m":
        return load_dataclass(MoveSegment, seg, path=path)
    if kinds[0] == "hover_s":
        return load_dataclass(HoverSegment, seg, path=path)
    if kinds[0] == "circle_radius_m":
        return load_dataclass(CircleSegment, seg, path=path)
    return load_dataclass(LandSegment, seg, path=path)


def mission_from_mapping(data: Mapping[str, Any]) -> Mission:
    """Validate a mission mapping: ``{"mission": {...}}`` (TOML layout) or the table itself."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"mission: expected a table, got {type(data).__name__}")
    table = data.get("mission", data) if "mission" in data else data
    if not isinstance(table, Mapping):
        raise ConfigError(f"mission: expected a table, got {type(table).__name__}")
    header = load_dataclass(MissionHeader, {k: v for k, v in table.items() if k != "segment"},
                            path="mission")
    segs = table.get("segment")
    if not isinstance(segs, list | tuple) or not segs:
        raise ConfigError("mission.segment: expected a non-empty list of segments")
    if len(segs) > MAX_SEGMENTS:
        raise ConfigError(f"mission.segment: {len(segs)} segments > {MAX_SEGMENTS}")
    segments = tuple(_segment(f"mission.segment[{i}]", s) for i, s in enumerate(segs))
    for i, seg in enumerate(segments[:-1]):
        if isinstance(seg, LandSegment):
            raise ConfigError(f"mission.segment[{i}].land: a land segment must be the last one "
                              "(the flight ends at its touchdown)")
    if header.start_position_ned_m is not None:
        mission = Mission(header, segments)
        mission.trajectory()  # zero-length moves with speed etc. are caught here
        return mission
    return Mission(header, segments)


def load_mission(path: str | Path) -> Mission:
    """Load and validate a mission TOML file."""
    data = read_toml(path)
    if "mission" not in data:
        raise ConfigError(f"{path}: missing table [mission]")
    try:
        return mission_from_mapping(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def mission_path(name_or_path: str | Path) -> Path:
    """Resolve ``hover`` / ``paper_case1`` to ``configs/missions/<name>.toml``."""
    from quadinv_mav.config.vehicle import CONFIG_DIR

    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    return CONFIG_DIR / "missions" / f"{name_or_path}.toml"
