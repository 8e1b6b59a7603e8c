"""Command payload validation: pure, no broker."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from quadinv_mav.mqtt.commands import CommandRejected, parse_command
from quadinv_mav.offboard.interfaces import (
    AbortCommand,
    GotoCommand,
    HoldCommand,
    LandCommand,
    MissionCommand,
)


def parse(doc: object) -> object:
    return parse_command(json.dumps(doc).encode()).command


def reason(payload: bytes | dict[str, object]) -> str:
    raw = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
    with pytest.raises(CommandRejected) as info:
        parse_command(raw)
    return info.value.reason


def test_goto_with_yaw_and_speed_becomes_a_typed_command() -> None:
    cmd = parse({"id": "a", "command": "goto", "position_ned_m": [1, -2.5, -10], "yaw_deg": -45,
                 "speed_m_s": 3})
    assert cmd == GotoCommand((1.0, -2.5, -10.0), -45.0, 3.0, None)
    assert parse({"id": "a", "command": "goto", "position_ned_m": [0, 0, -1],
                  "duration_s": 4.5}) == GotoCommand((0.0, 0.0, -1.0), None, None, 4.5)


def test_no_argument_commands() -> None:
    assert parse({"id": 1, "command": "hold"}) == HoldCommand()
    assert parse({"id": 1, "command": "land"}) == LandCommand()
    assert parse({"id": 1, "command": "abort"}) == AbortCommand()


def test_mission_as_json_of_the_toml_schema_is_accepted_unchanged() -> None:
    table = {"name": "case1", "start_yaw_deg": 0.0, "segment": [
        {"to_position_ned_m": [20.0, -5.0, -10.0], "duration_s": 20.0, "yaw_deg": 0.0},
        {"hover_s": 5.0}, {"land": True}]}
    assert parse({"id": "m", "command": "mission", "mission": table}) == MissionCommand(table)


@pytest.mark.parametrize(("doc", "expected"), [
    ({"id": "x", "command": "goto", "position_ned_m": [0, 0, -1], "speed_m_s": 1,
      "duration_s": 2}, "goto: give speed_m_s or duration_s, not both"),
    ({"id": "x", "command": "goto", "position_ned_m": [0, 0, -1], "speed_m_s": 0},
     "goto: speed_m_s: 0 m/s must be >= 0.1 m/s"),
    # a near-zero speed would make a near-endless segment the flight cannot even check
    ({"id": "x", "command": "goto", "position_ned_m": [0, 0, -1], "speed_m_s": 1e-10},
     "goto: speed_m_s: 1e-10 m/s must be >= 0.1 m/s"),
    ({"id": "x", "command": "goto", "position_ned_m": [0, 0, -1], "duration_s": 86400},
     "goto: duration_s: 86400 s must be <= 3600.0 s"),
    # the same bounds for a mission (limits.py: stricter than a mission file's) ...
    ({"id": "x", "command": "mission", "mission": {"name": "m", "segment": [
        {"hover_s": 1}, {"to_position_ned_m": [0, 0, -1], "speed_m_s": 0.05}]}},
     "mission.segment[1].speed_m_s: 0.05 m/s must be >= 0.1 m/s in a command"),
    # ... and a mission file's own bounds (control/mission.py) before them
    ({"id": "x", "command": "mission", "mission": {"name": "m", "segment": [
        {"hover_s": 1}, {"to_position_ned_m": [0, 0, -1], "speed_m_s": 1e-10}]}},
     "mission.segment[1].speed_m_s: 1e-10 m/s must be >= 0.01 m/s"),
    ({"id": "x", "command": "mission", "mission": {"name": "m", "segment": [
        {"to_position_ned_m": [0, 0, -1], "duration_s": 2}, {"hover_s": 2000},
        {"hover_s": 2000}]}},
     "mission: lasts 4002 s, more than the 3600 s one command may describe"),
    ({"id": "x", "command": "mission", "mission": {"name": "m", "segment": [
        {"hover_s": 500}] * 10}}, "mission: lasts 5000 s"),
    ({"id": "x", "command": "mission", "mission": {"name": "m", "segment": [
        {"to_position_ned_m": [0, 0, -1], "duration_s": 2}, {"hover_s": 1e-300}]}},
     "mission.segment[1].hover_s: 1e-300 s must be >= 0.05 s"),
    ({"id": "x", "command": "goto", "position_ned_m": [0, 0, 2e5]},
     "goto: position_ned_m[2]: 200000.0 m must be <= 100000.0 m"),
    ({"id": "x", "command": "goto", "position_ned_m": [0, "1", 0]},
     "goto: position_ned_m[1]: expected a number, got str '1'"),
    ({"id": "x", "command": "goto", "position_ned_m": [0, 0, -1], "yaw_deg": True},
     "goto: yaw_deg: expected a number, got bool True"),
    ({"id": "x", "command": "goto"}, "goto: position_ned_m: missing"),
    ({"id": "x", "command": "mission"}, "mission: missing"),
    ({"id": "x", "command": "mission", "mission": {"name": "m", "segment": []}},
     "mission.segment: expected a non-empty list"),
    ({"id": "x", "command": "mission", "mission": {"segment": [{"hover_s": 1}]}},
     "mission.name: missing"),
    ({"id": "x", "command": "mission", "mission": {"name": "m", "segment": [{"fly": 1}]}},
     "mission.segment[0]: a segment needs exactly one of to_position_ned_m"),
    ({"id": "x", "command": "mission", "mission": {"name": "m", "segment": [
        {"to_position_ned_m": [0, 0, -1]}]}},
     "mission.segment[0].duration_s: give exactly one of duration_s or speed_m_s"),
    ({"id": "x", "command": "mission", "mission": {"name": "m", "segment": [{"land": False}]}},
     "land: must be true"),
    ({"id": "x", "command": "mission", "mission": {"name": "m", "colour": "red",
                                                    "segment": [{"land": True}]}},
     "mission.colour: unknown key"),
    ({"id": "x", "command": 3}, "command: unknown command '3'"),
    ({"id": True, "command": "hold"}, "id: expected a string or an integer"),
    ({"id": "", "command": "hold"}, "id: must be 1-128 characters"),
    ({"id": "y" * 129, "command": "hold"}, "id: must be 1-128 characters"),
])
def test_invalid_commands_are_rejected_naming_the_field(doc: dict[str, object],
                                                        expected: str) -> None:
    assert expected in reason(doc)


@pytest.mark.parametrize(("payload", "expected"), [
    (b'{"id":"n","command":"goto","position_ned_m":[NaN,0,0]}', "NaN is not allowed"),
    (b'{"id":"n","command":"goto","position_ned_m":[-Infinity,0,0]}', "-Infinity is not allowed"),
    (b'{"id":"n","command":"goto","position_ned_m":[1e400,0,0]}', "must be finite"),
    (b"[" * 100000, "payload too large"),
    (b"[" * 60000, "nested too deeply"),
    (b'{"id": "a", "command": "hold"} trailing', "not JSON: Extra data"),
    (b'\xef\xbb\xbf{"id": 1}', "not JSON"),
    # integers beyond any float: "not finite" like 1e999, never an OverflowError later
    (b'{"id":"n","command":"goto","position_ned_m":[' + b"9" * 400 + b',0,0]}',
     "position_ned_m[0]: must be finite, got inf"),
    (b'{"id":"n","command":"goto","position_ned_m":[1,0,-' + b"9" * 5000 + b']}',
     "position_ned_m[2]: must be finite, got -inf"),
    (b'{"id":"n","command":"goto","position_ned_m":[1,0,0],"yaw_deg":' + b"9" * 30 + b"}",
     "yaw_deg: 1e+30 deg must be <= 360.0 deg"),
    (b'{"id":' + b"9" * 5000 + b',"command":"hold"}', "id: expected a string or an integer"),
    # which of two values would count is parser-dependent: refuse the ambiguity
    (b'{"id": "a", "command": "goto", "command": "abort"}', "duplicate key 'command'"),
    (b'{"id": "a", "id": "b", "command": "hold"}', "duplicate key 'id'"),
    (b'{"id": "a", "command": "mission", "mission": {"name": "m", "name": "n", "segment": '
     b'[{"hover_s": 1}]}}', "duplicate key 'name'"),
])
def test_non_json_and_non_finite_payloads_are_rejected(payload: bytes, expected: str) -> None:
    assert expected in reason(payload)


def test_integer_ids_up_to_64_bits_are_kept_exactly() -> None:
    for cid in (2**63 - 1, -(2**63 - 1), 0):
        assert parse_command(json.dumps({"id": cid, "command": "hold"}).encode()).command_id \
            == cid
    assert "id: integer out of range" in reason({"id": 2**63, "command": "hold"})


def test_the_id_is_kept_in_the_rejection_when_it_could_be_read() -> None:
    with pytest.raises(CommandRejected) as info:
        parse_command(b'{"id": 42, "command": "goto", "position_ned_m": [0, 0]}')
    assert info.value.command_id == 42
    with pytest.raises(CommandRejected) as info:
        parse_command(b"not json")
    assert info.value.command_id is None


def test_same_command_has_the_same_fingerprint_whatever_the_key_order() -> None:
    a = parse_command(b'{"id": 1, "command": "goto", "position_ned_m": [1, 2, -3]}')
    b = parse_command(b'{"position_ned_m": [1, 2, -3], "command": "goto", "id": 1}')
    c = parse_command(b'{"id": 1, "command": "goto", "position_ned_m": [1, 2, -4]}')
    assert a.fingerprint == b.fingerprint != c.fingerprint


@given(st.binary(max_size=300))
def test_arbitrary_bytes_never_escape_as_anything_but_a_rejection(raw: bytes) -> None:
    try:
        parse_command(raw)
    except CommandRejected as rej:
        assert rej.reason


@given(st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=10),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(
        st.sampled_from(["id", "command", "position_ned_m", "yaw_deg", "speed_m_s",
                         "duration_s", "mission", "segment", "name", "hover_s", "land",
                         "to_position_ned_m"]), children, max_size=5),
    max_leaves=20))
def test_arbitrary_json_is_parsed_into_a_valid_command_or_rejected(doc: object) -> None:
    try:
        raw = json.dumps(doc).encode()
    except ValueError:
        return
    try:
        cmd = parse_command(raw).command
    except CommandRejected:
        return
    if isinstance(cmd, GotoCommand):
        assert all(math.isfinite(v) for v in cmd.position_ned_m)
