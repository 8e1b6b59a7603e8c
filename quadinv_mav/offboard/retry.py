"""Commands to the autopilot under loss: re-sent with backoff on the flight clock until a
deadline, decided by the COMMAND_ACK or by the autopilot's HEARTBEAT.

Arming and mode changes (``offboard/px4.py``) go through :func:`command_until`:

* the COMMAND_LONG is sent, then re-sent after ``command_resend_s``, each wait ``1.5`` times
  the one before (at most ``command_resend_max_s``), until ``command_deadline_s`` of the
  flight clock has passed since the first send: a lossy link gets as many tries as fit, not a
  fixed count;
* the first answer decides: a COMMAND_ACK (ACCEPTED: done; IN_PROGRESS: wait on; any other
  result, TEMPORARILY_REJECTED included, which is how PX4 refuses an arming or a mode: refused
  at once, a refusal is an answer and re-sending would only delay its error), or a HEARTBEAT
  of the target that shows the wanted state (armed, the custom mode): the command took effect
  although every ACK was lost;
* the waits are on the flight clock. In lockstep, simulated time moves only while our
  setpoints grant it, so the control loop keeps streaming while a command waits for its
  answer (a delayed ACK, ``SIM_FI_LAT_MS``, comes in simulated time); ``on_sent`` runs right
  after the first send, which is where a stream held for the command is released: the
  command leaves before the next setpoint, so it takes effect at the quantum it was decided
  at, and its answer comes while time moves on. A flight clock that stands still for
  ``lockstep_silence_s`` of wall time (the emulator is gone) ends the wait with an error.

PX4's commander answers a repeated ARM or mode request with ACCEPTED (already armed, already
in the mode), so a re-send after a lost ACK is harmless (``Commander::handle_command``,
src/modules/commander/Commander.cpp).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from quadinv_mav.errors import LinkError
from quadinv_mav.mavlink.commands import command_name
from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.offboard.clock import LockstepClock, WallClock
from quadinv_mav.offboard.params import OffboardParams

log = logging.getLogger(__name__)

BACKOFF = 1.5
"""Each wait for an answer is this many times the one before (up to the largest)."""

HeartbeatDone = Callable[[Any], bool]
"""Whether a HEARTBEAT of the target shows that the command took effect."""


@dataclass(frozen=True)
class RetryPolicy:
    """When to re-send a command and when to give up (flight-clock seconds)."""

    deadline_s: float
    first_resend_s: float
    max_resend_s: float
    silence_s: float = 5.0
    """Wall time the flight clock may stand still before the wait ends (lockstep)."""

    @classmethod
    def from_params(cls, p: OffboardParams) -> RetryPolicy:
        return cls(p.command_deadline_s, p.command_resend_s,
                   max(p.command_resend_s, p.command_resend_max_s), p.lockstep_silence_s)

    def resend_waits(self) -> list[float]:
        """The waits after each send (their sum is the deadline)."""
        out: list[float] = []
        total, w = 0.0, self.first_resend_s
        while total < self.deadline_s - 1e-9:
            w_now = min(w, self.max_resend_s, self.deadline_s - total)
            out.append(w_now)
            total += w_now
            w *= BACKOFF
        return out


@dataclass(frozen=True)
class CommandOutcome:
    """How a command ended: ``ack`` (None when the heartbeat decided), sends, flight time."""

    ack: Any | None
    sends: int
    elapsed_s: float

    @property
    def by_heartbeat(self) -> bool:
        return self.ack is None


def armed_is(want: bool) -> HeartbeatDone:
    def done(hb: Any) -> bool:
        return bool(hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED) == want
    return done


def custom_mode_is(main: int, sub: int) -> HeartbeatDone:
    """PX4's custom_mode: main mode in bits 16-23, sub mode (of AUTO) in bits 24-31."""
    def done(hb: Any) -> bool:
        m = (hb.custom_mode >> 16) & 0xFF
        s = (hb.custom_mode >> 24) & 0xFF
        return bool(hb.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and m == main \
            and (s == sub or main != 4)
    return done


async def command_until(link: MavLink, target: Target, clock: WallClock | LockstepClock,
                        policy: RetryPolicy, command: int, *params: float,
                        heartbeat_done: HeartbeatDone | None = None,
                        on_sent: Callable[[], None] | None = None) -> CommandOutcome:
    """Send ``command`` until it is answered or the deadline passes (module docstring).

    Returns the outcome (an ACK of any final result, or None with ``heartbeat_done``);
    raises :class:`LinkError` naming the sends and the deadline when nothing decided it.
    """
    p = [float(x) for x in params] + [0.0] * (7 - len(params))

    def answer(m: Any) -> bool:
        if m.get_srcSystem() != target.sysid:
            return False
        kind = m.get_type()
        if kind == "COMMAND_ACK":
            return bool(m.command == command)
        return (kind == "HEARTBEAT" and heartbeat_done is not None
                and m.get_srcComponent() == target.compid and heartbeat_done(m))

    t0 = clock.now()
    sends = 0
    fut = link.expect(answer)
    try:
        for wait_s in policy.resend_waits():
            link.send(link.mav.command_long_encode(target.sysid, target.compid, command,
                                                   min(sends, 255), *p[:7]))
            sends += 1
            if sends == 1 and on_sent is not None:
                on_sent()
            until = clock.now() + wait_s
            while True:
                if not await _until(clock, until, fut, policy.silence_s):
                    break  # re-send
                msg = fut.result()
                fut = link.expect(answer)
                if msg.get_type() == "HEARTBEAT":
                    log.info("%s: decided by the autopilot's heartbeat after %d send(s) "
                             "(the ACKs were lost)", command_name(command), sends)
                    return CommandOutcome(None, sends, clock.now() - t0)
                if msg.result != mavlink2.MAV_RESULT_IN_PROGRESS:
                    return CommandOutcome(msg, sends, clock.now() - t0)
                until = max(until, clock.now() + wait_s)  # being done: wait, not re-send
    finally:
        fut.cancel()
    raise LinkError(
        f"{command_name(command)}: no COMMAND_ACK from {target.sysid}/{target.compid}"
        + (" and no heartbeat showing it done" if heartbeat_done is not None else "")
        + f" within the {policy.deadline_s:g} s deadline ({sends} sends); the link loses "
        "too much, or raise --command-deadline")


async def _until(clock: WallClock | LockstepClock, t_s: float, fut: asyncio.Future[Any],
                 silence_s: float) -> bool:
    """True when ``fut`` is done, False when the flight clock reached ``t_s``; LinkError when
    the flight clock stood still for ``silence_s`` of wall time (lockstep: no quanta)."""
    last_t, last_wall = clock.now(), time.monotonic()
    while not fut.done():
        dt = t_s - clock.now()
        if dt <= 0.0:
            return False
        sleeper = asyncio.ensure_future(clock.sleep(dt, wall_timeout_s=min(dt, 0.5)
                                                    if clock.lockstep else dt))
        try:
            await asyncio.wait({sleeper, fut}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            sleeper.cancel()
        now = clock.now()
        if now != last_t:
            last_t, last_wall = now, time.monotonic()
        elif time.monotonic() - last_wall > silence_s and not fut.done():
            raise LinkError(f"the flight clock stood still {silence_s:g} s of wall time while "
                            "waiting for the autopilot's answer: the emulator stopped (or is "
                            "no longer in --lockstep)")
    return True
