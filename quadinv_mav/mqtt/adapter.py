"""The flight's MQTT adapter: telemetry out, validated commands in, acks back (docs/MQTT.md).

``MqttAdapter`` is an async context manager and a ``TelemetrySink``. The broker client and
the command intake (:class:`~quadinv_mav.mqtt.core.AdapterCore`: limits before parsing,
parsing and validation, the bounded queue into the flight, acks) run outside the flight's
event loop, so the broker can never delay the control loop:

* ``isolation="process"`` (the default, what ``fly --mqtt`` uses): in a process of its own
  (``quadinv_mav.mqtt.worker``), which shares neither the CPU time nor the interpreter lock
  of the flight; the two talk over a pipe (``pipe`` frames).
* ``isolation="thread"``: in a thread of the flight's process with its own event loop
  (``loop_thread``): the flight's loop does no MQTT work, but a busy intake holds the
  interpreter lock the flight needs (docs/MQTT.md, "Isolation", has the figures). For tests
  that drive the link from inside the process (a gated reconnect backoff).

``publish(kind, payload)`` returns at once (a pipe write of the pickled payload, or a slot
store). A validated command is handed to the flight one at a time, in arrival order:
``commander.submit`` runs in the flight's loop and decides. Every command gets one ack; on
exit the acks still queued are flushed for at most ``flush_timeout_s``, and ``summary()``
counts those left undelivered.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import sys
from collections.abc import Mapping
from typing import Any, Literal

from quadinv_mav.config.spec import ConfigError
from quadinv_mav.mqtt.backoff import Backoff
from quadinv_mav.mqtt.commands import ParsedCommand
from quadinv_mav.mqtt.connection import LinkStats, MqttConnectError
from quadinv_mav.mqtt.core import ENDED, AdapterCore, CoreSettings, MqttSummary
from quadinv_mav.mqtt.intake import IntakeLimits
from quadinv_mav.mqtt.loop_thread import LoopThread
from quadinv_mav.mqtt.pipe import PipeClosed, frame, read_frame
from quadinv_mav.mqtt.settings import TlsOptions, check_positive, parse_broker_url
from quadinv_mav.mqtt.topics import DEFAULT_PREFIX, VehicleTopics
from quadinv_mav.offboard.interfaces import Command, CommandResult, TopicKind, VehicleCommander

log = logging.getLogger(__name__)

MAX_QUEUED_COMMANDS = IntakeLimits().queue_into_flight
DEFAULT_RATES_HZ = {"state": 10.0, "control": 10.0, "stats": 1.0}
PIPE_BACKLOG_BYTES = 4 << 20
"""Telemetry is dropped (counted) while this much is waiting in the pipe to the MQTT process
(it is stuck): the flight never waits for it."""
START_TIMEOUT_S = 20.0
"""Time for the MQTT process to start (Python, imports), on top of connect_timeout_s."""

Isolation = Literal["process", "thread"]


class _Flag:
    """``is_set()`` of the MQTT process's connection, as last reported."""

    def __init__(self) -> None:
        self.value = False

    def is_set(self) -> bool:
        return self.value


class LinkView:
    """The MQTT process's link as last reported (``stats``, ``connected``, ``slot_counts``,
    ``outbox_size``): what an in-process ``MqttLink`` offers to read."""

    def __init__(self) -> None:
        self.stats = LinkStats()
        self.connected = _Flag()
        self.slot_counts: dict[str, dict[str, int]] = {}
        self.outbox_size = 0


class MqttAdapter:
    """Telemetry publisher and command intake of one vehicle.

    Rates in Hz (wall clock); ``connect_timeout_s`` bounds the wait for the first connection
    on entry (MqttConnectError after it); later outages are ridden out by reconnecting.
    ``prefix`` and the rates not given (None) come from the URL's query (``?prefix=lab&
    state_hz=20``), else the defaults: ``quadinv``, state 10 Hz, control 10 Hz, stats 1 Hz.
    ``limits``: what the intake takes in (sizes, rates, queue); ``flush_timeout_s``: how long
    the exit waits for the broker to take the acks still queued. Enter it from the event
    loop that runs ``commander`` (the flight's).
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
        isolation: Isolation = "process",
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
        if isolation not in ("process", "thread"):
            raise ValueError(f"isolation: {isolation!r} is not 'process' or 'thread'")
        self.isolation = isolation
        self.limits = limits or IntakeLimits()
        self._settings = CoreSettings(
            broker=self.broker, vehicle_id=vehicle_id, prefix=prefix, rates_hz=rates,
            limits=self.limits, connect_timeout_s=connect_timeout_s, keepalive_s=keepalive_s,
            flush_timeout_s=flush_timeout_s, backoff=backoff)
        self._commander = commander
        self._owner: asyncio.AbstractEventLoop | None = None
        # thread: the core itself (its link is real); process: what the process reports
        self._core: AdapterCore | None = None
        self._view = LinkView()
        self._status: dict[str, Any] = {}
        if isolation == "thread":
            self._core = AdapterCore(self._settings, self._submit_from_thread)
        elif self.broker.tls is not None:
            self.broker.tls.context()  # a bad certificate file is an error here, not later
        self._thread: LoopThread | None = None
        self._proc: asyncio.subprocess.Process | None = None
        self._reader_task: asyncio.Task[None] | None = None
        self._started: asyncio.Future[None] | None = None
        self._bye: asyncio.Future[dict[str, Any]] | None = None
        self._submits: set[asyncio.Task[None]] = set()
        self._latest: dict[str, Mapping[str, Any]] = {}
        self._send_scheduled = False
        self.telemetry_dropped = 0
        """Process isolation: payloads not handed over (the pipe backed up, or not picklable)."""

    # --- what the flight and its tools read --------------------------------------------

    @property
    def link(self) -> Any:
        """The link (thread) or its last reported view (process): ``stats``,
        ``connected.is_set()``, ``slot_counts``, ``outbox_size``."""
        return self._core.link if self._core is not None else self._view

    @property
    def acks_sent(self) -> int:
        return self._core.acks_sent if self._core is not None \
            else int(self._status.get("acks_sent", 0))

    @property
    def commands_applied(self) -> int:
        return self._core.commands_applied if self._core is not None \
            else int(self._status.get("commands_applied", 0))

    @property
    def queued_commands(self) -> int:
        """Validated commands waiting for the flight."""
        return self._core.queued_commands if self._core is not None \
            else int(self._status.get("queued_commands", 0))

    def summary(self) -> MqttSummary:
        """Counts of commands and acks (final once the adapter has exited)."""
        if self._core is not None:
            return self._core.summary()
        s = self._status.get("summary")
        if isinstance(s, MqttSummary):
            return s
        return MqttSummary(0, 0, 0, 0, 0, {})

    # --- TelemetrySink (the flight's loop) ----------------------------------------------

    def publish(self, kind: TopicKind, payload: Mapping[str, Any]) -> None:
        """Hand over the newest payload of ``kind``; returns at once, never raises.

        Process isolation: a slot store here too; the newest payload of each kind goes down
        the pipe once per turn of the flight's loop (``_send_latest``), so the pipe carries
        at most what the flight offers (20 Hz a kind), never a backlog."""
        if self._core is not None:
            self._core.publish(kind, payload)
            return
        if self._proc is None or self._owner is None:
            return
        self._latest[kind] = payload
        if not self._send_scheduled:
            self._send_scheduled = True
            self._owner.call_soon(self._send_latest)

    def _send_latest(self) -> None:
        self._send_scheduled = False
        latest, self._latest = self._latest, {}
        proc = self._proc
        if proc is None or proc.stdin is None or proc.stdin.is_closing():
            return
        for kind, payload in latest.items():
            try:
                if proc.stdin.transport.get_write_buffer_size() > PIPE_BACKLOG_BYTES:
                    self.telemetry_dropped += 1  # the MQTT process is stuck
                    continue
                proc.stdin.write(frame(("publish", kind, dict(payload))))
            except Exception:  # not picklable, or the pipe just broke: never into the loop
                self.telemetry_dropped += 1

    # --- lifecycle ---------------------------------------------------------------------

    async def __aenter__(self) -> MqttAdapter:
        self._owner = asyncio.get_running_loop()
        if self._core is not None:
            self._thread = LoopThread(f"mqtt-{self.vehicle_id}")
            self._thread.start()
            try:
                await self._thread.call(self._core.start())
            except BaseException:
                await self._stop_thread()
                raise
            return self
        try:
            await self._start_process()
        except BaseException:
            await self._stop_process()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._core is not None:
            await self._stop_thread()
        else:
            await self._stop_process()

    # --- thread isolation ----------------------------------------------------------------

    async def _submit_from_thread(self, parsed: ParsedCommand) -> CommandResult:
        """Called in the adapter's thread: the flight decides, in its own loop."""
        assert self._owner is not None
        return await asyncio.wrap_future(asyncio.run_coroutine_threadsafe(
            self._apply(parsed.command), self._owner))

    async def _stop_thread(self) -> None:
        thread, self._thread = self._thread, None
        if thread is None or self._core is None:
            return
        try:
            if thread.is_alive:
                await thread.call(self._core.shutdown())
        finally:
            await thread.stop()

    # --- process isolation ---------------------------------------------------------------

    async def _start_process(self) -> None:
        loop = asyncio.get_running_loop()
        self._started = loop.create_future()
        self._bye = loop.create_future()
        self._proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "quadinv_mav.mqtt.worker", stdin=asyncio.subprocess.PIPE,
            stdout=asyncio.subprocess.PIPE, limit=1 << 25)
        assert self._proc.stdin is not None
        level = logging.getLogger("quadinv_mav").getEffectiveLevel()
        self._proc.stdin.write(frame(("config", self._settings, level)))
        self._reader_task = asyncio.create_task(self._read_process(), name="mqtt-process-pipe")
        async with asyncio.timeout(self._settings.connect_timeout_s + START_TIMEOUT_S):
            await self._started

    async def _read_process(self) -> None:
        proc = self._proc
        assert proc is not None and proc.stdout is not None
        try:
            while True:
                msg = await read_frame(proc.stdout)
                self._dispatch(msg)
        except PipeClosed:
            pass
        finally:
            if self._started is not None and not self._started.done():
                self._started.set_exception(MqttConnectError(
                    f"the MQTT process for {self.vehicle_id} ended before it connected to "
                    f"{self.broker.describe()} (exit code {await proc.wait()})"))
            if self._bye is not None and not self._bye.done():
                self._bye.set_result({})

    def _dispatch(self, msg: tuple[Any, ...]) -> None:
        kind = msg[0]
        if kind == "status" or kind == "bye":
            self._take_status(msg[1])
            if kind == "bye" and self._bye is not None and not self._bye.done():
                self._bye.set_result(msg[1])
        elif kind == "submit":
            task = asyncio.create_task(self._answer(msg[1], msg[2]), name="mqtt-submit")
            self._submits.add(task)
            task.add_done_callback(self._submits.discard)
        elif kind == "log":
            logging.getLogger(str(msg[2])).log(int(msg[1]), "%s", msg[3])
        elif kind == "connected":
            if self._started is not None and not self._started.done():
                self._view.connected.value = True
                self._started.set_result(None)
        elif kind == "error" and self._started is not None and not self._started.done():
            err = MqttConnectError if msg[1] == "connect" else _config_error
            self._started.set_exception(err(str(msg[2])))

    def _take_status(self, status: dict[str, Any]) -> None:
        self._status = status
        v = self._view
        v.stats = LinkStats(**status["stats"])
        v.connected.value = bool(status["connected"])
        v.slot_counts = status["slot_counts"]
        v.outbox_size = int(status["outbox_size"])

    async def _answer(self, seq: int, command: Command) -> None:
        result = await self._apply(command)
        proc = self._proc
        if proc is not None and proc.stdin is not None and not proc.stdin.is_closing():
            proc.stdin.write(frame(("result", seq, result.accepted, result.reason)))

    async def _stop_process(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            if proc.returncode is None and proc.stdin is not None \
                    and not proc.stdin.is_closing():
                proc.stdin.write(frame(("shutdown",)))
                assert self._bye is not None
                try:
                    async with asyncio.timeout(self._settings.flush_timeout_s + 10.0):
                        await self._bye
                except TimeoutError:
                    log.error("mqtt %s: the MQTT process did not stop in time; killing it",
                              self.vehicle_id)
            if not (self._bye is not None and self._bye.done() and self._bye.result()):
                # no final count from the MQTT process (it died, or was killed): every
                # command it reported, whose ack it had not reported delivered, counts
                s = self.summary()
                self._status["summary"] = dataclasses.replace(s, acks_undelivered=max(
                    s.commands_received, s.acks_sent) - s.acks_delivered)
            if proc.stdin is not None:
                proc.stdin.close()
            try:
                async with asyncio.timeout(5.0):
                    await proc.wait()
            except TimeoutError:
                proc.kill()
                await proc.wait()
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
            if self._reader_task is not None:
                self._reader_task.cancel()
                await asyncio.gather(self._reader_task, return_exceptions=True)
            for task in list(self._submits):
                task.cancel()
            self._view.connected.value = False

    # --- the flight's loop ---------------------------------------------------------------

    async def _apply(self, command: Command) -> CommandResult:
        try:
            result = await self._commander.submit(command)
            if not isinstance(result, CommandResult):
                raise TypeError(f"submit returned {type(result).__name__}, not CommandResult")
        except Exception as exc:
            log.exception("mqtt %s: commander failed on %r", self.vehicle_id, command)
            result = CommandResult(False, f"internal error in the flight: {exc}")
        return result


def _config_error(message: str) -> Exception:
    return ConfigError(message)


__all__ = ["ENDED", "MAX_QUEUED_COMMANDS", "MqttAdapter", "MqttSummary"]
