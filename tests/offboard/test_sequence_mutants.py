"""The sequence machine's own behaviour beyond its table (quadinv_mav/offboard/sequence.py): a
table given to it is the one it runs, an ignored pair is logged at debug with its event and
state, a planned land is logged as information and a failsafe as a warning. Each test kills
mutants `tools/mutation sequence` left (docs/TESTING.md)."""

from __future__ import annotations

import dataclasses
import logging

import pytest

from quadinv_mav.offboard.sequence import (
    TABLE,
    Action,
    ArmFailed,
    MissionComplete,
    OperatorLand,
    SafetyLimit,
    SequenceMachine,
    State,
    StreamStarted,
    Transition,
)

LOGGER = "quadinv_mav.offboard.sequence"


def test_a_table_given_to_the_machine_replaces_the_flights() -> None:
    m = SequenceMachine({(State.CONNECT, StreamStarted): Transition(State.DONE, (Action.ABORT,))})
    assert m.handle(StreamStarted(), 0.5) == (Action.ABORT,)
    assert m.state is State.DONE
    # the flight's own table would have gone to PRESTREAM with no action
    assert TABLE[(State.CONNECT, StreamStarted)] == Transition(State.PRESTREAM)


def test_an_ignored_event_is_logged_at_debug_with_its_text_and_the_state(
        caplog: pytest.LogCaptureFixture) -> None:
    m = SequenceMachine()
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        assert m.handle(MissionComplete(), 1.0) == ()
    assert m.state is State.CONNECT and m.history == []
    assert [(r.levelno, r.getMessage()) for r in caplog.records] == [
        (logging.DEBUG, "land: mission complete ignored in connect")]


@pytest.mark.parametrize(("event", "level", "text"), [
    (OperatorLand(reason="remote land", planned=True), logging.INFO,
     "land: remote land (mission -> landing)"),
    (OperatorLand(reason="ctrl-c"), logging.WARNING, "land: ctrl-c (mission -> landing)"),
    (SafetyLimit(reason="geofence"), logging.WARNING, "land: geofence (mission -> landing)"),
    (MissionComplete(), logging.INFO, "land: mission complete (mission -> landing)"),
])
def test_a_planned_land_is_information_a_failsafe_a_warning(
        caplog: pytest.LogCaptureFixture, event: object, level: int, text: str) -> None:
    m = SequenceMachine(state=State.MISSION)
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        m.handle(event, 3.0)  # type: ignore[arg-type]
    assert m.state is State.LANDING
    assert [(r.levelno, r.getMessage()) for r in caplog.records] == [(level, text)]


def test_events_are_frozen_and_log_their_class_template() -> None:
    e = ArmFailed(reason="denied")
    assert e.text == "arming failed: denied"
    assert StreamStarted().text == "phase prestream"
    with pytest.raises(dataclasses.FrozenInstanceError):
        e.reason = "other"  # type: ignore[misc]
