"""The intake's limits before parsing (quadinv_mav/mqtt/intake.py): pure, the time passed in."""

from __future__ import annotations

import json

import pytest

from quadinv_mav.config.spec import ConfigError
from quadinv_mav.mqtt.commands import CommandRejected, parse_command
from quadinv_mav.mqtt.intake import Gate, IntakeLimits, TokenBucket, client_of

HOLD = b'{"id": 1, "command": "hold"}'


def test_a_bucket_gives_its_burst_then_its_rate() -> None:
    b = TokenBucket(rate_hz=10.0, burst=3, now_s=0.0)
    assert [b.take(0.0) for _ in range(4)] == [True, True, True, False]
    assert not b.take(0.05)  # half a token
    assert b.take(0.1) and not b.take(0.1)
    assert [b.take(100.0) for _ in range(4)] == [True, True, True, False]  # capped at burst


def test_the_checks_come_in_order_and_each_is_counted() -> None:
    gate = Gate(IntakeLimits(max_payload_bytes=1000, max_mission_segments=3, client_burst=2,
                             client_rate_hz=0.001, total_burst=100, total_rate_hz=0.001))
    big = b"{" * 2000
    assert gate.check("", big, True, 0.0).startswith("retained commands are ignored")
    assert gate.check("", big, False, 0.0) == "payload too large: 2000 bytes > 1000"
    four = json.dumps({"id": 1, "command": "mission", "mission": {
        "name": "m", "segment": [{"hover_s": 1}] * 4}}).encode()
    assert gate.check("", four, False, 0.0) == (
        "too many JSON objects: 6 > 5 (a mission has at most 3 segments)")
    assert gate.check("a", HOLD, False, 0.0) == ""
    assert gate.check("a", HOLD, False, 0.0) == ""
    assert gate.check("a", HOLD, False, 0.0) == (
        "rate limited: more than 0.001 commands/s from client 'a' (burst 2)")
    assert gate.check("b", HOLD, False, 0.0) == ""  # another client has its own bucket
    c = gate.counts
    assert (c.received, c.retained, c.too_large, c.too_many_objects, c.rate_limited,
            c.parsed) == (7, 1, 1, 1, 1, 3)


def test_the_total_bucket_bounds_many_clients_and_spends_nothing_when_it_refuses() -> None:
    gate = Gate(IntakeLimits(client_burst=1, client_rate_hz=0.001, total_burst=3,
                             total_rate_hz=0.001, max_clients=2))
    assert [gate.check(f"c{i}", HOLD, False, 0.0) == "" for i in range(3)] == [True] * 3
    refused = gate.check("c9", HOLD, False, 0.0)
    assert refused == "rate limited: more than 0.001 commands/s from all clients (burst 3)"
    # c9 kept its own token: it goes through once the total has one again (1000 s later)
    assert gate.check("c9", HOLD, False, 1000.0) == ""
    assert len(gate._clients) == 2  # least recently used forgotten


def test_the_client_is_the_level_after_cmd() -> None:
    assert client_of("q/sys1/cmd", "q/sys1/cmd") == ""
    assert client_of("q/sys1/cmd", "q/sys1/cmd/ops") == "ops"
    assert client_of("q/sys1/cmd", "q/sys1/cmd/a/b") is None
    assert client_of("q/sys1/cmd", "q/sys1/cmdx") is None
    assert client_of("q/sys1/cmd", "q/sys1/cmd/") is None


@pytest.mark.parametrize(("field", "value"), [
    ("max_payload_bytes", 0), ("max_mission_segments", True), ("client_burst", 1.5),
    ("client_rate_hz", 0.0), ("total_rate_hz", float("nan")), ("queue_into_flight", -1)])
def test_limits_out_of_range_are_a_config_error_naming_the_field(field: str,
                                                                  value: object) -> None:
    with pytest.raises(ConfigError, match=field):
        IntakeLimits(**{field: value})  # type: ignore[arg-type]


def test_a_mission_over_the_segment_bound_is_refused_before_its_segments_are_read() -> None:
    # the second segment is invalid, but the count is checked first
    doc = {"id": "m", "command": "mission", "mission": {
        "name": "m", "segment": [{"hover_s": 1}, {"hover_s": "soon"}, {"hover_s": 1}]}}
    with pytest.raises(CommandRejected) as exc:
        parse_command(json.dumps(doc).encode(), max_mission_segments=2)
    assert exc.value.command_id == "m"
    assert exc.value.reason == "mission.segment: 3 segments > 2 in a command"
