"""One broker connection that survives broker outages: the base of every MQTT part here.

:class:`MqttLink` runs a reconnect loop (jittered exponential backoff) around one reused
``aiomqtt.Client`` (MQTT 5, persistent session): on each connect it (re)subscribes, publishes
its retained ``online`` status, and runs three named tasks: receive (hands each message to the
owner's callback), telemetry (drains :class:`LatestSlots` at their rates, QoS 0) and outbox
(QoS 1 messages, removed only once the broker acknowledged them, so they survive an outage).
The owner never waits on the broker: ``put_latest`` and ``enqueue`` return at once.
``put_latest`` may be called from another thread than the link's (the flight's, when the link
runs in the adapter's own thread); everything else belongs to the link's event loop.
The outbox keeps up to ``OUTBOX_WINDOW`` QoS 1 messages in flight at once (one broker round
trip per window, not per message), in order.

Sessions: the first connection of a link starts clean (a previous process's queued commands
must not reach this flight); later reconnects resume the session, so commands sent to a
persistent broker while the link was away are delivered when it is back.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import math
import socket
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import aiomqtt
from paho.mqtt.packettypes import PacketTypes
from paho.mqtt.properties import Properties

from quadinv_mav.errors import QuadinvError
from quadinv_mav.mqtt.backoff import Backoff
from quadinv_mav.mqtt.jsonio import encode_json
from quadinv_mav.mqtt.settings import BrokerSettings
from quadinv_mav.mqtt.slots import LatestSlots

log = logging.getLogger(__name__)

PUBLISH_TIMEOUT_S = 5.0
OUTBOX_WINDOW = 64
"""QoS 1 messages of the outbox in flight at once (paho sends them in order)."""
STABLE_CONNECTION_S = 5.0
"""A connection that lasted this long resets the reconnect backoff."""


async def cancel_and_wait(*tasks: asyncio.Task[Any], retry_s: float = 0.2) -> None:
    """Cancel ``tasks`` and wait for them to end, cancelling again those that run on.

    On Python 3.11, ``asyncio.wait_for`` (which aiomqtt uses to connect, publish and
    disconnect) can swallow a cancellation that lands as its future completes
    (python/cpython#86296, fixed in 3.12): the task then carries on (a link reconnects instead
    of stopping) and a single cancel-and-await hangs for good. ``asyncio.wait`` never absorbs
    our own cancellation.
    """
    pending = {t for t in tasks if not t.done()}
    while pending:
        for t in pending:
            t.cancel()
        _, pending = await asyncio.wait(pending, timeout=retry_s)


class MqttConnectError(QuadinvError):
    """The broker cannot be reached (or refuses us) when a link is first opened."""


class _PahoErrors(logging.Filter):
    """Keeps paho's last error log line: some failures (a TLS alert such as "certificate
    required") are only logged by paho, and the connect then just times out."""

    def __init__(self) -> None:
        super().__init__()
        self.last = ""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno >= logging.ERROR:
            self.last = record.getMessage()
        return True

    def take(self) -> str:
        last, self.last = self.last, ""
        return last


@dataclass(frozen=True)
class Retained:
    """A retained QoS 1 message: the online status, and the will (offline status)."""

    topic: str
    payload: bytes


@dataclass
class _Outgoing:
    topic: str
    payload: bytes
    retain: bool
    done: asyncio.Event = field(default_factory=asyncio.Event)


@dataclass
class LinkStats:
    connects: int = 0
    disconnects: int = 0
    published: int = 0
    publish_errors: int = 0
    encode_errors: int = 0
    received: int = 0
    delivered: int = 0
    """Outbox messages the broker acknowledged (PUBACK)."""
    last_error: str = ""


class MqttLink:
    """A self-healing broker connection with latest-value telemetry and a reliable outbox.

    ``latest`` maps a topic to ``(rate_hz, retain)``; ``subscriptions`` are QoS 1 topic
    filters whose messages go to ``on_message`` (called in the event loop, must not block).
    ``persistent=False`` (observers such as the monitor): no session kept across connects.
    """

    def __init__(
        self,
        broker: BrokerSettings,
        *,
        client_id: str,
        latest: Mapping[str, tuple[float, bool]] | None = None,
        subscriptions: Sequence[str] = (),
        on_message: Callable[[aiomqtt.Message], None] | None = None,
        online: Retained | None = None,
        will: Retained | None = None,
        stamp: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None,
        keepalive_s: int = 10,
        session_expiry_s: int = 600,
        persistent: bool = True,
        backoff: Backoff | None = None,
    ) -> None:
        latest = dict(latest or {})
        self.broker = broker
        # Built once, here: a missing or bad certificate file is a ConfigError at start-up,
        # not a link that silently never connects.
        self._tls_context = broker.tls.context() if broker.tls else None
        self.client_id = client_id
        self._slots = LatestSlots({t: hz for t, (hz, _) in latest.items()},
                                  {t: r for t, (_, r) in latest.items()})
        self._subscriptions = tuple(subscriptions)
        self._on_message = on_message
        self._online = online
        self._will = will
        self._stamp = stamp
        self._keepalive_s = keepalive_s
        self._session_expiry_s = session_expiry_s if persistent else 0
        self._persistent = persistent
        self._backoff = backoff or Backoff()
        self._outbox: deque[_Outgoing] = deque()
        self._outbox_wake = asyncio.Event()
        self.connected = asyncio.Event()
        self.stats = LinkStats()
        self._client: aiomqtt.Client | None = None
        self._connected_at_s = -math.inf
        self._short_lived = 0
        self._tasks: set[asyncio.Task[Any]] = set()
        """Every task running this link's code (run and its per-connection tasks): stop()
        cancels each of them directly, since a parent's cancel is not repeated to children."""
        self._closing = False
        self._paho_log = logging.getLogger(f"{__name__}.paho.{client_id}")
        self._paho_errors = _PahoErrors()
        self._paho_log.addFilter(self._paho_errors)

    # --- the owner's side: never blocks ---------------------------------------------------

    def put_latest(self, topic: str, payload: Mapping[str, Any]) -> None:
        """Offer the newest value for a telemetry topic (sent at that topic's rate)."""
        self._slots.put(topic, payload)

    def enqueue(self, topic: str, payload: bytes, *, retain: bool = False) -> asyncio.Event:
        """Queue a QoS 1 message; the returned event is set once the broker acknowledged it.
        Call from the link's event loop."""
        item = _Outgoing(topic, payload, retain)
        self._outbox.append(item)
        self._outbox_wake.set()
        return item.done

    @property
    def outbox_size(self) -> int:
        """Messages queued and not yet acknowledged by the broker."""
        return len(self._outbox)

    @property
    def slot_counts(self) -> dict[str, dict[str, int]]:
        return self._slots.counts()

    # --- the connection loop --------------------------------------------------------------

    def _make_client(self, *, clean_start: bool, session_expiry_s: int) -> aiomqtt.Client:
        props = Properties(PacketTypes.CONNECT)
        props.SessionExpiryInterval = session_expiry_s
        b = self.broker
        will = None
        if self._will is not None and (session_expiry_s > 0 or not self._persistent):
            will = aiomqtt.Will(self._will.topic, self._will.payload, qos=1, retain=True)
        client = aiomqtt.Client(
            b.host, b.port, username=b.username, password=b.password,
            identifier=self.client_id, protocol=aiomqtt.ProtocolVersion.V5,
            clean_start=clean_start, properties=props, will=will,
            tls_context=self._tls_context,
            keepalive=self._keepalive_s, timeout=PUBLISH_TIMEOUT_S,
            logger=self._paho_log,
            # Small QoS 1 packets back to back (PUBACK, then the ack) otherwise wait for the
            # broker's delayed TCP ACK (Nagle): 40-90 ms per command instead of ~1 ms.
            socket_options=((socket.IPPROTO_TCP, socket.TCP_NODELAY, 1),),
        )
        # the outbox keeps a window of QoS 1 publishes pending on purpose
        client.pending_calls_threshold = OUTBOX_WINDOW + 8
        return client

    async def run(self) -> None:
        """Connect, serve, reconnect after any broker failure; returns only when cancelled."""
        # One client for the whole life of the link, always resuming its session: its
        # incoming queue (messages the broker already delivered) survives a reconnect.
        # Stale sessions of an earlier process are cleared once by a throwaway clean connect.
        self._track(asyncio.current_task())
        loop = asyncio.get_running_loop()
        wake = self._slots.wake.set

        def notify() -> None:
            with contextlib.suppress(RuntimeError):  # the link's loop closed: none to wake
                loop.call_soon_threadsafe(wake)

        self._slots.notify = notify
        client = self._make_client(clean_start=not self._persistent,
                                   session_expiry_s=self._session_expiry_s)
        session_cleared = not self._persistent
        while not self._closing:
            try:
                if not session_cleared:
                    async with self._make_client(clean_start=True, session_expiry_s=0):
                        pass
                    session_cleared = True
                async with client:
                    await self._serve(client)
            except* (aiomqtt.MqttError, OSError) as group:
                first = group.exceptions[0]
                cause = f" ({first.__cause__})" if first.__cause__ is not None else ""
                paho = self._paho_errors.take()
                self.stats.last_error = (str(first) or type(first).__name__) + cause \
                    + (f"; {paho}" if paho else "")
            except* Exception as group:  # a bug here must not take the flight down
                self.stats.last_error = f"internal error: {group.exceptions[0]!r}"
                log.error("mqtt: link failed, restarting it", exc_info=group.exceptions[0])
            if self.connected.is_set():
                self.connected.clear()
                self.stats.disconnects += 1
                log.warning("mqtt %s: connection lost (%s); reconnecting",
                            self.broker.describe(), self.stats.last_error)
                # Only a connection that lasted resets the backoff: one dropped at once (e.g.
                # two processes with the same client id taking the session from each other)
                # must not turn into a reconnect storm.
                if time.monotonic() - self._connected_at_s >= STABLE_CONNECTION_S:
                    self._backoff.reset()
                    self._short_lived = 0
                else:
                    self._short_lived += 1
                    if self._short_lived == 3:
                        log.error("mqtt %s: the connection keeps dropping right after it is "
                                  "made; is another process connected as %s (the same "
                                  "vehicle id)?", self.broker.describe(), self.client_id)
            if self._closing:
                return
            delay = self._backoff.next_delay_s()
            log.info("mqtt %s: not connected (%s); retry in %.2f s",
                     self.broker.describe(), self.stats.last_error, delay)
            await self._backoff.sleep(delay)

    async def _serve(self, client: aiomqtt.Client) -> None:
        self._client = client
        for topic in self._subscriptions:
            codes = await client.subscribe(topic, qos=1)
            failed = [c for c in (codes or ()) if getattr(c, "is_failure", False)]
            if failed:  # e.g. an ACL: the link works, but this topic will stay silent
                self.stats.last_error = f"subscribe {topic} refused: {failed[0]}"
                log.error("mqtt %s: broker refused the subscription to %s (%s)",
                          self.broker.describe(), topic, failed[0])
        if self._online is not None:
            await client.publish(self._online.topic, self._online.payload, qos=1, retain=True)
        self._connected_at_s = time.monotonic()
        self.stats.connects += 1
        self._paho_errors.take()  # from before this connection
        self.connected.set()
        log.info("mqtt %s: connected as %s", self.broker.describe(), self.client_id)
        try:
            async with asyncio.TaskGroup() as tg:
                self._track(tg.create_task(self._receive(client), name="mqtt-receive"))
                self._track(tg.create_task(self._drain_latest(client), name="mqtt-telemetry"))
                self._track(tg.create_task(self._drain_outbox(client), name="mqtt-outbox"))
        finally:
            self._client = None

    def _track(self, task: asyncio.Task[Any] | None) -> None:
        if task is not None:
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def stop(self) -> None:
        """End :meth:`run` and its tasks, robustly (see :func:`cancel_and_wait`)."""
        self._closing = True
        await cancel_and_wait(*self._tasks)
        self._paho_log.removeFilter(self._paho_errors)

    async def _receive(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            self.stats.received += 1
            if self._on_message is not None:
                try:
                    self._on_message(message)
                except Exception:
                    log.exception("mqtt: message handler failed on %s", message.topic)

    async def _drain_latest(self, client: aiomqtt.Client) -> None:
        slots = self._slots
        while True:
            for topic, value, retain in slots.take_due(time.monotonic()):
                try:
                    data = encode_json(self._stamp(value) if self._stamp else value)
                except (TypeError, ValueError, KeyError) as exc:
                    self.stats.encode_errors += 1
                    n = self.stats.encode_errors
                    if n in (1, 10, 100) or n % 1000 == 0:  # a bad producer must not flood logs
                        log.warning("mqtt: dropping %s payload that is not JSON (%d so far): %s",
                                    topic, n, exc)
                    continue
                # no timeout: a slow socket is not a lost connection (keepalive tells that,
                # and the receive task then ends this connection)
                await client.publish(topic, data, qos=0, retain=retain, timeout=math.inf)
                self.stats.published += 1
            # Sleep until the next waiting value is due, or until a slot gets a new value.
            slots.wake.clear()
            delay = slots.delay_s(time.monotonic())
            if delay is None:
                await slots.wake.wait()
            elif delay > 0.0:
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(delay):
                        await slots.wake.wait()

    async def _drain_outbox(self, client: aiomqtt.Client) -> None:
        outbox = self._outbox
        while True:
            while outbox:
                # The front of the outbox, in flight at once, each waiting for its PUBACK as
                # long as the connection lives (a busy broker is not a lost connection: the
                # keepalive tells that, and ends the connection); removed only when all was
                # acknowledged (after a lost connection the whole window is sent again: QoS 1
                # is at least once, and acks carry their command's id).
                window = list(itertools.islice(outbox, OUTBOX_WINDOW))
                await asyncio.gather(*(
                    client.publish(item.topic, item.payload, qos=1, retain=item.retain,
                                   timeout=math.inf) for item in window))
                for item in window:
                    outbox.popleft()  # only appended to meanwhile: the front is the window
                    item.done.set()
                self.stats.published += len(window)
                self.stats.delivered += len(window)
            self._outbox_wake.clear()
            await self._outbox_wake.wait()

    async def flush(self, timeout_s: float) -> bool:
        """Wait until the outbox is empty (broker acknowledged all); False on timeout."""
        if not self._outbox:
            return True
        last = self._outbox[-1].done
        try:
            async with asyncio.timeout(timeout_s):
                await last.wait()
        except TimeoutError:
            log.warning("mqtt: %d message(s) not delivered before closing", len(self._outbox))
            return False
        return True

    async def wait_connected(self, timeout_s: float) -> None:
        """Wait for the first connection; MqttConnectError with the broker's reason if none."""
        try:
            async with asyncio.timeout(timeout_s):
                await self.connected.wait()
        except TimeoutError:
            raise MqttConnectError(
                f"cannot connect to MQTT broker {self.broker.describe()} within {timeout_s:g} s"
                f" ({self.stats.last_error or self._paho_errors.last or 'no answer'})"
            ) from None

    async def say_goodbye(self, retained: Retained | None, timeout_s: float = 2.0) -> None:
        """Publish a final retained status (the will is not sent on a clean disconnect)."""
        client = self._client
        if client is None or retained is None or not self.connected.is_set():
            return
        try:
            await client.publish(retained.topic, retained.payload, qos=1, retain=True,
                                 timeout=timeout_s)
        except (aiomqtt.MqttError, OSError) as exc:
            log.info("mqtt: could not publish final status: %s", exc)

