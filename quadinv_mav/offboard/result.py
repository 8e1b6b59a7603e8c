"""The flight's configuration and its summary (``fly --json``), shared by both backends."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from quadinv_mav.config.vehicle import VehicleParams
from quadinv_mav.control.gains import Gains
from quadinv_mav.control.limits import Limits
from quadinv_mav.control.mission import Mission
from quadinv_mav.offboard.deadline import DeadlineMonitor
from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.record import FlightRecord
from quadinv_mav.offboard.telemetry import TelemetryTracker

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class FlightConfig:
    vehicle: VehicleParams
    gains: Gains
    mission: Mission
    limits: Limits = field(default_factory=Limits)
    params: OffboardParams = field(default_factory=OffboardParams)
    output: str = "rates"
    target_sysid: int | None = None
    discover_timeout_s: float = 10.0
    preflight_force: bool = False
    """Fly despite a preflight finding that ends the flight in a failsafe (``fly --force``)."""


@dataclass
class FlightResult:
    """The summary of a flight (``to_json`` gives the ``fly --json`` object)."""

    mission: str
    output: str
    lockstep: bool
    rms_pos_err_m: Vec3
    max_pos_err_m: Vec3
    loop_rate_hz: float
    missed_deadlines: int
    landed: bool
    disarmed: bool
    mission_completed: bool
    failsafe: str
    duration_s: float
    jitter_p50_ms: float
    jitter_p99_ms: float
    latency_p50_us: float
    latency_p99_us: float
    watchdog_sends: int
    setpoints_sent: int
    telemetry_rates_hz: dict[str, float]
    autopilot_version: str
    events: list[tuple[float, str]] = field(default_factory=list)
    remote: dict[str, Any] = field(default_factory=dict)  # adapters' summaries (mqtt: acks)

    def to_json(self) -> dict[str, Any]:
        """Plain JSON values; a figure that does not exist (no mission sample: the errors
        are NaN) is ``null``, so the object stays strict JSON."""
        d = dict(self.__dict__)
        d["events"] = [[round(t, 3), what] for t, what in self.events]
        d["rms_pos_err_m"] = [_json_float(v, 6) for v in self.rms_pos_err_m]
        d["max_pos_err_m"] = [_json_float(v, 6) for v in self.max_pos_err_m]
        for k in ("loop_rate_hz", "duration_s", "jitter_p50_ms", "jitter_p99_ms",
                  "latency_p50_us", "latency_p99_us"):
            d[k] = _json_float(d[k], 4)
        return d


def _json_float(v: float, digits: int) -> float | None:
    return round(float(v), digits) if math.isfinite(v) else None


@dataclass
class Outcome:
    """What the sequence decided about the flight (set by the sequence's actions)."""

    failsafe: str = ""
    """The first unplanned reason to hold or land ("" when none)."""
    mission_completed: bool = False


def summarize(cfg: FlightConfig, *, lockstep: bool, monitor: DeadlineMonitor,
              record: FlightRecord, tracker: TelemetryTracker, outcome: Outcome,
              duration_s: float, telemetry_rates_hz: dict[str, float], autopilot_version: str,
              events: list[tuple[float, str]]) -> FlightResult:
    """The :class:`FlightResult` of a flight from its parts (both backends)."""
    s = monitor.stats()
    rms, mx = record.errors()
    return FlightResult(
        mission=cfg.mission.name, output=cfg.output, lockstep=lockstep,
        rms_pos_err_m=rms, max_pos_err_m=mx, loop_rate_hz=s.rate_hz,
        missed_deadlines=s.missed_deadlines, landed=tracker.on_ground,
        disarmed=not tracker.armed, mission_completed=outcome.mission_completed,
        failsafe=outcome.failsafe, duration_s=duration_s,
        jitter_p50_ms=s.jitter_p50_ms, jitter_p99_ms=s.jitter_p99_ms,
        latency_p50_us=s.latency_p50_us, latency_p99_us=s.latency_p99_us,
        watchdog_sends=s.watchdog_sends, setpoints_sent=s.sent,
        telemetry_rates_hz=telemetry_rates_hz, autopilot_version=autopilot_version,
        events=list(events))
