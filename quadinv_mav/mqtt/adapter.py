"""The flight's MQTT adapter: telemetry out, validated commands in, acks back (docs/MQTT.md).

``MqttAdapter`` is an async context manager and a ``TelemetrySink``. Its broker client runs in
a thread of its own, with its own event loop (:class:`~quadinv_mav.mqtt.loop_thread.
LoopThread`): the flight's loop never reads a socket, decodes a payload or validates a command
for MQTT. ``publish(kind, payload)`` only stores the newest payload; the link's publisher
sends ``state``, ``control`` and ``stats`` at their own rates (``state`` and ``stats``
retained). Commands arrive on ``<prefix>/<vehicle>/cmd`` (or ``cmd/<client>``, QoS 1) and are
refused before parsing when retained, too large, holding too many objects or over their
client's rate (``intake.Gate``), else parsed and validated in the thread; valid ones wait in
a bounded queue and are handed to the flight one at a time in arrival order
(``commander.submit`` runs in the flight's loop, which decides). Every command gets one ack on
``<prefix>/<vehicle>/ack`` (QoS 1, kept in an outbox until the broker has it); a redelivered id
gets its first ack again and is never re-applied. On exit the acks still queued are flushed
for at most ``flush_timeout_s``; those left are counted (``summary()``).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import aiomqtt

from quadinv_mav.mqtt.backoff import Backoff
from quadinv_mav.mqtt.commands import CommandId, CommandRejected, ParsedCommand, parse_command
from quadinv_mav.mqtt.connection import MqttLink, Retained, cancel_and_wait
from quadinv_mav.mqtt.intake import Gate, IntakeLimits, client_of
from quadinv_mav.mqtt.jsonio import encode_json
from quadinv_mav.mqtt.ledger import AckLedger
from quadinv_mav.mqtt.loop_thread import LoopThread
from quadinv_mav.mqtt.settings import TlsOptions, check_positive, parse_broker_url
from quadinv_mav.mqtt.topics import DEFAULT_PREFIX, TELEMETRY_KINDS, VehicleTopics
from quadinv_mav.offboard.interfaces import CommandResult, TopicKind, VehicleCommander

log = logging.getLogger(__name__)

_RETAINED_KINDS = {"state": True, "control": False, "stats": True}
MAX_QUEUED_COMMANDS = IntakeLimits().queue_into_flight
DEFAULT_RATES_HZ = {"state": 10.0, "control": 10.0, "stats": 1.0}
ENDED = "not applied: the flight has ended"


def status_payload(vehicle_id: str, online: bool) -> bytes:
    return encode_json({"vehicle_id": vehicle_id, "status": "online" if online else "offline",
                        "time_unix_s": round(time.time(), 3)})


def ack_payload(command_id: CommandId | None, accepted: bool, reason: str) -> dict[str, Any]:
    return {"id": command_id, "status": "accepted" if accepted else "rejected", "reason": reason}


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
    """By reason: retained, too_large, too_many_objects, rate_limited, busy, ended."""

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


class MqttAdapter:
    """Telemetry publisher and command intake of one vehicle.

    Rates in Hz (wall clock); ``connect_timeout_s`` bounds the wait for the first connection
    on entry (MqttConnectError after it); later outages are ridden out by reconnecting.
    ``prefix`` and the rates not given (None) come from the URL's query (``?prefix=lab&
    state_hz=20``), else the defaults: ``quadinv``, state 10 Hz, control 10 Hz, stats 1 Hz.
    ``limits``: what the intake takes in (sizes, rates, queue); ``flush_timeout_s``: how long
    the exit waits for the broker to take the acks still queued.
    Enter it from the event loop that runs ``commander`` (the flight's).
    """

    def __init__(
        self,
        url: str,
        vehicle_id: str,
        commander: VehicleCommander,
        *,
        prefix: str | None = None,
        state_hz: float | None = None,
        control_hz: float | None = None,
        stats_hz: float | None = None,
        username: str | None = None,
        password: str | None = None,
        tls: TlsOptions | None = None,
        connect_timeout_s: float = 5.0,
        keepalive_s: int = 10,
        backoff: Backoff | None = None,
        limits: IntakeLimits | None = None,
        flush_timeout_s: float = 2.0,
    ) -> None:
        self.broker = parse_broker_url(url, username=username, password=password, tls=tls)
        opts = self.broker.options
        prefix = prefix if prefix is not None else opts.prefix or DEFAULT_PREFIX
        self.topics = VehicleTopics(prefix, vehicle_id)
        self.vehicle_id = vehicle_id
        given = {"state": (state_hz, opts.state_hz), "control": (control_hz, opts.control_hz),
                 "stats": (stats_hz, opts.stats_hz)}
        rates: dict[str, float] = {}
        for kind, (arg, in_url) in given.items():
            chosen = arg if arg is not None else in_url
            rates[kind] = DEFAULT_RATES_HZ[kind] if chosen is None else chosen
        for kind, hz in rates.items():
            check_positive(f"{kind}_hz", hz, "Hz", 1000.0)
        self.rates_hz = rates
        check_positive("connect_timeout_s", connect_timeout_s, "s", 3600.0)
        check_positive("keepalive_s", keepalive_s, "s", 65535.0)
        check_positive("flush_timeout_s", flush_timeout_s, "s", 3600.0)
        self.limits = limits or IntakeLimits()
        self._commander = commander
        self._connect_timeout_s = connect_timeout_s
        self._flush_timeout_s = flush_timeout_s
        self._offline = Retained(self.topics.status, status_payload(vehicle_id, False))
        self._topic_of = {k: self.topics.topic(k) for k in TELEMETRY_KINDS}
        self.link = MqttLink(
            self.broker,
            client_id=f"quadinv-{prefix.replace('/', '-')}-{vehicle_id}",
            latest={self._topic_of[k]: (rates[k], _RETAINED_KINDS[k]) for k in TELEMETRY_KINDS},
            subscriptions=(self.topics.cmd, self.topics.cmd + "/+"),
            on_message=self._on_message,
            online=Retained(self.topics.status, status_payload(vehicle_id, True)),
            will=self._offline,
            stamp=self._stamp,
            keepalive_s=keepalive_s,
            backoff=backoff,
        )
        self.gate = Gate(self.limits)
        self.ledger = AckLedger()
        self.acks_sent = 0
        self.commands_applied = 0
        self.busy = 0
        self.ended = 0
        self.acks_undelivered = 0
        self._warn = _Throttled()
        self._thread: LoopThread | None = None
        self._owner: asyncio.AbstractEventLoop | None = None
        self._queue: asyncio.Queue[ParsedCommand] | None = None
        """Validated commands waiting for the flight (the thread's loop)."""
        self._in_flight: ParsedCommand | None = None
        self._closing = False
        self._runner: asyncio.Task[None] | None = None
        """The link and the command server, in the thread's loop."""
        self._server: asyncio.Task[None] | None = None

    # --- TelemetrySink (the flight's thread) ------------------------------------------

    def publish(self, kind: TopicKind, payload: Mapping[str, Any]) -> None:
        """Hand over the newest payload of ``kind``; returns at once, never raises."""
        topic = self._topic_of.get(kind)
        if topic is not None:
            self.link.put_latest(topic, payload)

    def _stamp(self, payload: Mapping[str, Any]) -> Mapping[str, Any]:
        return {**payload, "vehicle_id": self.vehicle_id, "sent_unix_s": round(time.time(), 3)}

    @property
    def queued_commands(self) -> int:
        """Validated commands waiting for the flight."""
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

    # --- lifecycle (the flight's loop) ------------------------------------------------

    async def __aenter__(self) -> MqttAdapter:
        self._owner = asyncio.get_running_loop()
        self._thread = LoopThread(f"mqtt-{self.vehicle_id}")
        self._thread.start()
        try:
            await self._thread.call(self._start())
        except BaseException:
            await self._stop_thread()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self._stop_thread()

    async def _stop_thread(self) -> None:
        thread = self._thread
        if thread is None:
            return
        self._thread = None
        try:
            if thread.is_alive:
                await thread.call(self._shutdown())
        finally:
            await thread.stop()

    # --- the thread's loop ------------------------------------------------------------

    async def _start(self) -> None:
        self._queue = asyncio.Queue(maxsize=self.limits.queue_into_flight)
        self._runner = asyncio.create_task(self._run(), name=f"mqtt-adapter-{self.vehicle_id}")
        await self.link.wait_connected(self._connect_timeout_s)

    async def _run(self) -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self.link.run(), name="mqtt-link")
            self._server = tg.create_task(self._serve_commands(), name="mqtt-commands")

    async def _shutdown(self) -> None:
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
        assert self._owner is not None
        try:
            result = await asyncio.wrap_future(asyncio.run_coroutine_threadsafe(
                self._submit(parsed), self._owner))
        except RuntimeError as exc:  # the flight's loop is closed
            result = CommandResult(False, f"{ENDED} ({exc})")
        if result.accepted:
            self.commands_applied += 1
        ack = ack_payload(parsed.command_id, result.accepted,
                          result.reason if result.reason or result.accepted else "refused")
        self.ledger.record(parsed.command_id, parsed.fingerprint, ack)
        log.info("mqtt %s: command %r %s %s", self.vehicle_id, parsed.command_id, ack["status"],
                 ack["reason"])
        return ack

    # --- the flight's loop --------------------------------------------------------------

    async def _submit(self, parsed: ParsedCommand) -> CommandResult:
        try:
            result = await self._commander.submit(parsed.command)
            if not isinstance(result, CommandResult):
                raise TypeError(f"submit returned {type(result).__name__}, not CommandResult")
        except Exception as exc:
            log.exception("mqtt %s: commander failed on %r", self.vehicle_id, parsed.command)
            result = CommandResult(False, f"internal error in the flight: {exc}")
        return result
