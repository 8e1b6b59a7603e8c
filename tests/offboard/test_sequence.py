"""The flight's sequence state machine alone, table-driven: no link, no clock, no emulator."""

from __future__ import annotations

import dataclasses
import inspect
import logging
from pathlib import Path

import pytest

from quadinv_mav.offboard import sequence as seq
from quadinv_mav.offboard.flight import PHASES
from quadinv_mav.offboard.sequence import (
    EVENT_TYPES,
    IGNORED,
    TABLE,
    Action,
    Event,
    SequenceMachine,
    State,
    Transition,
)

A, S = Action, State


def make(cls: type[Event]) -> Event:
    """An instance of an event type, its required fields filled with plain values."""
    kw: dict[str, object] = {}
    for f in dataclasses.fields(cls):
        if f.default is dataclasses.MISSING:
            kw[f.name] = 3 if f.type in (int, "int") else f"why {cls.__name__}"
    return cls(**kw)


def concrete_event_types() -> set[type[Event]]:
    """Every Event subclass defined in sequence.py except the abstract bases."""
    return {c for _n, c in inspect.getmembers(seq, inspect.isclass)
            if issubclass(c, Event) and c not in (Event, seq.LandTrigger)}


def test_every_state_event_pair_is_decided_exactly_once() -> None:
    """A new state, or a new event class in sequence.py, fails here until every pair with it
    is either a transition or explicitly ignored (IGNORED_BY_STATE)."""
    assert concrete_event_types() == set(EVENT_TYPES)
    pairs = {(s, e) for s in State for e in concrete_event_types()}
    assert set(TABLE) | IGNORED == pairs
    assert not set(TABLE) & IGNORED
    assert set(seq.IGNORED_BY_STATE) == set(State)
    assert len(pairs) == len(State) * len(EVENT_TYPES) == 252


def test_a_missing_decision_is_reported_by_pair() -> None:
    table = dict(TABLE)
    del table[(S.LANDING, seq.TelemetryLost)]
    assert seq.undecided(table, IGNORED) == {(S.LANDING, seq.TelemetryLost)}
    assert seq.undecided(TABLE, IGNORED) == set()


ROWS: list[tuple[State, type[Event], State, tuple[Action, ...]]] = [
    (S.CONNECT, seq.StreamStarted, S.PRESTREAM, ()),
    (S.CONNECT, seq.OperatorLand, S.ABORTED, (A.RECORD_FAILSAFE, A.ABORT)),
    (S.PRESTREAM, seq.PrestreamDone, S.ARMING, ()),
    (S.PRESTREAM, seq.OperatorLand, S.ABORTED, (A.RECORD_FAILSAFE, A.ABORT)),
    (S.ARMING, seq.ArmAccepted, S.ARMING, (A.SCHEDULE_MISSION,)),
    (S.ARMING, seq.ArmFailed, S.ABORTED, (A.RECORD_FAILSAFE, A.ABORT)),
    (S.ARMING, seq.MissionStartDue, S.MISSION, (A.START_MISSION,)),
    (S.ARMING, seq.OperatorLand, S.LANDING, (A.RECORD_FAILSAFE, A.START_LANDING)),
    (S.MISSION, seq.TelemetryLost, S.HOLD, (A.RECORD_FAILSAFE, A.REQUEST_PX4_HOLD)),
    (S.MISSION, seq.LiftedOff, S.MISSION, (A.RESET_CONTROLLER,)),
    (S.MISSION, seq.MissionComplete, S.LANDING,
     (A.MARK_COMPLETED, A.HOLD_STREAM, A.START_LANDING)),
    (S.MISSION, seq.CommandLandComplete, S.LANDING, (A.HOLD_STREAM, A.START_LANDING)),
    (S.MISSION, seq.SafetyLimit, S.LANDING,
     (A.RECORD_FAILSAFE, A.HOLD_STREAM, A.START_LANDING)),
    (S.MISSION, seq.ModeChanged, S.LANDING,
     (A.RECORD_FAILSAFE, A.HOLD_STREAM, A.START_LANDING)),
    (S.MISSION, seq.AutopilotDisarmed, S.LANDING,
     (A.RECORD_FAILSAFE, A.HOLD_STREAM, A.START_LANDING)),
    (S.MISSION, seq.OperatorLand, S.LANDING,
     (A.RECORD_FAILSAFE, A.HOLD_STREAM, A.START_LANDING)),
    (S.MISSION, seq.ControllerFault, S.LANDING,
     (A.RECORD_FAILSAFE, A.HOLD_STREAM, A.START_LANDING)),
    (S.HOLD, seq.TelemetryBack, S.PX4_HOLD, ()),
    (S.HOLD, seq.SafetyLimit, S.LANDING, (A.RECORD_FAILSAFE, A.HOLD_STREAM, A.START_LANDING)),
    (S.PX4_HOLD, seq.TelemetryLost, S.HOLD, (A.RECORD_FAILSAFE, A.REQUEST_PX4_HOLD)),
    (S.PX4_HOLD, seq.MissionComplete, S.LANDING,
     (A.MARK_COMPLETED, A.HOLD_STREAM, A.START_LANDING)),
    # what happens when telemetry stops during our landing: PX4 Hold is asked for, as in
    # the mission; the landing goes on when it returns
    (S.LANDING, seq.TelemetryLost, S.LANDING, (A.RECORD_FAILSAFE, A.REQUEST_PX4_HOLD)),
    (S.LANDING, seq.LiftedOff, S.LANDING, (A.RESET_CONTROLLER,)),
    (S.LANDING, seq.Px4LandAccepted, S.PX4_LANDING, ()),
    (S.LANDING, seq.LandingFinished, S.DONE, ()),
    (S.PX4_LANDING, seq.LandingFinished, S.DONE, ()),
    # touchdown as PX4 detects it: the mission's land segment, our descent
    (S.MISSION, seq.GroundContact, S.GROUND_CONTACT, (A.MARK_COMPLETED,)),
    (S.MISSION, seq.Touchdown, S.LANDED, (A.MARK_COMPLETED, A.WAIT_DISARM)),
    (S.LANDING, seq.GroundContact, S.GROUND_CONTACT, ()),
    (S.LANDING, seq.Touchdown, S.LANDED, (A.WAIT_DISARM,)),
    (S.GROUND_CONTACT, seq.Touchdown, S.LANDED, (A.WAIT_DISARM,)),
    (S.GROUND_CONTACT, seq.GroundContactLost, S.LANDING, (A.DESCEND, A.START_LANDING)),
    (S.GROUND_CONTACT, seq.Px4LandAccepted, S.PX4_LANDING, ()),
    (S.GROUND_CONTACT, seq.LandingFinished, S.DONE, ()),
    (S.LANDED, seq.LandingFinished, S.DONE, ()),
]


@pytest.mark.parametrize(("state", "event", "target", "actions"), ROWS,
                         ids=[f"{r[0].name}-{r[1].__name__}" for r in ROWS])
def test_transition_rows(state: State, event: type[Event], target: State,
                         actions: tuple[Action, ...]) -> None:
    assert TABLE[(state, event)] == Transition(target, actions)
    m = SequenceMachine(state=state)
    seen: list[seq.Record] = []
    m.listeners.append(seen.append)
    ev = make(event)
    assert m.handle(ev, 12.5) == actions
    assert m.state is target
    assert seen == m.history == [seq.Record(12.5, state, ev, target, actions)]


@pytest.mark.parametrize(("state", "event"), sorted(TABLE, key=lambda k: (k[0].name,
                                                                          k[1].__name__)),
                         ids=lambda v: getattr(v, "name", None) or v.__name__)
def test_every_table_row_is_applied_and_logged_once(state: State, event: type[Event]) -> None:
    m = SequenceMachine(state=state)
    seen: list[seq.Record] = []
    m.listeners.append(seen.append)
    assert m.handle(make(event), 1.0) == TABLE[(state, event)].actions
    assert m.state is TABLE[(state, event)].next_state
    assert len(seen) == len(m.history) == 1


@pytest.mark.parametrize(("state", "event"), sorted(IGNORED, key=lambda k: (k[0].name,
                                                                            k[1].__name__)),
                         ids=lambda v: getattr(v, "name", None) or v.__name__)
def test_ignored_pairs_change_nothing_and_log_no_event(state: State,
                                                       event: type[Event]) -> None:
    m = SequenceMachine(state=state)
    seen: list[seq.Record] = []
    m.listeners.append(seen.append)
    assert m.handle(make(event), 1.0) == ()
    assert m.state is state and seen == [] and m.history == []


def test_land_triggers_end_the_mission_from_every_airborne_mission_state() -> None:
    for s in (S.MISSION, S.HOLD, S.PX4_HOLD):
        for e in (seq.OperatorLand, seq.SafetyLimit, seq.ModeChanged, seq.AutopilotDisarmed,
                  seq.ControllerFault):
            tr = TABLE[(s, e)]
            assert tr.next_state is S.LANDING and A.START_LANDING in tr.actions
            assert A.RECORD_FAILSAFE in tr.actions
    # and nothing restarts a landing or a finished flight
    for s in (S.LANDING, S.PX4_LANDING, S.DONE, S.ABORTED):
        assert all((s, e) in IGNORED for e in (seq.OperatorLand, seq.SafetyLimit,
                                               seq.MissionComplete))


def test_a_flight_with_a_telemetry_hold_reads_as_its_events(
        caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="quadinv_mav.offboard.sequence")
    m = SequenceMachine()
    steps: list[tuple[Event, State]] = [
        (seq.StreamStarted(), S.PRESTREAM), (seq.PrestreamDone(), S.ARMING),
        (seq.ArmAccepted(), S.ARMING), (seq.ArmAccepted(), S.ARMING),
        (seq.MissionStartDue(), S.MISSION), (seq.LiftedOff(), S.MISSION),
        (seq.TelemetryLost("telemetry stale (0.31 s > 0.3 s)"), S.HOLD),
        (seq.MissionComplete(), S.HOLD),  # not while holding
        (seq.TelemetryBack(), S.PX4_HOLD),
        (seq.ModeChanged("the autopilot left HOLD (mode POSCTL)"), S.LANDING),
        (seq.MissionComplete(), S.LANDING),  # the first reason wins
        (seq.Px4LandAccepted(), S.PX4_LANDING), (seq.TelemetryLost("late"), S.PX4_LANDING),
        (seq.LandingFinished(), S.DONE), (seq.OperatorLand("Ctrl-C"), S.DONE),
    ]
    for i, (ev, want) in enumerate(steps):
        m.handle(ev, float(i))
        assert m.state is want, (i, ev)
    assert [(r.t_s, r.event.text) for r in m.history] == [
        (0.0, "phase prestream"), (1.0, "phase arming"), (2.0, "armed"), (3.0, "armed"),
        (4.0, "phase mission"), (5.0, "lift-off: controller integrators reset"),
        (6.0, "hold: telemetry stale (0.31 s > 0.3 s)"),
        (8.0, "telemetry back: PX4 holds until the landing"),
        (9.0, "land: the autopilot left HOLD (mode POSCTL)"), (11.0, "AUTO.LAND accepted"),
        (13.0, "phase done")]
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warnings == ["hold: telemetry stale (0.31 s > 0.3 s) (mission -> hold)",
                        "land: the autopilot left HOLD (mode POSCTL) (px4 hold -> landing)"]


def test_planned_landings_are_not_failsafes_but_operator_ones_are() -> None:
    assert seq.MissionComplete().planned and seq.CommandLandComplete().planned
    assert not seq.OperatorLand("Ctrl-C").planned
    assert seq.OperatorLand("done", planned=True).planned
    assert seq.MissionComplete().text == "land: mission complete"


def test_public_phases_are_the_documented_ones() -> None:
    assert {s.phase for s in State} == set(PHASES)
    assert S.PX4_HOLD.phase == "hold" and S.PX4_LANDING.phase == "landing"
    assert S.ABORTED.phase == "done"
    assert seq.EXPECTED_MODE == {S.MISSION: "OFFBOARD", S.HOLD: "HOLD", S.PX4_HOLD: "HOLD"}


def test_the_documented_state_table_is_the_code_s() -> None:
    doc = (Path(__file__).resolve().parents[2] / "docs" / "OFFBOARD.md").read_text()
    assert seq.markdown_table() in doc
    assert seq.markdown_table().count("\n") == len(TABLE) + 1
