"""Waiting for the landing to end: landed and disarmed, disarming ourselves if PX4 does not.

While PX4 flies AUTO.LAND (or our descent flies the landing, or it touched down), poll the
tracker on the flight clock: disarmed -> done; on the ground (PX4's landed state, or our own
touchdown) for 3 s and still armed -> DISARM (again every 3 s; PX4's COM_DISARM_LAND, 2 s by
default, normally disarms first);
``land_timeout_s`` -> give up (logged). In lockstep the clock may stand still for ever (the
emulator is gone): ``lockstep_silence_s`` of wall time without simulated time ends the wait.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from quadinv_mav.errors import QuadinvError
from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.offboard import px4
from quadinv_mav.offboard.clock import LockstepClock, WallClock
from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.telemetry import TelemetryTracker

log = logging.getLogger(__name__)

DISARM_AFTER_GROUND_S = 3.0
"""On the ground this long (flight clock, s) and still armed: we disarm."""


async def wait_landed(link: MavLink, target: Target, tracker: TelemetryTracker,
                      clock: WallClock | LockstepClock, p: OffboardParams,
                      deadline_s: float, *, landed: Callable[[], bool] | None = None) -> None:
    """Until disarmed, the flight clock's ``deadline_s``, or a lockstep clock gone still
    (``landed``: our own touchdown, which counts as on the ground as PX4's landed state
    does)."""
    t_ground: float | None = None
    frozen = (clock.now(), time.monotonic())  # lockstep: the clock may stop for ever
    while clock.now() < deadline_s:
        if not tracker.armed and tracker.heartbeat_seen:
            return
        if clock.now() != frozen[0]:
            frozen = (clock.now(), time.monotonic())
        elif time.monotonic() - frozen[1] > p.lockstep_silence_s:
            log.error("the flight clock stood still %.1f s of wall time while landing: "
                      "giving up on the landing (the emulator is gone)", p.lockstep_silence_s)
            return
        if tracker.on_ground or (landed is not None and landed()):
            t_ground = t_ground if t_ground is not None else clock.now()
            if clock.now() - t_ground > DISARM_AFTER_GROUND_S:
                try:
                    await px4.disarm(link, target)
                except QuadinvError as exc:
                    log.warning("disarm: %s", exc)
                t_ground = clock.now()
        await clock.sleep(0.02, wall_timeout_s=1.0)
    log.error("not disarmed %.0f s after landing started", p.land_timeout_s)
