"""The in-process flight's MAVLink requests, waited for on simulated time.

:class:`SimTimeRequests` is what ``mavlink/commands.py`` (``command_long``), ``mavlink/params.py``
(``read_param``, ``set_param``) and ``offboard/px4.py`` (``set_mode``) do over a ``MavLink``,
for a flight that drives the emulator in its own loop (``cli/inprocess_flight.py``): the
request is framed and handed to the emulator between two quanta, the answer is waited for by
advancing simulated time (:meth:`SimTimeRequests._advance`, the flight's: one quantum of the
stream, or of the emulator's idle clock before it), and re-sent after ``resend_s`` of
simulated time. While the stream is held (``_held``: a command that takes effect at this very
instant, as ``SetpointStream.hold``), simulated time stands still: the re-sends, which go out
on wall time over UDP, all go out at this instant, and an answer that needs time (telemetry
latency) does not come, as over UDP.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from quadinv_mav.errors import FlightError, LinkError
from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.mavlink.params import decode_param_value, encode_param_value
from quadinv_mav.offboard import px4
from quadinv_mav.offboard.clock import LockstepClock
from quadinv_mav.offboard.telemetry import TelemetryTracker

_COMMAND_LONG, _PARAM_REQUEST_READ, _PARAM_SET = 76, 20, 23
_SET_MODE = 176
_IN_PROGRESS, ACCEPTED = 5, 0
_CUSTOM_MODE = 1
COMMAND_RESEND_S, COMMAND_TRIES = 0.5, 4
"""command_long's re-send and tries (simulated time here)."""
PARAM_RESEND_S, PARAM_TRIES = 0.5, 3


class SimTimeRequests:
    """Requests to the target over ``link`` (an InProcessLink); a subclass advances time."""

    def __init__(self, link: Any, tracker: TelemetryTracker, clock: LockstepClock) -> None:
        self.link = link
        self.tracker = tracker
        self.clock = clock
        self.target: Target | None = None
        self._streaming = False
        """The setpoint stream runs (time advances by its quanta, not the idle clock's)."""
        self._held = 0
        """> 0 while the stream is held (Flight: stream.hold): requests get no time."""
        self._loop_first = False
        """A sleep just ended at a tick: the control loop's iteration goes before a request."""
        self._waiting: list[tuple[Callable[[Any], bool], list[Any]]] = []
        """(predicate, box): the first received message matching goes into its box."""

    def _advance(self) -> None:
        """One quantum of simulated time, its messages delivered (the flight's)."""
        raise NotImplementedError

    def _deliver(self) -> None:
        """Hand what the emulator sent to the listeners, ``_waiting`` included (the flight's)."""
        raise NotImplementedError

    def _sim_s(self) -> float:
        return float(self.link.autopilot.time_us) * 1e-6

    def _request(self, msgid: int, values: list[Any], match: Callable[[Any], bool],
                 resend_s: float, tries: int,
                 on_sent: Callable[[], None] | None = None) -> Any | None:
        """Send, then advance simulated time until a reply matches; re-sent every
        ``resend_s`` of simulated time, ``tries`` times; None without a reply. ``on_sent``:
        called once the first send is out (a held stream released there flows while the
        reply comes, as px4.set_mode's ``on_sent`` over UDP)."""
        if self._loop_first and not self._held:
            self._advance()
        for attempt in range(tries):
            box: list[Any] = []
            entry = (match, box)
            self._waiting.append(entry)
            try:
                vals = list(values)
                if msgid == _COMMAND_LONG:
                    vals[3] = attempt  # confirmation
                self.link.send(msgid, vals)
                self._deliver()
                if on_sent is not None:
                    on_sent()
                    on_sent = None
                t_end = self._sim_s() + resend_s
                while True:
                    if box:
                        reply = box.pop()
                        if msgid == _COMMAND_LONG and reply.result == _IN_PROGRESS:
                            t_end = self._sim_s() + resend_s
                            continue
                        return reply
                    if self._held or self._sim_s() >= t_end:
                        # held stream: simulated time stands still, so the wall-time
                        # re-sends over UDP all go out at this instant
                        break
                    self._advance()
            finally:
                self._waiting.remove(entry)
        return None

    def _command(self, command: int, *params: float,
                 on_sent: Callable[[], None] | None = None) -> Any:
        """mavlink/commands.py command_long: the COMMAND_ACK, or LinkError."""
        assert self.target is not None
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        tgt = self.target

        def is_ack(m: Any) -> bool:
            return m.get_type() == "COMMAND_ACK" and m.command == command

        ack = self._request(_COMMAND_LONG, [tgt.sysid, tgt.compid, command, 0, *p], is_ack,
                            COMMAND_RESEND_S, COMMAND_TRIES, on_sent)
        if ack is None:
            raise LinkError(f"command {command}: no COMMAND_ACK after {COMMAND_TRIES} tries")
        return ack

    def _param_value(self, name: str) -> Any | None:
        assert self.target is not None

        def match(m: Any) -> bool:
            return m.get_type() == "PARAM_VALUE" and m.param_id == name

        return self._request(_PARAM_REQUEST_READ,
                             [self.target.sysid, self.target.compid, name, -1], match,
                             PARAM_RESEND_S, PARAM_TRIES)

    def read_param(self, name: str) -> float | int | None:
        reply = self._param_value(name)
        return None if reply is None else decode_param_value(reply)

    def set_param(self, name: str, value: float) -> float | int | None:
        """mavlink/params.py set_param: read the type, PARAM_SET, the echoed value."""
        assert self.target is not None
        current = self._param_value(name)
        if current is None:
            return None
        ptype = int(current.param_type)

        def match(m: Any) -> bool:
            return m.get_type() == "PARAM_VALUE" and m.param_id == name

        reply = self._request(_PARAM_SET, [self.target.sysid, self.target.compid, name,
                                           encode_param_value(value, ptype), ptype], match,
                              PARAM_RESEND_S, PARAM_TRIES)
        return None if reply is None else decode_param_value(reply)

    def _set_mode(self, mode: str, on_sent: Callable[[], None] | None = None) -> Any:
        main, sub = px4.MODES[mode]
        ack = self._command(_SET_MODE, _CUSTOM_MODE, main, sub, on_sent=on_sent)
        if ack.result != ACCEPTED:
            raise FlightError(f"switch to {mode} refused: result {ack.result}"
                              f"{px4.autopilot_said(self.tracker)}")
        return ack

    def _until(self, done: Callable[[], bool], timeout_s: float | None = None) -> bool:
        """Advance until ``done()`` (False at ``timeout_s`` of simulated time)."""
        t_end = None if timeout_s is None else self._sim_s() + timeout_s
        while not done():
            if t_end is not None and self._sim_s() >= t_end:
                return False
            self._advance()
        return True

    def _sleep(self, seconds: float) -> None:
        """LockstepClock.sleep: until the first tick ``seconds`` on."""
        t = self.clock.now() + seconds
        self._until(lambda: self.clock.now() >= t)
        # the tick that ends the sleep wakes the control loop first: what the sleeper sends
        # reaches the emulator after that iteration's setpoint
        self._loop_first = self._streaming
