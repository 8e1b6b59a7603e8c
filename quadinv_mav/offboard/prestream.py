"""The pre-stream (PX4 wants > 1 s of setpoints before offboard) and its clock checks.

While idle setpoints stream: request LOCAL_POSITION_NED and ATTITUDE_QUATERNION at the loop
rate (SET_MESSAGE_INTERVAL, achieved rates measured), wait for the first state, stream for
``prestream_s`` of our clock and of the autopilot's, then judge the two clocks against each
other: a lockstep emulator flown on the wall clock (or a real-time autopilot flown with
``--lockstep``) and a loop rate above the emulator's quantum rate are refused here.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time

from quadinv_mav.errors import FlightError, LockstepDetected
from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.mavlink.intervals import StreamRate, set_message_intervals
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.offboard.clock import LockstepClock, WallClock
from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.telemetry import TelemetryTracker

log = logging.getLogger(__name__)


def stream_rates_hz(p: OffboardParams) -> dict[str, float]:
    """The telemetry the flight asks for at the loop rate: position and attitude, and the
    specific force when the hover thrust is learnt (each tick then has a sample: a 50 Hz
    stream's phase against the flight would depend on when it was asked for)."""
    streams = {"LOCAL_POSITION_NED": p.rate_hz, "ATTITUDE_QUATERNION": p.rate_hz}
    if p.hover_thrust_estimation:
        streams["HIGHRES_IMU"] = p.rate_hz
    return streams


async def prestream(link: MavLink, target: Target, tracker: TelemetryTracker,
                    clock: WallClock | LockstepClock, p: OffboardParams,
                    end_early: asyncio.Event) -> list[StreamRate]:
    """The pre-stream (module docstring); ``end_early`` (a land request) cuts its sleep."""
    t0 = clock.now()
    rates = await set_message_intervals(link, target, stream_rates_hz(p),
                                        measure_s=max(0.5, p.prestream_s * 0.5))
    for r in rates:
        log.info("stream %s: requested %.0f Hz (%s), achieved %.1f Hz", r.name,
                 r.requested_hz, r.result, r.achieved_hz)
    await wait_state(tracker, 5.0)
    wall0, boot0 = time.monotonic(), tracker.time_boot_s
    acks0 = clock.acks if isinstance(clock, LockstepClock) else None
    await sleep_until(clock, t0 + p.prestream_s, end_early)
    # PX4 counts the stream in its own time (SITL runs at 0.98-0.99x): wait for that too
    try:
        async with asyncio.timeout(5.0):
            while tracker.time_boot_s - boot0 < p.prestream_s:
                await tracker.wait_update()
    except TimeoutError:
        pass
    # judged over the whole window (at least prestream_s of the autopilot's time): the
    # flight-clock sleep alone can be empty when interval measuring took that long
    check_clock_kind(clock, p, time.monotonic() - wall0, tracker.time_boot_s - boot0)
    if acks0 is not None:
        assert isinstance(clock, LockstepClock)
        check_lockstep_rate(clock, p, acks0)
    return rates


def check_clock_kind(clock: WallClock | LockstepClock, p: OffboardParams, wall_s: float,
                     autopilot_s: float) -> None:
    """The autopilot's clock against ours over the pre-stream: a lockstep emulator flown on
    the wall clock (or a real-time autopilot flown with --lockstep) is refused here."""
    if wall_s <= 0.2 or autopilot_s <= 0.0:
        return
    ratio = autopilot_s / wall_s
    if not clock.lockstep and not 0.85 <= ratio <= 1.15:
        raise LockstepDetected(
            f"the autopilot's clock ran {ratio:.2f}x wall time while we streamed: it is "
            "sim_bridge in --lockstep (time advances with our setpoints); fly with "
            "--lockstep, or run the emulator with --speed 1", ratio)
    if isinstance(clock, LockstepClock) and clock.acks < 0.5 * p.prestream_s * 50:
        raise FlightError(
            f"only {clock.acks} lockstep tick acknowledgements in "
            f"{p.prestream_s:g} s: the autopilot is not sim_bridge --lockstep; "
            "fly without --lockstep")


def check_lockstep_rate(clock: LockstepClock, p: OffboardParams, acks0: int) -> None:
    """Lockstep: one setpoint grants one quantum, so the loop cannot run faster than the
    emulator's quantum rate (measured from the ticks of the pre-stream); a faster --rate
    would fly at the quantum rate with every period counted as a missed deadline."""
    quantum_hz = quantum_rate_hz(clock, clock.acks - acks0)
    if quantum_hz is None:
        return
    if p.rate_hz > quantum_hz * 1.01:
        raise FlightError(
            f"--rate {p.rate_hz:g} Hz is faster than the emulator's lockstep rate "
            f"({quantum_hz:.0f} Hz, one quantum per setpoint): fly at <= {quantum_hz:.0f} "
            f"Hz, or start the emulator with --lockstep-rate {p.rate_hz:g}")


def quantum_rate_hz(clock: LockstepClock, n: int) -> float | None:
    """The emulator's quantum rate from the last ``n`` tick-to-tick steps (None: too few).
    A step longer than 1.5 of the median is left out: while disarmed the emulator grants
    itself time (no acknowledgement) when our setpoints stall 20 ms, and counting those
    steps made a loaded host measure 247-249 Hz for a 250 Hz emulator and refuse the flight."""
    steps = list(clock.steps_s)[-n:] if n > 0 else []
    if len(steps) < 2:
        return None
    cut = 1.5 * sorted(steps)[len(steps) // 2]
    own = [s for s in steps if 0.0 < s <= cut]
    total = sum(own)
    return len(own) / total if total > 0.0 else None


async def wait_state(tracker: TelemetryTracker, timeout_s: float) -> None:
    """Until position and attitude both arrived; FlightError naming what did arrive."""
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(tracker.state_ready.wait(), timeout_s)
    if not tracker.state_ready.is_set():
        got = ", ".join(sorted(tracker.counts)) or "nothing"
        raise FlightError(f"no position/attitude telemetry within {timeout_s:g} s (got {got}); "
                          "the controller needs LOCAL_POSITION_NED or ODOMETRY and "
                          "ATTITUDE_QUATERNION")


async def sleep_until(clock: WallClock | LockstepClock, t: float, end_early: asyncio.Event
                      ) -> None:
    """Sleep on the flight clock until ``t``; ``end_early`` set ends it early."""
    dt = t - clock.now()
    if dt <= 0 or end_early.is_set():
        return
    sleeper = asyncio.ensure_future(clock.sleep(dt, wall_timeout_s=max(30.0, 3 * dt)))
    lander = asyncio.ensure_future(end_early.wait())
    try:
        await asyncio.wait({sleeper, lander}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        sleeper.cancel()
        lander.cancel()
