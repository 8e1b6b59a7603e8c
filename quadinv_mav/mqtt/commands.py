"""Parsing and validation of command payloads from ``<prefix>/<vehicle>/cmd`` (docs/MQTT.md).

``parse_command(payload)`` turns raw bytes into a :class:`ParsedCommand` (a typed
``offboard.interfaces.Command`` with its id) or raises :class:`CommandRejected` carrying the id
(when one could be read) and a reason naming the field. Nothing here has side effects: a
command is either wholly valid or rejected before anything is applied.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from quadinv_mav.config.spec import ConfigError, load_dataclass, param
from quadinv_mav.mqtt.jsonio import MAX_PAYLOAD_BYTES, PayloadError, decode_json, encode_json
from quadinv_mav.mqtt.limits import (
    MAX_COMMAND_DURATION_S,
    MAX_COMMAND_SEGMENTS,
    MIN_MOVE_SPEED_M_S,
)
from quadinv_mav.mqtt.mission_schema import validate_mission
from quadinv_mav.offboard.interfaces import (
    AbortCommand,
    Command,
    GotoCommand,
    HoldCommand,
    LandCommand,
    MissionCommand,
)

CommandId = str | int
COMMAND_NAMES = ("goto", "mission", "hold", "land", "abort")
MAX_ID_LENGTH = 128
_POS_LIMIT_M = 1e5


class CommandRejected(Exception):
    """A command payload that cannot be accepted; ``command_id`` is None if unreadable."""

    def __init__(self, command_id: CommandId | None, reason: str) -> None:
        super().__init__(reason)
        self.command_id = command_id
        self.reason = reason


@dataclass(frozen=True)
class ParsedCommand:
    command_id: CommandId
    command: Command
    fingerprint: bytes
    """Canonical JSON of the payload, to tell a redelivery from a reused id."""


@dataclass(frozen=True)
class GotoSpec:
    position_ned_m: tuple[float, float, float] = param(
        "Target position, PX4 local NED", unit="m", min=-_POS_LIMIT_M, max=_POS_LIMIT_M)
    yaw_deg: float | None = param("Target yaw, clockwise from north", unit="deg", default=None,
                                  min=-360.0, max=360.0)
    # Tighter than a mission segment's (0, 100] m/s and (0, 86400] s: see limits.py.
    speed_m_s: float | None = param("Mean speed of the move", unit="m/s", default=None,
                                    min=MIN_MOVE_SPEED_M_S, max=100.0)
    duration_s: float | None = param("Duration of the move", unit="s", default=None,
                                     min=0.0, min_exclusive=True, max=MAX_COMMAND_DURATION_S)

    def __post_init__(self) -> None:
        if self.speed_m_s is not None and self.duration_s is not None:
            raise ConfigError("give speed_m_s or duration_s, not both")


def _read_id(doc: Mapping[str, Any]) -> CommandId:
    if "id" not in doc:
        raise CommandRejected(None, "id: missing (every command needs an id)")
    cid = doc["id"]
    if isinstance(cid, bool) or not isinstance(cid, str | int):
        raise CommandRejected(None, f"id: expected a string or an integer, got {cid!r}"[:200])
    if isinstance(cid, str) and not 1 <= len(cid) <= MAX_ID_LENGTH:
        raise CommandRejected(None, f"id: must be 1-{MAX_ID_LENGTH} characters")
    if isinstance(cid, int) and abs(cid) >= 2**63:
        raise CommandRejected(None, "id: integer out of range")
    return cid


def _build(name: str, args: Mapping[str, Any], max_segments: int) -> Command:
    if name == "goto":
        g = load_dataclass(GotoSpec, args)
        return GotoCommand(g.position_ned_m, g.yaw_deg, g.speed_m_s, g.duration_s)
    if name == "mission":
        if "mission" not in args:
            raise ConfigError("mission: missing (the [mission] table of the mission schema)")
        unknown = sorted(set(args) - {"mission"})
        if unknown:
            raise ConfigError(f"{unknown[0]}: unknown key (known: mission)")
        return MissionCommand(validate_mission(args["mission"], max_segments))
    if args:
        raise ConfigError(f"{sorted(args)[0]}: unknown key ({name} takes no arguments)")
    if name == "hold":
        return HoldCommand()
    if name == "land":
        return LandCommand()
    return AbortCommand()


def parse_command(payload: bytes | bytearray | str, *, max_bytes: int = MAX_PAYLOAD_BYTES,
                  max_mission_segments: int = MAX_COMMAND_SEGMENTS) -> ParsedCommand:
    """Validate one command payload; raise CommandRejected with the reason otherwise."""
    try:
        doc = decode_json(payload, max_bytes=max_bytes)
    except PayloadError as exc:
        raise CommandRejected(None, str(exc)) from None
    if not isinstance(doc, dict):
        raise CommandRejected(None, f"expected a JSON object, got {type(doc).__name__}")
    cid = _read_id(doc)
    name = doc.get("command")
    if name is None:
        raise CommandRejected(cid, f"command: missing (one of {', '.join(COMMAND_NAMES)})")
    if name not in COMMAND_NAMES:
        raise CommandRejected(
            cid, f"command: unknown command {str(name)[:40]!r} (one of {', '.join(COMMAND_NAMES)})"
        )
    args = {k: v for k, v in doc.items() if k not in ("id", "command")}
    try:
        command = _build(name, args, max_mission_segments)
    except ConfigError as exc:
        text = str(exc)
        raise CommandRejected(cid, text if text.startswith(name) else f"{name}: {text}") from None
    fingerprint = encode_json({k: doc[k] for k in sorted(doc)})
    return ParsedCommand(cid, command, fingerprint)
