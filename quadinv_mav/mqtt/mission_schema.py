"""Validation of a mission given as JSON (the TOML mission schema of docs/ARCHITECTURE.md).

This is the one place the MQTT intake validates missions. When the controller's
``quadinv_mav.control.mission.mission_from_mapping`` exists it is used (it raises ConfigError
naming the field); until then the schema is checked here with the same field names and
units. Either way the result is the validated ``[mission]`` table, handed on unchanged.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from quadinv_mav.config.spec import ConfigError, load_dataclass, param

MAX_SEGMENTS = 1000
_POS_LIMIT_M = 1e5


@dataclass(frozen=True)
class MissionHeaderSpec:
    name: str = param("Mission name")
    description: str = param("What the mission does", default="")
    start_position_ned_m: tuple[float, float, float] | None = param(
        "Start position, PX4 local NED (default: where the vehicle is)", unit="m",
        default=None, min=-_POS_LIMIT_M, max=_POS_LIMIT_M)
    start_yaw_deg: float | None = param("Start yaw, clockwise from north", unit="deg",
                                        default=None, min=-360.0, max=360.0)
    disturbance: str | None = param("Emulator-applied input disturbance name", default=None)


@dataclass(frozen=True)
class MoveSegmentSpec:
    to_position_ned_m: tuple[float, float, float] = param(
        "Segment end position, PX4 local NED", unit="m", min=-_POS_LIMIT_M, max=_POS_LIMIT_M)
    duration_s: float | None = param("Segment duration", unit="s", default=None,
                                     min=0.0, min_exclusive=True, max=86400.0)
    speed_m_s: float | None = param("Mean speed along the segment", unit="m/s", default=None,
                                    min=0.0, min_exclusive=True, max=100.0)
    yaw_deg: float | None = param("Yaw at the end of the segment", unit="deg", default=None,
                                  min=-360.0, max=360.0)

    def __post_init__(self) -> None:
        if (self.duration_s is None) == (self.speed_m_s is None):
            raise ConfigError("give exactly one of duration_s or speed_m_s")


@dataclass(frozen=True)
class HoverSegmentSpec:
    hover_s: float = param("Hover time", unit="s", min=0.0, max=86400.0)


@dataclass(frozen=True)
class LandSegmentSpec:
    land: bool = param("Land at the current horizontal position")

    def __post_init__(self) -> None:
        if not self.land:
            raise ConfigError("land: must be true (omit the segment otherwise)")


def _check_segment(path: str, seg: Any) -> None:
    if not isinstance(seg, Mapping):
        raise ConfigError(f"{path}: expected a table, got {type(seg).__name__}")
    if "to_position_ned_m" in seg:
        load_dataclass(MoveSegmentSpec, seg, path=path)
    elif "hover_s" in seg:
        load_dataclass(HoverSegmentSpec, seg, path=path)
    elif "land" in seg:
        load_dataclass(LandSegmentSpec, seg, path=path)
    else:
        raise ConfigError(f"{path}: a segment needs to_position_ned_m, hover_s or land")


def _validate_here(table: Mapping[str, Any]) -> Mapping[str, Any]:
    if not isinstance(table, Mapping):
        raise ConfigError(f"mission: expected a table, got {type(table).__name__}")
    header = {k: v for k, v in table.items() if k != "segment"}
    load_dataclass(MissionHeaderSpec, header, path="mission")
    segments = table.get("segment")
    if not isinstance(segments, list) or not segments:
        raise ConfigError("mission.segment: expected a non-empty list of segments")
    if len(segments) > MAX_SEGMENTS:
        raise ConfigError(f"mission.segment: {len(segments)} segments > {MAX_SEGMENTS}")
    for i, seg in enumerate(segments):
        _check_segment(f"mission.segment[{i}]", seg)
    return table


def _controller_validator() -> Callable[[Mapping[str, Any]], Any] | None:
    try:
        module = importlib.import_module("quadinv_mav.control.mission")
    except ModuleNotFoundError as exc:
        if exc.name in ("quadinv_mav.control.mission",):
            return None
        raise
    fn = getattr(module, "mission_from_mapping", None)
    return fn if callable(fn) else None


def validate_mission(table: Any) -> Mapping[str, Any]:
    """Check a ``[mission]`` table; return it, or raise ConfigError naming the field."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"mission: expected a table, got {type(table).__name__}")
    fn = _controller_validator()
    if fn is None:
        return _validate_here(table)
    try:
        fn({"mission": table})
    except ConfigError:
        raise
    except (TypeError, ValueError, KeyError) as exc:
        raise ConfigError(f"mission: {exc}") from None
    return table
