"""Reporting as listeners: of the sequence's transitions and of the pipeline's step outputs.

- :class:`EventLog` (a :class:`~quadinv_mav.offboard.sequence.SequenceMachine` listener): the
  flight's event list ``(flight s, text)`` of the summary and ``fly --json``, and the progress
  line ``phase X`` when the public phase changes.
- :class:`StepReporter` (called with each tick's setpoint and, when the controller ran, its
  :class:`~quadinv_mav.offboard.pipeline.StepOutput`): the flight record (CSV, tracking
  figures), progress lines every 0.5 s of wall time, and the MQTT payloads of docs/MQTT.md
  (offered to the sinks every ``PUBLISH_INTERVAL_S`` of wall time; built by
  ``quadinv_mav.mqtt.payloads``). A report never breaks the loop.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping
from typing import Any

from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mqtt.payloads import control_payload, state_payload, stats_payload
from quadinv_mav.offboard.deadline import DeadlineMonitor
from quadinv_mav.offboard.interfaces import TelemetrySink
from quadinv_mav.offboard.output import Setpoint
from quadinv_mav.offboard.pipeline import StepOutput
from quadinv_mav.offboard.record import FlightRecord
from quadinv_mav.offboard.sequence import Record
from quadinv_mav.offboard.telemetry import TelemetryTracker

log = logging.getLogger(__name__)

Progress = Callable[[Mapping[str, Any]], None]

PUBLISH_INTERVAL_S = 0.05
"""Wall time between two offers of the telemetry payloads to the sinks (at most 20 Hz)."""
PROGRESS_INTERVAL_S = 0.5
"""Wall time between two progress lines."""


def landed_state_name(v: int) -> str:
    e = mavlink2.enums["MAV_LANDED_STATE"].get(v)
    return e.name.removeprefix("MAV_LANDED_STATE_") if e else str(v)


class EventLog:
    """The sequence's transitions as the flight's events (times from ``t_start``)."""

    def __init__(self, progress: Progress | None) -> None:
        self.progress = progress
        self.events: list[tuple[float, str]] = []
        self.t_start = 0.0

    def add(self, t_s: float, text: str) -> None:
        self.events.append((t_s - self.t_start, text))

    def __call__(self, rec: Record) -> None:
        self.add(rec.t_s, rec.event.text)
        if self.progress is not None and rec.target.phase != rec.source.phase:
            self.progress({"event": f"phase {rec.target.phase}", "t_s": rec.t_s - self.t_start})


class StepReporter:
    """Record, progress lines and MQTT payloads from each tick's outputs."""

    def __init__(self, tracker: TelemetryTracker, monitor: DeadlineMonitor,
                 sinks: tuple[TelemetrySink, ...], progress: Progress | None,
                 phase: Callable[[], str]) -> None:
        self.tracker = tracker
        self.monitor = monitor
        self.sinks = sinks
        self.progress = progress
        self.phase = phase
        self.record = FlightRecord()
        self.t_start = 0.0
        self.last: StepOutput | None = None
        """The newest tick that ran the controller (None: this tick did not)."""
        self._compute = [0.0, 0.0]  # compute time (wall s) and steps since the last stats
        self._wall = [0.0, 0.0]  # last progress line, last publication (wall s)
        self._stats_from = 0

    def on_step(self, t_s: float, sp: Setpoint, step: StepOutput | None, in_mission: bool,
                compute_s: float) -> None:
        self.last = step
        c = self._compute
        c[0] += compute_s
        c[1] += 1
        if step is not None:
            est = step.estimate
            pos = est.pos_ned_m
            assert pos is not None
            self.record.add(t_s - self.t_start, step.reference.ref_ned_m, pos, sp,
                            step.output, in_mission, est.sample_age_s, est.horizon_s)
        if self.sinks or self.progress is not None:
            self._report(t_s, sp)

    def _report(self, t: float, sp: Setpoint) -> None:
        now = time.monotonic()
        tr = self.tracker
        step = self.last
        pos = tr.pos_ned_m
        if (self.progress is not None and step is not None and pos is not None
                and now - self._wall[0] >= PROGRESS_INTERVAL_S):
            self._wall[0] = now
            self.progress({"t_s": t - self.t_start, "phase": self.phase(),
                           "segment": step.reference.segment, "pos_ned_m": pos,
                           "err_m": math.dist(pos, step.reference.ref_ned_m),
                           "thrust_norm": sp.thrust_norm})
        if not self.sinks or now - self._wall[1] < PUBLISH_INTERVAL_S \
                or pos is None or tr.q_ned_frd is None:
            return
        self._wall[1] = now
        t_s = t - self.t_start
        try:
            payloads: list[tuple[Any, dict[str, Any]]] = [("state", self._state_payload(t_s))]
            if step is not None:
                c = control_payload(t_s=t_s, output=step.output,
                                    reference=step.reference.ref, position_ned_m=pos)
                c["thrust_norm"] = round(sp.thrust_norm, 5)
                c["omega_cmd_frd_rad_s"] = [round(w, 5) for w in sp.omega_cmd_frd_rad_s]
                c["setpoint_saturated"] = bool(sp.saturated)
                payloads.append(("control", c))
            payloads.append(("stats", self._stats_payload(t_s, t)))
        except Exception:  # a report must never break the loop
            log.exception("building the telemetry payloads failed")
            return
        for sink in self.sinks:
            for kind, body in payloads:
                try:
                    sink.publish(kind, body)
                except Exception:  # a sink must never break the loop
                    log.exception("telemetry sink failed")

    def _state_payload(self, t_s: float) -> dict[str, Any]:
        tr = self.tracker
        assert tr.pos_ned_m is not None and tr.q_ned_frd is not None
        body = state_payload(
            t_s=t_s, position_ned_m=tr.pos_ned_m, velocity_ned_m_s=tr.vel_ned_m_s,
            q_ned_frd=tr.q_ned_frd, omega_frd_rad_s=tr.omega_frd_rad_s, mode=tr.mode_name,
            armed=tr.armed, battery_v=tr.battery_v,
            battery_remaining_pct=tr.battery_remaining_pct, health=tr.health)
        body["phase"] = self.phase()
        if self.last is not None:
            body["segment"] = self.last.reference.segment
        body["landed_state"] = landed_state_name(tr.landed_state)
        return body

    def _stats_payload(self, t_s: float, t: float) -> dict[str, Any]:
        """Loop statistics since the previous stats payload (periods on the flight clock in
        lockstep, on the wall clock otherwise; compute time of the steps, wall)."""
        mon = self.monitor
        iv = mon.wall_intervals_since(self._stats_from)
        self._stats_from += len(iv)
        comp, n = self._compute
        self._compute = [0.0, 0.0]
        s = mon.stats_window(iv)
        age = self.tracker.age_s(t)
        return stats_payload(
            t_s=t_s, loop_rate_hz=s["rate_hz"], period_mean_ms=s["period_mean_ms"],
            period_max_ms=s["period_max_ms"],
            compute_mean_us=comp / n * 1e6 if n else 0.0, deadline_misses=mon.missed,
            telemetry_age_ms=age * 1e3 if math.isfinite(age) else None,
            extra={"jitter_p50_ms": round(s["jitter_p50_ms"], 4),
                   "jitter_p99_ms": round(s["jitter_p99_ms"], 4),
                   "setpoints_sent": mon.sent, "watchdog_sends": mon.watchdog_sends})
