"""The MQTT side of a flight, whichever thread or process it runs in (docs/MQTT.md).

:class:`AdapterCore` owns the broker link (:class:`~quadinv_mav.mqtt.connection.MqttLink`),
the intake's pre-parse gate (``intake.Gate``), command parsing and validation, the bounded
queue into the flight, the ack ledger and the ack outbox. It runs in one event loop, and
reaches the flight only through ``submit(parsed) -> CommandResult`` (an awaitable the
owner provides: a call into the flight's loop from a thread, or a message to the flight's
process). Commands are handled one at a time in arrival order; every command received gets
exactly one ack (a redelivered id its first one again), also those still waiting when the
core shuts down; the acks still in the outbox after ``flush_timeout_s`` are counted.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import aiomqtt

from quadinv_mav.mqtt.backoff import Backoff
from quadinv_mav.mqtt.commands import CommandId, CommandRejected, ParsedCommand, parse_command
from quadinv_mav.mqtt.connection import MqttLink, Retained, cancel_and_wait
from quadinv_mav.mqtt.intake import Gate, IntakeLimits, client_of
from quadinv_mav.mqtt.jsonio import encode_json
from quadinv_mav.mqtt.ledger import AckLedger
from quadinv_mav.mqtt.settings import BrokerSettings
from quadinv_mav.mqtt.topics import TELEMETRY_KINDS, VehicleTopics
from quadinv_mav.offboard.interfaces import CommandResult

log = logging.getLogger("quadinv_mav.mqtt.adapter")

_RETAINED_KINDS = {"state": True, "control": False, "stats": True}
ENDED = "not applied: the flight has ended"

Submit = Callable[[ParsedCommand], Awaitable[CommandResult]]


def status_payload(vehicle_id: str, online: bool) -> bytes:
    return encode_json({"vehicle_id": vehicle_id, "status": "online" if online else "offline",
                        "time_unix_s": round(time.time(), 3)})


def ack_payload(command_id: CommandId | None, accepted: bool, reason: str) -> dict[str, Any]:
    return {"id": command_id, "status": "accepted" if accepted else "rejected", "reason": reason}


@dataclass(frozen=True)
class CoreSettings:
    """Everything the core needs, checked by the adapter (picklable: sent to a process)."""

    broker: BrokerSettings
    vehicle_id: str
    prefix: str
    rates_hz: dict[str, float]
    limits: IntakeLimits = field(default_factory=IntakeLimits)
    connect_timeout_s: float = 5.0
    keepalive_s: int = 10
    flush_timeout_s: float = 2.0
    backoff: Backoff | None = None


@dataclass(frozen=True)
class MqttSummary:
    """What the MQTT side did in a flight (``fly --json``'s ``mqtt`` object)."""

    commands_received: int
    commands_applied: int
    acks_sent: int
    """Acks made (one per command received, accepted or rejected)."""
    acks_delivered: int
    """Acks the broker acknowledged (PUBACK) before the adapter closed."""
    acks_undelivered: int
    """Acks still in the outbox when the flush time ran out (lost with the process)."""
    rejected_before_parsing: dict[str, int]
    """By reason: retained, too_large, too_many_objects, rate_limited; and busy (the queue
    into the flight full) and ended (received or waiting when the flight ended)."""

    def to_json(self) -> dict[str, Any]:
        return dict(self.__dict__)


class _Throttled:
    """Warnings that a flood could repeat: the 1st, 10th, 100th and every 1000th of each."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}

    def warn(self, key: str, msg: str, *args: Any) -> None:
        n = self.counts[key] = self.counts.get(key, 0) + 1
        if n in (1, 10, 100) or n % 1000 == 0:
            log.warning(msg + " (%d so far)", *args, n)


class AdapterCore:
    """The link, intake and acks of one vehicle (module docstring). ``start``/``shutdown``
    and everything but ``publish`` run in the core's event loop; ``publish`` may be called
    from any thread."""

    def __init__(self, settings: CoreSettings, submit: Submit) -> None:
        s = settings
        self.settings = s
        self.vehicle_id = s.vehicle_id
        self.topics = VehicleTopics(s.prefix, s.vehicle_id)
        self.limits = s.limits
        self._submit = submit
        self._connect_timeout_s = s.connect_timeout_s
        self._flush_timeout_s = s.flush_timeout_s
        self._offline = Retained(self.topics.status, status_payload(s.vehicle_id, False))
        self._topic_of = {k: self.topics.topic(k) for k in TELEMETRY_KINDS}
        self.link = MqttLink(
            s.broker,
            client_id=f"quadinv-{s.prefix.replace('/', '-')}-{s.vehicle_id}",
            latest={self._topic_of[k]: (s.rates_hz[k], _RETAINED_KINDS[k])
                    for k in TELEMETRY_KINDS},
            subscriptions=(self.topics.cmd, self.topics.cmd + "/+"),
            on_message=self._on_message,
            online=Retained(self.topics.status, status_payload(s.vehicle_id, True)),
            will=self._offline,
            stamp=self._stamp,
            keepalive_s=s.keepalive_s,
            backoff=s.backoff,
        )
        self.gate = Gate(self.limits)
        self.ledger = AckLedger()
        self.acks_sent = 0
        self.commands_applied = 0
        self.busy = 0
        self.ended = 0
        self.acks_undelivered = 0
        self._warn = _Throttled()
        self._queue: asyncio.Queue[ParsedCommand] | None = None
        self._in_flight: ParsedCommand | None = None
        self._closing = False
        self._runner: asyncio.Task[None] | None = None
        self._server: asyncio.Task[None] | None = None

    def publish(self, kind: str, payload: Mapping[str, Any]) -> None:
        topic = self._topic_of.get(kind)
        if topic is not None:
            self.link.put_latest(topic, payload)

    def _stamp(self, payload: Mapping[str, Any]) -> Mapping[str, Any]:
        return {**payload, "vehicle_id": self.vehicle_id, "sent_unix_s": round(time.time(), 3)}

    @property
    def queued_commands(self) -> int:
        return self._queue.qsize() if self._queue is not None else 0

    def summary(self) -> MqttSummary:
        c = self.gate.counts
        return MqttSummary(
            commands_received=c.received, commands_applied=self.commands_applied,
            acks_sent=self.acks_sent, acks_delivered=self.link.stats.delivered,
            acks_undelivered=self.acks_undelivered,
            rejected_before_parsing={"retained": c.retained, "too_large": c.too_large,
                                     "too_many_objects": c.too_many_objects,
                                     "rate_limited": c.rate_limited, "busy": self.busy,
                                     "ended": self.ended})

    async def start(self) -> None:
        """Connect (MqttConnectError after ``connect_timeout_s``) and serve."""
        self._queue = asyncio.Queue(maxsize=self.limits.queue_into_flight)
        self._runner = asyncio.create_task(self._run(), name=f"mqtt-adapter-{self.vehicle_id}")
        await self.link.wait_connected(self._connect_timeout_s)

    async def _run(self) -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self.link.run(), name="mqtt-link")
            self._server = tg.create_task(self._serve_commands(), name="mqtt-commands")

    async def shutdown(self) -> None:
        """Answer what was not handled, flush the acks (bounded), say offline, stop."""
        self._closing = True
        runner, self._runner = self._runner, None
        if self._server is not None:
            await cancel_and_wait(self._server)  # a command being applied is answered below
        # Commands taken from the broker but not handled are answered, not dropped.
        pending = [self._in_flight] if self._in_flight is not None else []
        self._in_flight = None
        while self._queue is not None and not self._queue.empty():
            pending.append(self._queue.get_nowait())
        for parsed in pending:
            self.ended += 1
            self._send_ack(ack_payload(parsed.command_id, False, ENDED))
        if self.link.connected.is_set() or self.link.outbox_size:
            await self.link.flush(timeout_s=self._flush_timeout_s)
        self.acks_undelivered = self.link.outbox_size
        if self.acks_undelivered:
            log.warning("mqtt %s: %d ack(s) not delivered within %.1f s at exit",
                        self.vehicle_id, self.acks_undelivered, self._flush_timeout_s)
        await self.link.say_goodbye(self._offline)
        await self.link.stop()
        if runner is not None:
            await cancel_and_wait(runner)  # lets our own cancellation through
            if not runner.cancelled() and runner.exception() is not None:
                log.error("mqtt %s: adapter stopped with an error", self.vehicle_id,
                          exc_info=runner.exception())

    def _send_ack(self, ack: Mapping[str, Any]) -> None:
        self.link.enqueue(self.topics.ack, encode_json(ack))
        self.acks_sent += 1

    def _reject(self, command_id: CommandId | None, reason: str) -> None:
        self._send_ack(ack_payload(command_id, False, reason))

    def _on_message(self, message: aiomqtt.Message) -> None:
        client = client_of(self.topics.cmd, str(message.topic))
        if client is None:  # not a command topic (deeper levels under cmd/)
            return
        payload = message.payload
        if isinstance(payload, bytes | bytearray):
            raw = bytes(payload)
        elif isinstance(payload, str):
            raw = payload.encode()
        else:  # paho gives bytes; anything else is treated as an empty payload
            raw = b""
        if self._closing:
            self.gate.counts.received += 1
            self.ended += 1
            self._reject(None, ENDED)
            return
        refused = self.gate.check(client, raw, bool(message.retain), time.monotonic())
        if refused:
            self._warn.warn(refused.split(":")[0], "mqtt %s: command refused before parsing: "
                            "%s", self.vehicle_id, refused)
            self._reject(None, refused)
            return
        lim = self.limits
        try:
            parsed = parse_command(raw, max_bytes=lim.max_payload_bytes,
                                   max_mission_segments=lim.max_mission_segments)
        except CommandRejected as rej:
            # A bad payload changes nothing, so it is not remembered (a corrected payload may
            # reuse its id), but an id that already has an outcome keeps it.
            seen = None if rej.command_id is None else self.ledger.lookup(rej.command_id)
            if seen is not None:
                log.warning("mqtt %s: id %r reused by an invalid command; repeating its first "
                            "ack", self.vehicle_id, rej.command_id)
                self._send_ack(seen[1])
                return
            log.info("mqtt %s: command %r rejected: %s", self.vehicle_id, rej.command_id,
                     rej.reason)
            self._reject(rej.command_id, rej.reason)
            return
        assert self._queue is not None
        try:
            self._queue.put_nowait(parsed)
        except asyncio.QueueFull:
            self.busy += 1
            self._warn.warn("busy", "mqtt %s: command queue full, rejecting a command",
                            self.vehicle_id)
            self._reject(parsed.command_id,
                         f"busy: {lim.queue_into_flight} commands already waiting")

    async def _serve_commands(self) -> None:
        assert self._queue is not None
        while True:
            parsed = await self._queue.get()
            self._in_flight = parsed
            ack = await self._apply(parsed)
            self._in_flight = None
            self._send_ack(ack)

    async def _apply(self, parsed: ParsedCommand) -> Mapping[str, Any]:
        """The ack of a valid command: its first one for a known id, else the flight's
        answer (``commander.submit``, run in the flight's loop)."""
        seen = self.ledger.lookup(parsed.command_id)
        if seen is not None:
            fingerprint, ack = seen
            if fingerprint != parsed.fingerprint:
                log.warning("mqtt %s: id %r reused with a different command; not applied, "
                            "repeating its first ack", self.vehicle_id, parsed.command_id)
            return ack
        try:
            result = await self._submit(parsed)
        except RuntimeError as exc:  # the flight's loop is closed, or its process gone
            result = CommandResult(False, f"{ENDED} ({exc})")
        if result.accepted:
            self.commands_applied += 1
        ack = ack_payload(parsed.command_id, result.accepted,
                          result.reason if result.reason or result.accepted else "refused")
        self.ledger.record(parsed.command_id, parsed.fingerprint, ack)
        log.info("mqtt %s: command %r %s %s", self.vehicle_id, parsed.command_id, ack["status"],
                 ack["reason"])
        return ack

