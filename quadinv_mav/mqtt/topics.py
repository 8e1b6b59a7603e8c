"""Topic names: ``<prefix>/<vehicle>/<kind>`` (docs/MQTT.md)."""

from __future__ import annotations

from dataclasses import dataclass

from quadinv_mav.mqtt.settings import check_prefix, check_topic_level

DEFAULT_PREFIX = "quadinv"
TELEMETRY_KINDS = ("state", "control", "stats")


@dataclass(frozen=True)
class VehicleTopics:
    prefix: str
    vehicle_id: str

    def __post_init__(self) -> None:
        check_prefix(self.prefix)
        check_topic_level("vehicle_id", self.vehicle_id)

    def topic(self, kind: str) -> str:
        return f"{self.prefix}/{self.vehicle_id}/{kind}"

    @property
    def cmd(self) -> str:
        return self.topic("cmd")

    @property
    def ack(self) -> str:
        return self.topic("ack")

    @property
    def status(self) -> str:
        return self.topic("status")


def split_vehicle_topic(prefix: str, topic: str) -> tuple[str, str] | None:
    """``(vehicle_id, kind)`` of ``<prefix>/<vehicle>/<kind>``, or None for other topics."""
    head = prefix + "/"
    if not topic.startswith(head):
        return None
    rest = topic[len(head):].split("/")
    if len(rest) != 2 or not rest[0] or not rest[1]:
        return None
    return rest[0], rest[1]
