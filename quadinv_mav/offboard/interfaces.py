"""The boundary between a flight and its remote adapters (MQTT, future GCS bridges).

A running flight offers a :class:`VehicleCommander` to adapters and feeds them through a
:class:`TelemetrySink`. Both sides are asyncio-friendly and non-blocking for the control loop:
``TelemetrySink.publish`` must return immediately (latest value wins); ``submit`` validates the
whole command first and applies it atomically, or rejects it with a reason and changes nothing.

Positions are PX4 local NED metres, yaw in degrees clockwise from north (what PX4 users type).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, Protocol

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class GotoCommand:
    position_ned_m: Vec3
    yaw_deg: float | None = None
    speed_m_s: float | None = None
    duration_s: float | None = None


@dataclass(frozen=True)
class MissionCommand:
    mission: Mapping[str, Any]
    """The TOML mission schema (docs/MISSIONS.md) as a mapping, already JSON-decoded."""


@dataclass(frozen=True)
class HoldCommand:
    pass


@dataclass(frozen=True)
class LandCommand:
    pass


@dataclass(frozen=True)
class AbortCommand:
    """Stop the mission now: land in place and disarm (not a motor kill)."""


Command = GotoCommand | MissionCommand | HoldCommand | LandCommand | AbortCommand


@dataclass(frozen=True)
class CommandResult:
    accepted: bool
    reason: str = ""


class VehicleCommander(Protocol):
    @property
    def vehicle_id(self) -> str: ...

    async def submit(self, command: Command) -> CommandResult: ...


TopicKind = Literal["state", "control", "stats"]


class TelemetrySink(Protocol):
    def publish(self, kind: TopicKind, payload: Mapping[str, Any]) -> None:
        """Hand over the newest payload; never blocks, never raises into the control loop."""
        ...
