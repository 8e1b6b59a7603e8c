"""The flight's sequence as a state machine: typed states, typed events, one transition table.

``TABLE[(state, event type)] = Transition(next state, actions)`` is the whole behaviour of the
sequence: what happens when telemetry stops during the landing is the row
``(LANDING, TelemetryLost)``. A pair that is in :data:`IGNORED` is decided as "nothing
happens"; every (state, event type) pair is in exactly one of the two (checked at import and
by ``tests/offboard/test_sequence.py``, so a new state or event cannot be added without deciding
every pair). The machine is pure (no clock, no I/O): :meth:`SequenceMachine.handle` takes an
event and the flight clock's time, changes the state and returns the actions, which the
caller (``offboard/flight.py``, ``offboard/mavsdk_backend.py``) carries out. Every transition
is logged once, as a :class:`Transition` record to the listeners (the flight's event list and
progress lines, ``offboard/reporting.py``).

The rules are PX4's commander / navigator ones seen from offboard: a telemetry loss asks PX4
for Hold (it flies on its own estimate) and, if it lasts, lands; a mode PX4 chose (a failsafe,
a GCS switch), a disarm, a safety limit, an operator's land or the end of the mission land
(AUTO.LAND, with our own descent until PX4 takes it). Our own landings (the mission's land
segment, the descent while AUTO.LAND is asked for) end as PX4's do (its land detector,
``offboard/ground.py``): ground contact idles the thrust and stops the controller (its
integrators and observer keep what they had), touchdown waits for the disarm; no landing aims
at a ground height.
"""

from __future__ import annotations

import enum
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, dataclass_transform

log = logging.getLogger(__name__)


class State(enum.Enum):
    CONNECT = "connect"
    """Discovering the autopilot, reading its version and parameters; no stream yet."""
    PRESTREAM = "prestream"
    """Streaming idle setpoints (PX4 needs > 1 s of them before offboard), measuring rates."""
    ARMING = "arming"
    """Offboard mode and ARM asked for; the mission starts at the first tick after the ARM ACK."""
    MISSION = "mission"
    """The controller flies the mission (or a remote command's trajectory) in offboard."""
    HOLD = "hold"
    """Telemetry stale: PX4 Hold asked for, hover setpoints (PX4 holds on its own estimate)."""
    PX4_HOLD = "px4 hold"
    """Telemetry back after a hold: the controller flies again, PX4 stays in Hold until the
    mission's time is over and we land."""
    LANDING = "landing"
    """Our descent at the land speed while AUTO.LAND is asked for (or refused), until PX4
    takes it or touchdown."""
    PX4_LANDING = "px4 landing"
    """PX4 flies AUTO.LAND; keep-alive setpoints until landed and disarmed."""
    GROUND_CONTACT = "ground contact"
    """Our descent met the ground (no vertical motion at a thrust well below hover): idle
    setpoints, the controller stopped with its integrators and observer as they were, until
    touchdown is confirmed or vertical motion ends the contact."""
    LANDED = "landed"
    """Touchdown confirmed (or PX4's landed state): idle setpoints until PX4 disarms
    (COM_DISARM_LAND) or we do."""
    DONE = "done"
    """Landed and disarmed (or given up): idle setpoints until the stream stops."""
    ABORTED = "aborted"
    """Ended before takeoff (a land request before arming, no answer to ARM)."""

    @property
    def phase(self) -> str:
        """The public phase (``Flight.phase``, MQTT ``state.phase``, progress lines): connect,
        prestream, arming, mission, hold, landing, done."""
        return _PHASE.get(self, self.value)

    # per-member flags, set below from FLYING / CONTROLLED / EXPECTED_MODE (a member's own
    # attribute: the tick reads them without hashing the member or looking up the class)
    flying: bool
    controlled: bool
    in_mission: bool
    expected_mode: str


_PHASE = {State.PX4_HOLD: "hold", State.PX4_LANDING: "landing", State.ABORTED: "done",
          State.GROUND_CONTACT: "landing", State.LANDED: "landing"}
FLYING = frozenset({State.MISSION, State.HOLD, State.PX4_HOLD, State.LANDING,
                    State.PX4_LANDING})
"""States in which the vehicle may be in the air (keep-alive setpoints hover, not idle; on
ground contact and landed they idle)."""
CONTROLLED = frozenset({State.MISSION, State.PX4_HOLD, State.LANDING})
"""States in which the control pipeline runs (the controller's setpoints are sent)."""
EXPECTED_MODE = {State.MISSION: "OFFBOARD", State.HOLD: "HOLD", State.PX4_HOLD: "HOLD"}
"""The PX4 mode we asked for in each state; another one ends the mission (ModeChanged)."""
IN_MISSION = frozenset({State.MISSION, State.PX4_HOLD})
"""States whose ticks on the mission's trajectory count in the tracking figures and in which
the mission monitor runs."""
for _m in State:
    _m.flying = _m in FLYING
    _m.controlled = _m in CONTROLLED
    _m.in_mission = _m in IN_MISSION
    _m.expected_mode = EXPECTED_MODE.get(_m, "")
del _m


# --- events ------------------------------------------------------------------------------------
@dataclass_transform(frozen_default=True)
class Event:
    """A typed event (every subclass is a frozen dataclass). ``text`` is how it is logged (the
    flight's event list, ``fly --json``): the ``text=`` template of its class declaration with
    the event's fields filled in."""

    TEXT: ClassVar[str] = ""

    def __init_subclass__(cls, text: str = "", **kw: Any) -> None:
        super().__init_subclass__(**kw)
        if text:
            cls.TEXT = text
        dataclass(frozen=True)(cls)

    @property
    def text(self) -> str:
        return self.TEXT.format(**vars(self)) if self.TEXT else type(self).__name__


# the sequence's own steps
class StreamStarted(Event, text="phase prestream"):
    """The setpoint stream runs; the pre-stream begins."""


class PrestreamDone(Event, text="phase arming"):
    """PX4 saw > 1 s of setpoints; offboard and arming are asked for."""


class ArmAccepted(Event, text="armed"):
    """The autopilot acknowledged ARM (at this flight-clock instant, in lockstep the simulated
    instant of arming): the mission starts at the first tick after it."""


class ArmFailed(Event, text="arming failed: {reason}"):
    reason: str


class MissionStartDue(Event, text="phase mission"):
    """A control tick at or after the arming instant plus the settle time."""


# the safety supervisor and the control step
class TelemetryLost(Event, text="hold: {reason}"):
    reason: str  # the telemetry is older than the timeout


class TelemetryBack(Event, text="telemetry back: PX4 holds until the landing"):
    pass


class LiftedOff(Event, text="lift-off: controller integrators reset"):
    """The vehicle rose above the mission's start (the ground held it until now)."""


class DisturbanceOn(Event, text="emulator disturbance case {case} on"):
    case: int


class LandTrigger(Event, text="land: {reason}"):
    """A reason to end the mission and land; ``planned`` ones are not a failsafe."""

    reason: str
    planned: bool = False


class OperatorLand(LandTrigger):
    """Ctrl-C, a remote land or abort (MQTT), ``Flight.request_land``."""


class SafetyLimit(LandTrigger):
    """Geofence, altitude, tilt, or telemetry stale beyond the hold time."""


class ModeChanged(LandTrigger):
    """The autopilot left the mode we asked for (a PX4 failsafe, a GCS switch)."""


class AutopilotDisarmed(LandTrigger):
    reason: str = "the autopilot disarmed the vehicle"


class ControllerFault(LandTrigger):
    """The controller refused its input or gave a non-finite output; the mission's trajectory
    could not be built; the emulator's disturbance could not be set."""


class MissionComplete(LandTrigger):
    reason: str = "mission complete"
    planned: bool = True


class CommandLandComplete(LandTrigger):
    """A remote command's trajectory that ends with a landing reached its end."""

    reason: str = "commanded mission complete (it ends with a landing)"
    planned: bool = True


# the landing
class Px4LandAccepted(Event, text="AUTO.LAND accepted"):
    pass


class GroundContact(Event, text="ground contact: thrust idle, controller frozen"):
    """During our descent: no vertical motion at a thrust well below hover
    (``ground.TouchdownDetector``)."""


class GroundContactLost(Event, text="ground contact lost (vertical motion): descending again"):
    pass


class Touchdown(Event, text="touchdown: {reason}"):
    reason: str


class LandingFinished(Event, text="phase done"):
    """Disarmed (or the landing given up) and the final state streamed back."""


EVENT_TYPES: tuple[type[Event], ...] = (
    StreamStarted, PrestreamDone, ArmAccepted, ArmFailed, MissionStartDue, TelemetryLost,
    TelemetryBack, LiftedOff, DisturbanceOn, OperatorLand, SafetyLimit, ModeChanged,
    AutopilotDisarmed, ControllerFault, MissionComplete, CommandLandComplete, Px4LandAccepted,
    GroundContact, GroundContactLost, Touchdown, LandingFinished)
"""Every concrete event type (the columns of the table)."""


# --- actions -----------------------------------------------------------------------------------
class Action(enum.Enum):
    SCHEDULE_MISSION = "schedule the mission's start after the arming instant"
    START_MISSION = "build the mission's trajectory from the state now, fly it"
    RECORD_FAILSAFE = "the event's reason becomes the flight's failsafe (first one wins)"
    MARK_COMPLETED = ("the mission is completed (when its own trajectory was flown, not a "
                      "remote command's)")
    REQUEST_PX4_HOLD = "ask PX4 for Hold (AUTO.LOITER)"
    HOLD_STREAM = "lockstep: no setpoint (simulated time stands) until AUTO.LAND is sent"
    START_LANDING = "descend at the land speed and ask PX4 for AUTO.LAND"
    DESCEND = "fly our descent at the land speed from here (until touchdown)"
    WAIT_DISARM = "on the ground: wait for PX4's disarm, disarm ourselves if it does not"
    RESET_CONTROLLER = "reset the controller's integrators and observer"
    ABORT = "end the sequence before takeoff (no landing: the vehicle never flew)"


A = Action


@dataclass(frozen=True)
class Transition:
    next_state: State
    actions: tuple[Action, ...] = ()


@dataclass(frozen=True)
class Record:
    """One transition as it happened (flight clock s), for the listeners."""

    t_s: float
    source: State
    event: Event
    target: State
    actions: tuple[Action, ...]


S = State
_AIRBORNE_MISSION = (S.MISSION, S.HOLD, S.PX4_HOLD)
_LAND_TRIGGERS: tuple[type[LandTrigger], ...] = (
    OperatorLand, SafetyLimit, ModeChanged, AutopilotDisarmed, ControllerFault,
    MissionComplete, CommandLandComplete)
_LAND = (A.HOLD_STREAM, A.START_LANDING)
_DOWN = (A.WAIT_DISARM,)

TABLE: dict[tuple[State, type[Event]], Transition] = {
    (S.CONNECT, StreamStarted): Transition(S.PRESTREAM),
    (S.CONNECT, OperatorLand): Transition(S.ABORTED, (A.RECORD_FAILSAFE, A.ABORT)),
    (S.PRESTREAM, PrestreamDone): Transition(S.ARMING),
    (S.PRESTREAM, OperatorLand): Transition(S.ABORTED, (A.RECORD_FAILSAFE, A.ABORT)),
    (S.ARMING, ArmAccepted): Transition(S.ARMING, (A.SCHEDULE_MISSION,)),
    (S.ARMING, ArmFailed): Transition(S.ABORTED, (A.RECORD_FAILSAFE, A.ABORT)),
    (S.ARMING, MissionStartDue): Transition(S.MISSION, (A.START_MISSION,)),
    (S.ARMING, OperatorLand): Transition(S.LANDING, (A.RECORD_FAILSAFE, A.START_LANDING)),
    (S.ARMING, ControllerFault): Transition(S.LANDING, (A.RECORD_FAILSAFE, A.START_LANDING)),
    # the mission, in offboard
    (S.MISSION, TelemetryLost): Transition(S.HOLD, (A.RECORD_FAILSAFE, A.REQUEST_PX4_HOLD)),
    (S.MISSION, LiftedOff): Transition(S.MISSION, (A.RESET_CONTROLLER,)),
    (S.MISSION, DisturbanceOn): Transition(S.MISSION),
    (S.MISSION, MissionComplete): Transition(S.LANDING, (A.MARK_COMPLETED, *_LAND)),
    (S.MISSION, CommandLandComplete): Transition(S.LANDING, _LAND),
    # PX4 holds on its own estimate; telemetry back: the controller flies, PX4 still holds
    (S.HOLD, TelemetryBack): Transition(S.PX4_HOLD),
    (S.HOLD, DisturbanceOn): Transition(S.HOLD),
    (S.PX4_HOLD, TelemetryLost): Transition(S.HOLD, (A.RECORD_FAILSAFE, A.REQUEST_PX4_HOLD)),
    (S.PX4_HOLD, LiftedOff): Transition(S.PX4_HOLD, (A.RESET_CONTROLLER,)),
    (S.PX4_HOLD, DisturbanceOn): Transition(S.PX4_HOLD),
    (S.PX4_HOLD, MissionComplete): Transition(S.LANDING, (A.MARK_COMPLETED, *_LAND)),
    (S.PX4_HOLD, CommandLandComplete): Transition(S.LANDING, _LAND),
    # our descent while AUTO.LAND is asked for (or was refused)
    (S.LANDING, TelemetryLost): Transition(S.LANDING, (A.RECORD_FAILSAFE, A.REQUEST_PX4_HOLD)),
    (S.LANDING, LiftedOff): Transition(S.LANDING, (A.RESET_CONTROLLER,)),
    (S.LANDING, DisturbanceOn): Transition(S.LANDING),
    (S.LANDING, Px4LandAccepted): Transition(S.PX4_LANDING),
    (S.LANDING, LandingFinished): Transition(S.DONE),
    (S.PX4_LANDING, DisturbanceOn): Transition(S.PX4_LANDING),
    (S.PX4_LANDING, LandingFinished): Transition(S.DONE),
    # touchdown as PX4 detects it (offboard/ground.py): the mission's land segment or our
    # descent meets the ground; the contact idles, the touchdown ends the landing
    (S.MISSION, GroundContact): Transition(S.GROUND_CONTACT, (A.MARK_COMPLETED,)),
    (S.MISSION, Touchdown): Transition(S.LANDED, (A.MARK_COMPLETED, *_DOWN)),
    (S.LANDING, GroundContact): Transition(S.GROUND_CONTACT),
    (S.LANDING, Touchdown): Transition(S.LANDED, _DOWN),
    (S.GROUND_CONTACT, Touchdown): Transition(S.LANDED, _DOWN),
    (S.GROUND_CONTACT, GroundContactLost): Transition(S.LANDING, (A.DESCEND, A.START_LANDING)),
    (S.GROUND_CONTACT, DisturbanceOn): Transition(S.GROUND_CONTACT),
    (S.GROUND_CONTACT, Px4LandAccepted): Transition(S.PX4_LANDING),
    (S.GROUND_CONTACT, LandingFinished): Transition(S.DONE),
    (S.LANDED, DisturbanceOn): Transition(S.LANDED),
    (S.LANDED, LandingFinished): Transition(S.DONE),
}
for _s in _AIRBORNE_MISSION:
    for _e in (OperatorLand, SafetyLimit, ModeChanged, AutopilotDisarmed, ControllerFault):
        TABLE[(_s, _e)] = Transition(S.LANDING, (A.RECORD_FAILSAFE, *_LAND))

_STEPS = frozenset({StreamStarted, PrestreamDone, ArmAccepted, ArmFailed, MissionStartDue})
_TELEMETRY = frozenset({TelemetryLost, TelemetryBack})
_MISSION_TRIGGERS = frozenset({SafetyLimit, ModeChanged, AutopilotDisarmed, MissionComplete,
                               CommandLandComplete})
_LANDING_STEPS = frozenset({Px4LandAccepted, LandingFinished})
_GROUND = frozenset({GroundContact, GroundContactLost, Touchdown})
_ALL: frozenset[type[Event]] = frozenset(EVENT_TYPES)
IGNORED_BY_STATE: dict[State, frozenset[type[Event]]] = {
    # before the stream: only the stream's start and an operator's land (abort) count
    S.CONNECT: _ALL - {StreamStarted, OperatorLand},
    S.PRESTREAM: _ALL - {PrestreamDone, OperatorLand},
    # arming: the supervisors and the mission monitor run from the mission's first tick on;
    # a mission that cannot be built is a ControllerFault
    S.ARMING: (_STEPS - {ArmAccepted, ArmFailed, MissionStartDue}) | _TELEMETRY
    | _MISSION_TRIGGERS | _LANDING_STEPS | _GROUND | {LiftedOff, DisturbanceOn},
    # in the mission: the sequence's earlier steps are stale (a late ARM ACK), telemetry back
    # without a hold is nothing, the landing's steps come after a land trigger; contact is
    # lost only in ground contact
    S.MISSION: _STEPS | {TelemetryBack, GroundContactLost} | _LANDING_STEPS,
    # on hold the controller does not run: no lift-off, no completion (the monitor waits)
    S.HOLD: _STEPS | {TelemetryLost, LiftedOff, MissionComplete, CommandLandComplete}
    | _LANDING_STEPS | _GROUND,
    # PX4 holds in the air (it ignores our setpoints): no touchdown to detect
    S.PX4_HOLD: _STEPS | {TelemetryBack} | _LANDING_STEPS | _GROUND,
    # landing: already ending, the first reason wins
    S.LANDING: _STEPS | {TelemetryBack, GroundContactLost, *_LAND_TRIGGERS},
    # PX4 lands on its own estimate: telemetry and our controller no longer matter
    S.PX4_LANDING: _ALL - {DisturbanceOn, LandingFinished},
    # on the ground, idle: the touchdown (or vertical motion) decides; nothing else can help
    S.GROUND_CONTACT: _ALL - {Touchdown, GroundContactLost, DisturbanceOn, Px4LandAccepted,
                              LandingFinished},
    S.LANDED: _ALL - {DisturbanceOn, LandingFinished},
    S.DONE: _ALL,
    S.ABORTED: _ALL,
}
"""The pairs decided as "nothing happens", by state, with the reason of each group."""
IGNORED: frozenset[tuple[State, type[Event]]] = frozenset(
    (s, e) for s, evs in IGNORED_BY_STATE.items() for e in evs)


def undecided(table: dict[tuple[State, type[Event]], Transition],
              ignored: frozenset[tuple[State, type[Event]]]) -> set[tuple[State, type[Event]]]:
    """Pairs neither in the table nor ignored (must be empty)."""
    return {(s, e) for s in State for e in EVENT_TYPES} - set(table) - set(ignored)


assert not undecided(TABLE, IGNORED), "undecided (state, event) pairs"
assert not set(TABLE) & IGNORED, "(state, event) pairs both in the table and ignored"
del _s, _e


Listener = Callable[[Record], None]


class SequenceMachine:
    """The current state and the table; ``handle`` applies one event."""

    def __init__(self, table: dict[tuple[State, type[Event]], Transition] | None = None,
                 state: State = State.CONNECT) -> None:
        self.table = TABLE if table is None else table
        self.state = state
        self.listeners: list[Listener] = []
        self.history: list[Record] = []

    @property
    def phase(self) -> str:
        return self.state.phase

    def handle(self, event: Event, t_s: float) -> tuple[Action, ...]:
        """Apply ``event`` at flight time ``t_s``: the actions to carry out, in order (empty
        for an ignored pair; ignored pairs are not logged)."""
        tr = self.table.get((self.state, type(event)))
        if tr is None:
            log.debug("%s ignored in %s", event.text, self.state.value)
            return ()
        rec = Record(t_s, self.state, event, tr.next_state, tr.actions)
        self.state = tr.next_state
        self.history.append(rec)
        failsafe = A.RECORD_FAILSAFE in tr.actions and not getattr(event, "planned", False)
        level = logging.WARNING if failsafe else logging.INFO
        log.log(level, "%s (%s -> %s)", event.text, rec.source.value, rec.target.value)
        for fn in self.listeners:
            fn(rec)
        return tr.actions


def markdown_table() -> str:
    """The transition table as docs/OFFBOARD.md shows it (a test keeps the two equal)."""
    lines = ["| state | event | next state | actions |", "|---|---|---|---|"]
    for s in State:
        for e in EVENT_TYPES:
            tr = TABLE.get((s, e))
            if tr is not None:
                acts = ", ".join(a.name.lower() for a in tr.actions) or "-"
                lines.append(f"| {s.value} | {e.__name__} | {tr.next_state.value} | {acts} |")
    return "\n".join(lines)
