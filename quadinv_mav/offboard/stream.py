"""The setpoint stream: encoding, sending, deadline accounting, the lockstep stream hold.

Every setpoint of the flight leaves through :meth:`SetpointStream.send` (the control loops,
the watchdog); the stall watchdog thread sends :meth:`keepalive_frame`. ``hover`` / ``idle``
are the hold setpoints (hover thrust, zero rates; zero thrust). In lockstep, :meth:`hold`
stops granting simulated time (no setpoint) until :meth:`release`, so that a command takes
effect at a tick that does not depend on wall-clock round trips.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.offboard.deadline import DeadlineMonitor
from quadinv_mav.offboard.output import ActuatorsMapper, RatesMapper, Setpoint
from quadinv_mav.offboard.telemetry import TelemetryTracker

log = logging.getLogger(__name__)

MSG_SET_ATTITUDE_TARGET = mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
MSG_SET_ACTUATOR_CONTROL_TARGET = mavlink2.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET


def wire(mode: str, sp: Setpoint, t_s: float, tgt: Target) -> tuple[int, tuple[Any, ...]]:
    """(message id, field values) of a setpoint in the output mode, at flight time t_s."""
    if mode == "rates":
        w = sp.omega_cmd_frd_rad_s
        return MSG_SET_ATTITUDE_TARGET, (
            int(t_s * 1000) & 0xFFFFFFFF, tgt.sysid, tgt.compid, 0x80,
            (1.0, 0.0, 0.0, 0.0), w[0], w[1], w[2], sp.thrust_norm)
    c = sp.controls
    return MSG_SET_ACTUATOR_CONTROL_TARGET, (
        int(t_s * 1e6), 0, tgt.sysid, tgt.compid, (c[0], c[1], c[2], c[3], 0.0, 0.0, 0.0, 0.0))


class SetpointStream:
    def __init__(self, link: MavLink, mapper: RatesMapper | ActuatorsMapper,
                 monitor: DeadlineMonitor, tracker: TelemetryTracker, *, lockstep: bool) -> None:
        self.link = link
        self.mapper = mapper
        self.monitor = monitor
        self.tracker = tracker
        self.lockstep = lockstep
        self.target: Target | None = None
        self.idle = mapper.hold(0.0)
        self.hover = mapper.hold(mapper.thrust.hover_norm)
        self.last_sp: Setpoint = self.idle
        self.last_send_wall = 0.0
        self.gate = asyncio.Event()
        """Set while the stream flows (lockstep: cleared by :meth:`hold`)."""
        self.gate.set()
        self._holds = 0

    def send(self, sp: Setpoint, t_s: float, *, pace: bool, fresh: bool = False) -> None:
        """Encode and send; ``fresh``: right after the pacing message (latency sample)."""
        assert self.target is not None
        link = self.link
        link.send_values(*wire(self.mapper.mode, sp, t_s, self.target))
        # the setpoint left when the transport took it (the tlog tap runs after that)
        now_wall = link.last_tx_mono
        latency = now_wall - self.tracker.t_pacing_mono if fresh else None
        mon = self.monitor
        mon.record_send(t_s, now_wall, latency, pace=pace)
        note = mon.late_note(now_wall)
        if note is not None:
            log.warning("%s", note)
        self.last_sp = sp
        self.last_send_wall = now_wall

    def keepalive_frame(self, flying: bool, t_s: float) -> bytes:
        """A hold setpoint (hover while flying, idle on the ground), encoded with our identity."""
        assert self.target is not None
        sp = self.hover if flying else self.idle
        return self.link.encode_values(*wire(self.mapper.mode, sp, t_s, self.target))

    def hold(self) -> None:
        """Lockstep: no setpoint until :meth:`release` (without lockstep it does nothing)."""
        if self.lockstep:
            self._holds += 1
            self.gate.clear()

    def release(self) -> None:
        if self.lockstep and self._holds > 0:
            self._holds -= 1
            if self._holds == 0:
                self.gate.set()
