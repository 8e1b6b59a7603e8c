"""A hostile command flood for the isolation test and benchmark (docs/MQTT.md, "Isolation").

``hostile_payloads(n, seed)`` gives ``n`` (topic suffix, payload) pairs that the intake must
refuse, each for one of the reasons an attacker or a broken client would give it: 200 kB
bodies, missions of 3000-5000 waypoints, bytes that are not UTF-8 or not JSON, NaN and 1e999,
nesting 50000 deep, duplicate keys, unknown commands and keys, bad ids, and valid commands
the flight refuses (a goto 500 m outside the fence, a 100-segment mission that leaves it),
spread over the plain ``cmd`` topic and ten ``cmd/<client>`` ones. None of them may be
accepted.

``flood(...)`` publishes them with QoS 1 from a paho client of its own (no event loop shared
with anyone: run it in its own process, ``python -m quadinv_mav.mqtt.flood``), counts the acks
on the ack topic and returns a report. It prints nothing but the report (JSON) when run as a
program.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

KINDS = ("big_body", "huge_mission", "not_utf8", "not_json", "nan", "inf", "deep",
         "duplicate_key", "unknown_command", "unknown_key", "bad_id", "outside_fence",
         "mission_leaves_fence")
CLIENTS = ("", *(f"h{i}" for i in range(10)))


def _payload(kind: str, i: int, rng: random.Random) -> bytes:
    cid = f"x{i}"
    if kind == "big_body":
        return json.dumps({"id": cid, "command": "goto", "position_ned_m": [1.0, 0.0, -4.0],
                           "note": "x" * 200_000}).encode()
    if kind == "huge_mission":
        n = rng.randint(3000, 5000)
        return json.dumps({"id": cid, "command": "mission", "mission": {
            "name": "huge", "segment": [{"hover_s": 1}] * n}}).encode()
    if kind == "not_utf8":
        return bytes(rng.randrange(128, 256) for _ in range(rng.randint(1, 2000)))
    if kind == "not_json":
        return bytes(rng.randrange(32, 127) for _ in range(rng.randint(1, 2000)))
    if kind == "nan":
        return b'{"id": "%s", "command": "goto", "position_ned_m": [NaN, 0, -5]}' % cid.encode()
    if kind == "inf":
        return b'{"id": "%s", "command": "goto", "position_ned_m": [1e999, 0, -5]}' % cid.encode()
    if kind == "deep":
        return b"[" * 50_000 + b"]" * 50_000
    if kind == "duplicate_key":
        return b'{"id": "%s", "command": "hold", "command": "land"}' % cid.encode()
    if kind == "unknown_command":
        return json.dumps({"id": cid, "command": "self_destruct"}).encode()
    if kind == "unknown_key":
        return json.dumps({"id": cid, "command": "goto", "position_ned_m": [1, 0, -5],
                           "sped_m_s": 3}).encode()
    if kind == "bad_id":
        return json.dumps({"id": [cid], "command": "hold"}).encode()
    if kind == "outside_fence":
        return json.dumps({"id": cid, "command": "goto",
                           "position_ned_m": [500.0, rng.uniform(-50, 50), -5.0]}).encode()
    if kind == "mission_leaves_fence":
        segs: list[dict[str, Any]] = [
            {"to_position_ned_m": [rng.uniform(-5, 5), rng.uniform(-5, 5), -3.0],
             "duration_s": 1.0} for _ in range(99)]
        segs.append({"to_position_ned_m": [400.0, 0.0, -3.0], "speed_m_s": 5.0})
        return json.dumps({"id": cid, "command": "mission",
                           "mission": {"name": "leaves", "segment": segs}}).encode()
    raise ValueError(kind)


def hostile_payloads(n: int, seed: int = 13) -> Iterator[tuple[str, bytes]]:
    """``n`` (client topic level, payload), kinds in turn, deterministic for a seed."""
    rng = random.Random(seed)
    for i in range(n):
        yield rng.choice(CLIENTS), _payload(KINDS[i % len(KINDS)], i, rng)


@dataclass
class FloodReport:
    sent: int = 0
    bytes_sent: int = 0
    publish_s: float = 0.0
    """Wall time until the broker acknowledged the last payload."""
    acked: int = 0
    acked_s: float = 0.0
    """Wall time until the last ack arrived (or the wait ran out)."""
    statuses: dict[str, int] = field(default_factory=dict)
    reasons: dict[str, int] = field(default_factory=dict)
    """Acks by the start of their reason (up to the first ':')."""

    @property
    def payloads_per_s(self) -> float:
        return self.acked / self.acked_s if self.acked_s > 0 else 0.0


def flood(host: str, port: int, cmd_topic: str, ack_topic: str, n: int, *, seed: int = 13,
          window: int = 256, ack_timeout_s: float = 300.0) -> FloodReport:
    """Publish ``n`` hostile payloads (QoS 1, at most ``window`` unacknowledged) and wait for
    ``n`` acks on ``ack_topic``."""
    import paho.mqtt.client as mqtt
    from paho.mqtt.enums import CallbackAPIVersion

    report = FloodReport()
    lock = threading.Condition()
    state = {"puback": 0, "acked": 0}
    all_acked = threading.Event()
    subscribed = threading.Event()

    def on_message(_c: Any, _u: Any, msg: Any) -> None:
        try:
            body = json.loads(msg.payload)
        except ValueError:
            body = {}
        status = str(body.get("status"))
        reason = str(body.get("reason", "")).split(":")[0].split(" (")[0]
        with lock:
            report.statuses[status] = report.statuses.get(status, 0) + 1
            report.reasons[reason] = report.reasons.get(reason, 0) + 1
            state["acked"] += 1
            if state["acked"] >= n:
                all_acked.set()

    def on_publish(*_a: Any) -> None:
        with lock:
            state["puback"] += 1
            lock.notify_all()

    c = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=f"quadinv-flood-{port}-{seed}",
                    protocol=mqtt.MQTTv5)
    c.max_inflight_messages_set(window)
    c.on_message = on_message
    c.on_publish = on_publish
    c.on_subscribe = lambda *_a: subscribed.set()
    c.connect(host, port)
    c.loop_start()
    try:
        c.subscribe(ack_topic, qos=1)
        if not subscribed.wait(10.0):
            raise RuntimeError("no SUBACK from the broker")
        t0 = time.monotonic()
        for client, payload in hostile_payloads(n, seed):
            with lock:
                while report.sent - state["puback"] >= window:
                    lock.wait(1.0)
            c.publish(f"{cmd_topic}/{client}" if client else cmd_topic, payload, qos=1)
            report.sent += 1
            report.bytes_sent += len(payload)
        with lock:
            while state["puback"] < n and time.monotonic() - t0 < ack_timeout_s:
                lock.wait(1.0)
        report.publish_s = time.monotonic() - t0
        all_acked.wait(max(0.0, ack_timeout_s - report.publish_s))
        report.acked_s = time.monotonic() - t0
        report.acked = state["acked"]
    finally:
        c.loop_stop()
        c.disconnect()
    return report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--cmd-topic", required=True)
    p.add_argument("--ack-topic", required=True)
    p.add_argument("-n", type=int, default=10_000)
    p.add_argument("--seed", type=int, default=13)
    args = p.parse_args(argv)
    r = flood(args.host, args.port, args.cmd_topic, args.ack_topic, args.n, seed=args.seed)
    json.dump({**r.__dict__, "payloads_per_s": round(r.payloads_per_s, 1)}, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
