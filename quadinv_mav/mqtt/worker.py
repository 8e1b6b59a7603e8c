"""The MQTT process of a flight: ``python -m quadinv_mav.mqtt.worker`` (started by MqttAdapter).

It runs an :class:`~quadinv_mav.mqtt.core.AdapterCore` in its own event loop, in its own
process, so nothing the broker sends (and nothing the intake does with it) can take the
flight's CPU time or its interpreter lock. It talks to the flight over its stdin and stdout
(``pipe`` frames; its stdout is that pipe alone, stray output goes to stderr):

* flight -> here: ``("config", CoreSettings, log_level)`` first, then ``("publish", kind,
  payload)``, ``("result", seq, accepted, reason)`` (the flight's answer to a submit) and
  ``("shutdown",)``;
* here -> flight: ``("connected",)`` or ``("error", kind, message)``, ``("submit", seq,
  command)``, ``("status", dict)`` (link statistics and counts, at most every 50 ms when they
  change), ``("log", levelno, logger, message)`` (records at the flight's level), and last
  ``("bye", dict)``.

The process runs at nice +5 (the flight's never waits for it), ignores SIGINT (a Ctrl-C meant
for the flight), and ends when told to or when
its stdin closes (the flight's process is gone): it then answers what was pending, flushes
its acks for at most the configured time and says offline.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import sys
import time
from typing import Any

from quadinv_mav.errors import QuadinvError
from quadinv_mav.mqtt.commands import ParsedCommand
from quadinv_mav.mqtt.connection import MqttConnectError
from quadinv_mav.mqtt.core import AdapterCore, CoreSettings
from quadinv_mav.mqtt.intake import TokenBucket
from quadinv_mav.mqtt.pipe import PipeClosed, frame, read_frame
from quadinv_mav.offboard.interfaces import CommandResult

log = logging.getLogger(__name__)

STATUS_PERIOD_S = 0.05
NICE = 5
LOG_RATE_HZ = 20.0
LOG_BURST = 100


def status_of(core: AdapterCore) -> dict[str, Any]:
    link = core.link
    return {"stats": dict(link.stats.__dict__), "connected": link.connected.is_set(),
            "slot_counts": link.slot_counts, "outbox_size": link.outbox_size,
            "queued_commands": core.queued_commands, "acks_sent": core.acks_sent,
            "commands_applied": core.commands_applied, "summary": core.summary()}


class _Forward(logging.Handler):
    """Log records to the flight's process, which logs them under the same logger name; at
    most LOG_RATE_HZ a second (a flood logged at INFO must not become work for the flight's
    loop): the records over it are counted and said in the next one that goes."""

    def __init__(self, send: Any, level: int) -> None:
        super().__init__(level)
        self._send = send
        self._bucket = TokenBucket(LOG_RATE_HZ, LOG_BURST, time.monotonic())
        self.suppressed = 0

    def emit(self, record: logging.LogRecord) -> None:
        if not self._bucket.take(time.monotonic()):
            self.suppressed += 1
            return
        try:
            msg = record.getMessage()
            if self.suppressed:
                msg += f" [{self.suppressed} MQTT log records suppressed before this one]"
                self.suppressed = 0
            if record.exc_info:
                msg += "\n" + logging.Formatter().formatException(record.exc_info)
            self._send(("log", record.levelno, record.name, msg))
        except Exception:  # a log line must never take the process down
            self.handleError(record)


class Worker:
    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._reader = reader
        self._writer = writer
        self._pending: dict[int, asyncio.Future[CommandResult]] = {}
        self._seq = 0
        self.core: AdapterCore | None = None

    def send(self, message: tuple[Any, ...]) -> None:
        if not self._writer.is_closing():
            self._writer.write(frame(message))

    async def submit(self, parsed: ParsedCommand) -> CommandResult:
        self._seq += 1
        fut: asyncio.Future[CommandResult] = asyncio.get_running_loop().create_future()
        self._pending[self._seq] = fut
        try:
            self.send(("submit", self._seq, parsed.command))
            return await fut
        finally:
            self._pending.pop(self._seq, None)

    async def run(self) -> None:
        first = await read_frame(self._reader)
        if first[0] != "config":
            raise PipeClosed(f"expected the config first, got {first[0]!r}")
        settings: CoreSettings = first[1]
        logging.getLogger().addHandler(_Forward(self.send, first[2]))
        logging.getLogger().setLevel(first[2])
        try:
            self.core = core = AdapterCore(settings, self.submit)
        except QuadinvError as exc:
            self.send(("error", "config", str(exc)))
            return
        try:
            await core.start()
        except QuadinvError as exc:
            self.send(("error", "connect" if isinstance(exc, MqttConnectError) else "config",
                       str(exc)))
            await core.shutdown()
            return
        self.send(("status", status_of(core)))
        self.send(("connected",))
        status = asyncio.create_task(self._push_status(core), name="mqtt-worker-status")
        try:
            await self._serve(core)
        finally:
            status.cancel()
            await core.shutdown()
            for fut in self._pending.values():
                if not fut.done():
                    fut.cancel()
            self.send(("bye", status_of(core)))
            with contextlib.suppress(ConnectionError):
                await self._writer.drain()

    async def _serve(self, core: AdapterCore) -> None:
        while True:
            try:
                msg = await read_frame(self._reader)
            except PipeClosed:
                log.warning("mqtt %s: the flight's process closed the pipe; stopping",
                            core.vehicle_id)
                return
            kind = msg[0]
            if kind == "publish":
                core.publish(msg[1], msg[2])
            elif kind == "result":
                fut = self._pending.get(msg[1])
                if fut is not None and not fut.done():
                    fut.set_result(CommandResult(bool(msg[2]), str(msg[3])))
            elif kind == "shutdown":
                return

    async def _push_status(self, core: AdapterCore) -> None:
        last: dict[str, Any] | None = None
        while True:
            await asyncio.sleep(STATUS_PERIOD_S)
            now = status_of(core)
            if now != last:
                self.send(("status", now))
                last = now


async def _main() -> int:
    loop = asyncio.get_running_loop()
    # The pipe to the flight is a private copy of fd 1; fd 1 itself becomes stderr, so a
    # stray print (ours or a library's) cannot corrupt the frames.
    out_fd = os.dup(1)
    os.dup2(2, 1)
    reader = asyncio.StreamReader(limit=1 << 25)
    await loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(reader), sys.stdin)
    transport, protocol = await loop.connect_write_pipe(
        asyncio.streams.FlowControlMixin, os.fdopen(out_fd, "wb", buffering=0))
    writer = asyncio.StreamWriter(transport, protocol, reader, loop)
    try:
        await Worker(reader, writer).run()
    except PipeClosed:
        return 1
    finally:
        writer.close()
    return 0


def main() -> int:
    # Ctrl-C in a terminal reaches the whole process group: the flight decides what it means
    # (the first one lands), and ends this process over the pipe when it is done with it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(OSError):
        os.nice(NICE)
    return asyncio.run(_main())


if __name__ == "__main__":
    raise SystemExit(main())
