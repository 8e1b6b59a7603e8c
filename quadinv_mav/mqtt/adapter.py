"""The flight's MQTT adapter: telemetry out, validated commands in, acks back (docs/MQTT.md).

``MqttAdapter`` is an async context manager and a ``TelemetrySink``. ``publish(kind, payload)``
only stores the newest payload; the link's publisher sends ``state``, ``control`` and
``stats`` at their own rates (``state`` and ``stats`` retained), so the control loop never
waits on MQTT. Commands arrive on ``<prefix>/<vehicle>/cmd`` (QoS 1), are handled one at a
time in arrival order: parsed and validated here, then ``commander.submit`` (limits,
geofence) decides; the answer goes to ``<prefix>/<vehicle>/ack`` (QoS 1, kept in an outbox
until the broker has it). A redelivered id gets its first ack again and is never re-applied.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Mapping
from typing import Any

import aiomqtt

from quadinv_mav.mqtt.backoff import Backoff
from quadinv_mav.mqtt.commands import CommandId, CommandRejected, parse_command
from quadinv_mav.mqtt.connection import MqttLink, Retained, cancel_and_wait
from quadinv_mav.mqtt.jsonio import encode_json
from quadinv_mav.mqtt.ledger import AckLedger
from quadinv_mav.mqtt.settings import TlsOptions, check_positive, parse_broker_url
from quadinv_mav.mqtt.topics import DEFAULT_PREFIX, TELEMETRY_KINDS, VehicleTopics
from quadinv_mav.offboard.interfaces import CommandResult, TopicKind, VehicleCommander

log = logging.getLogger(__name__)

_RETAINED_KINDS = {"state": True, "control": False, "stats": True}
MAX_QUEUED_COMMANDS = 256
DEFAULT_RATES_HZ = {"state": 10.0, "control": 10.0, "stats": 1.0}


def status_payload(vehicle_id: str, online: bool) -> bytes:
    return encode_json({"vehicle_id": vehicle_id, "status": "online" if online else "offline",
                        "time_unix_s": round(time.time(), 3)})


def ack_payload(command_id: CommandId | None, accepted: bool, reason: str) -> dict[str, Any]:
    return {"id": command_id, "status": "accepted" if accepted else "rejected", "reason": reason}


class MqttAdapter:
    """Telemetry publisher and command intake of one vehicle.

    Rates in Hz (wall clock); ``connect_timeout_s`` bounds the wait for the first connection
    on entry (MqttConnectError after it); later outages are ridden out by reconnecting.
    ``prefix`` and the rates not given (None) come from the URL's query (``?prefix=lab&
    state_hz=20``), else the defaults: ``quadinv``, state 10 Hz, control 10 Hz, stats 1 Hz.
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
        self._commander = commander
        self._connect_timeout_s = connect_timeout_s
        self._offline = Retained(self.topics.status, status_payload(vehicle_id, False))
        self._topic_of = {k: self.topics.topic(k) for k in TELEMETRY_KINDS}
        self.link = MqttLink(
            self.broker,
            client_id=f"quadinv-{prefix.replace('/', '-')}-{vehicle_id}",
            latest={self._topic_of[k]: (rates[k], _RETAINED_KINDS[k]) for k in TELEMETRY_KINDS},
            subscriptions=(self.topics.cmd,),
            on_message=self._on_message,
            online=Retained(self.topics.status, status_payload(vehicle_id, True)),
            will=self._offline,
            stamp=self._stamp,
            keepalive_s=keepalive_s,
            backoff=backoff,
        )
        self._inbox: asyncio.Queue[bytes] = asyncio.Queue(maxsize=MAX_QUEUED_COMMANDS)
        self.ledger = AckLedger()
        self.acks_sent = 0
        self.commands_applied = 0
        self._runner: asyncio.Task[None] | None = None

    # --- TelemetrySink ----------------------------------------------------------------

    def publish(self, kind: TopicKind, payload: Mapping[str, Any]) -> None:
        """Hand over the newest payload of ``kind``; returns at once, never raises."""
        topic = self._topic_of.get(kind)
        if topic is not None:
            self.link.put_latest(topic, payload)

    def _stamp(self, payload: Mapping[str, Any]) -> Mapping[str, Any]:
        return {**payload, "vehicle_id": self.vehicle_id, "sent_unix_s": round(time.time(), 3)}

    # --- lifecycle --------------------------------------------------------------------

    async def __aenter__(self) -> MqttAdapter:
        self._runner = asyncio.create_task(self._run(), name=f"mqtt-adapter-{self.vehicle_id}")
        try:
            await self.link.wait_connected(self._connect_timeout_s)
        except BaseException:
            await self._stop()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        # Commands taken from the broker but not handled yet are answered, not dropped.
        while not self._inbox.empty():
            self._inbox.get_nowait()
            self.link.enqueue(self.topics.ack, encode_json(ack_payload(
                None, False, "not applied: the flight has ended")))
        await self.link.flush(timeout_s=2.0)
        await self.link.say_goodbye(self._offline)
        await self._stop()

    async def _stop(self) -> None:
        if self._runner is not None:
            runner, self._runner = self._runner, None
            await self.link.stop()
            await cancel_and_wait(runner)  # lets our own cancellation through
            if not runner.cancelled() and runner.exception() is not None:
                log.error("mqtt %s: adapter stopped with an error", self.vehicle_id,
                          exc_info=runner.exception())

    async def _run(self) -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self.link.run(), name="mqtt-link")
            tg.create_task(self._serve_commands(), name="mqtt-commands")

    # --- commands ---------------------------------------------------------------------

    def _on_message(self, message: aiomqtt.Message) -> None:
        if message.retain:
            # A retained command would be replayed to every future flight at subscribe time.
            log.warning("mqtt %s: ignoring a retained command (publish commands with "
                        "retain=false)", self.vehicle_id)
            self.link.enqueue(self.topics.ack, encode_json(ack_payload(
                None, False, "retained commands are ignored: publish with retain=false")))
            return
        payload = message.payload
        if isinstance(payload, bytes | bytearray):
            raw = bytes(payload)
        elif isinstance(payload, str):
            raw = payload.encode()
        else:  # paho gives bytes; anything else is treated as an empty payload
            raw = b""
        try:
            self._inbox.put_nowait(raw)
        except asyncio.QueueFull:
            log.warning("mqtt %s: command queue full, rejecting a command", self.vehicle_id)
            self.link.enqueue(self.topics.ack, encode_json(ack_payload(
                None, False, f"busy: {MAX_QUEUED_COMMANDS} commands already waiting")))

    async def _serve_commands(self) -> None:
        while True:
            raw = await self._inbox.get()
            ack = await self.handle_command(raw)
            self.link.enqueue(self.topics.ack, encode_json(ack))
            self.acks_sent += 1

    async def handle_command(self, raw: bytes) -> Mapping[str, Any]:
        """Validate and submit one command payload; the ack to send (never raises)."""
        try:
            return await self._handle(raw)
        except Exception as exc:
            log.exception("mqtt %s: command handling failed", self.vehicle_id)
            return ack_payload(None, False, f"internal error: {exc}")

    async def _handle(self, raw: bytes) -> Mapping[str, Any]:
        try:
            parsed = parse_command(raw)
        except CommandRejected as rej:
            # A bad payload changes nothing, so it is not remembered (a corrected payload may
            # reuse its id), but an id that already has an outcome keeps it.
            seen_rej = None if rej.command_id is None else self.ledger.lookup(rej.command_id)
            if seen_rej is not None:
                log.warning("mqtt %s: id %r reused by an invalid command; repeating its first "
                            "ack", self.vehicle_id, rej.command_id)
                return seen_rej[1]
            log.info("mqtt %s: command %r rejected: %s", self.vehicle_id, rej.command_id,
                     rej.reason)
            return ack_payload(rej.command_id, False, rej.reason)
        seen = self.ledger.lookup(parsed.command_id)
        if seen is not None:
            fingerprint, ack = seen
            if fingerprint != parsed.fingerprint:
                log.warning("mqtt %s: id %r reused with a different command; not applied, "
                            "repeating its first ack", self.vehicle_id, parsed.command_id)
            return ack
        try:
            result = await self._commander.submit(parsed.command)
            if not isinstance(result, CommandResult):
                raise TypeError(f"submit returned {type(result).__name__}, not CommandResult")
        except Exception as exc:
            log.exception("mqtt %s: commander failed on %r", self.vehicle_id, parsed.command)
            result = CommandResult(False, f"internal error in the flight: {exc}")
        if result.accepted:
            self.commands_applied += 1
        ack = ack_payload(parsed.command_id, result.accepted,
                          result.reason if result.reason or result.accepted else "refused")
        self.ledger.record(parsed.command_id, parsed.fingerprint, ack)
        log.info("mqtt %s: command %r %s %s", self.vehicle_id, parsed.command_id, ack["status"],
                 ack["reason"])
        return ack
