"""Validation of a mission given as JSON: the controller's own mission schema, nothing else.

A ``mission`` command carries the ``[mission]`` table of the TOML mission schema
(docs/ARCHITECTURE.md). It is checked with ``quadinv_mav.control.mission.mission_from_mapping``
(the same code that loads mission files, so a mission valid on disk is valid over MQTT and
vice versa); its ConfigError names the field. On top of it, the bounds of ``limits.py``: at most
``MAX_COMMAND_SEGMENTS`` segments (counted first), move
segments given by speed at least 0.1 m/s, and the whole mission (its trajectory computed from
its ``start_position_ned_m``, else from its first move's target) at most an hour; a segment
too short to compute (``hover_s: 1e-300``) is a rejection with a reason, not a
ZeroDivisionError in the flight. The table is handed on unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from quadinv_mav.config.spec import ConfigError
from quadinv_mav.control.mission import MoveSegment, mission_from_mapping
from quadinv_mav.frames import Vec3
from quadinv_mav.mqtt.limits import (
    MAX_COMMAND_DURATION_S,
    MAX_COMMAND_SEGMENTS,
    MIN_MOVE_SPEED_M_S,
)


def validate_mission(table: Any, max_segments: int = MAX_COMMAND_SEGMENTS) -> Mapping[str, Any]:
    """Check a ``[mission]`` table; return it, or raise ConfigError naming the field."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"mission: expected a table, got {type(table).__name__}")
    segs = table.get("segment")
    if isinstance(segs, list) and len(segs) > max_segments:
        # counted before any segment is validated: the flight computes the trajectory of
        # every segment in its own loop when it takes the command
        raise ConfigError(f"mission.segment: {len(segs)} segments > {max_segments} in a "
                          "command")
    try:
        mission = mission_from_mapping({"mission": table})
    except ConfigError:
        raise
    except (TypeError, ValueError, KeyError, ArithmeticError) as exc:
        # The controller's checks are meant to raise ConfigError; anything else is still a
        # rejection with a reason, never a crash of the intake.
        raise ConfigError(f"mission: {exc}") from None
    for i, seg in enumerate(mission.segments):
        if isinstance(seg, MoveSegment) and seg.speed_m_s is not None \
                and seg.speed_m_s < MIN_MOVE_SPEED_M_S:
            raise ConfigError(f"mission.segment[{i}].speed_m_s: {seg.speed_m_s:g} m/s must "
                              f"be >= {MIN_MOVE_SPEED_M_S:g} m/s in a command")
    # Where the vehicle will be is not known here; the first move's target stands in for it
    # (the start_position_ned_m of the header, when given, is used by trajectory() instead).
    start: Vec3 = next((seg.to_position_ned_m for seg in mission.segments
                        if isinstance(seg, MoveSegment)), (0.0, 0.0, 0.0))
    try:
        duration_s = mission.trajectory(start, 0.0).duration_s
    except ArithmeticError as exc:
        raise ConfigError(f"mission: a segment is too short to compute ({exc})") from None
    if not duration_s <= MAX_COMMAND_DURATION_S:
        raise ConfigError(f"mission: lasts {duration_s:.0f} s, more than the "
                          f"{MAX_COMMAND_DURATION_S:.0f} s one command may describe")
    return table
