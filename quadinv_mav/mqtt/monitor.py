"""The fleet view behind ``quadinv-mav mqtt-monitor``: every vehicle seen under a prefix.

``FleetView.ingest(topic, payload, now_unix_s)`` folds one message into per-vehicle rows
(bad payloads are counted and ignored); ``rows(now_unix_s)`` gives one dict per vehicle,
sorted by id, with the state age from the publisher's ``sent_unix_s`` (so a retained,
old state shows its real age). ``render_table`` draws them as text.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from quadinv_mav.mqtt.jsonio import PayloadError, decode_json
from quadinv_mav.mqtt.topics import split_vehicle_topic

WATCHED_KINDS = ("state", "control", "stats", "status", "ground_truth")


def _num(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        return None
    return float(x)


def _vec3(x: Any) -> list[float | None] | None:
    if not isinstance(x, list) or len(x) != 3:
        return None
    return [_num(v) for v in x]


@dataclass
class VehicleRow:
    vehicle_id: str
    status: str = "?"
    state_sent_unix_s: float | None = None
    mode: str | None = None
    armed: bool | None = None
    position_ned_m: list[float | None] | None = None
    error_m: float | None = None
    loop_rate_hz: float | None = None
    truth_position_ned_m: list[float | None] | None = None
    messages: int = 0

    def as_dict(self, now_unix_s: float) -> dict[str, Any]:
        sent = self.state_sent_unix_s
        age = None if sent is None else max(0.0, now_unix_s - sent)
        return {
            "vehicle_id": self.vehicle_id, "status": self.status,
            "state_age_s": None if age is None else round(age, 3),
            "mode": self.mode, "armed": self.armed, "position_ned_m": self.position_ned_m,
            "error_m": self.error_m, "loop_rate_hz": self.loop_rate_hz,
            "truth_position_ned_m": self.truth_position_ned_m, "messages": self.messages,
        }


@dataclass
class FleetView:
    prefix: str
    vehicles: dict[str, VehicleRow] = field(default_factory=dict)
    bad_payloads: int = 0

    def subscriptions(self) -> list[str]:
        return [f"{self.prefix}/+/{kind}" for kind in WATCHED_KINDS]

    def ingest(self, topic: str, payload: bytes | str) -> None:
        where = split_vehicle_topic(self.prefix, topic)
        if where is None or where[1] not in WATCHED_KINDS:
            return
        vid, kind = where
        try:
            body = decode_json(payload)
        except PayloadError:
            self.bad_payloads += 1
            return
        if not isinstance(body, dict):
            self.bad_payloads += 1
            return
        row = self.vehicles.setdefault(vid, VehicleRow(vid))
        row.messages += 1
        if kind == "status":
            s = body.get("status")
            row.status = s if s in ("online", "offline") else "?"
        elif kind == "state":
            row.state_sent_unix_s = _num(body.get("sent_unix_s"))
            mode = body.get("mode")
            row.mode = mode if isinstance(mode, str) else None
            armed = body.get("armed")
            row.armed = armed if isinstance(armed, bool) else None
            row.position_ned_m = _vec3(body.get("position_ned_m"))
        elif kind == "control":
            row.error_m = _num(body.get("position_error_m"))
        elif kind == "stats":
            row.loop_rate_hz = _num(body.get("loop_rate_hz"))
        elif kind == "ground_truth":
            row.truth_position_ned_m = _vec3(body.get("position_ned_m"))

    def rows(self, now_unix_s: float) -> list[dict[str, Any]]:
        return [self.vehicles[k].as_dict(now_unix_s) for k in sorted(self.vehicles)]


def _fmt(x: Any, spec: str = ".2f") -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return format(x, spec)
    if isinstance(x, list):
        return "(" + ", ".join(_fmt(v, ".1f") for v in x) + ")"
    return str(x)


_COLUMNS = (("vehicle", "vehicle_id"), ("status", "status"), ("age_s", "state_age_s"),
            ("mode", "mode"), ("armed", "armed"), ("position_ned_m", "position_ned_m"),
            ("error_m", "error_m"), ("loop_hz", "loop_rate_hz"))


def render_table(rows: list[dict[str, Any]]) -> str:
    """A plain-text table, one line per vehicle."""
    if not rows:
        return "no vehicles seen"
    cells = [[h for h, _ in _COLUMNS]]
    for r in rows:
        cells.append([_fmt(r[k], ".1f" if k in ("state_age_s", "loop_rate_hz") else ".2f")
                      for _, k in _COLUMNS])
    widths = [max(len(row[i]) for row in cells) for i in range(len(_COLUMNS))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip()
                     for row in cells)
