"""The command intake's limits, checked before a payload is parsed (docs/MQTT.md, "Limits").

A command payload passes, in order, checks that cost nothing like its parsing would: a
retained message is refused, then the payload's size (bytes), then the number of JSON objects
it could hold (a count of ``{`` bytes bounds the number of mission segments, so a mission of
5000 waypoints is refused without decoding it), then the sender's rate (a token bucket per
client, and one for all clients together). Only then is it decoded and validated
(``commands.parse_command``, which also counts the segments exactly).

The client is the topic level after ``cmd``: ``<prefix>/<vehicle>/cmd/<client>``; plain
``<prefix>/<vehicle>/cmd`` is the anonymous client ``""``. A broker ACL such as mosquitto's
``pattern write quadinv/+/cmd/%c`` makes that level the sender's authenticated client id;
without one a sender can name itself, so the all-clients bucket bounds the total.

Pure: no I/O, the time is passed in (``time.monotonic()`` seconds).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

from quadinv_mav.config.spec import ConfigError
from quadinv_mav.mqtt.jsonio import MAX_PAYLOAD_BYTES
from quadinv_mav.mqtt.limits import MAX_COMMAND_SEGMENTS


@dataclass(frozen=True)
class IntakeLimits:
    """What the command intake takes in; every number is checked at construction."""

    max_payload_bytes: int = MAX_PAYLOAD_BYTES
    """Largest command payload, bytes (a 100-segment mission is about 7 kB)."""
    max_mission_segments: int = MAX_COMMAND_SEGMENTS
    """Most segments (waypoints, hovers) of one commanded mission: the flight computes and
    checks the trajectory in its own loop when it takes the command (about 20 us a segment
    here), so this bounds what one command costs the control loop (docs/MQTT.md)."""
    client_rate_hz: float = 10.0
    """Sustained commands per second from one client."""
    client_burst: int = 20
    """Commands one client may send at once after being quiet (bucket size)."""
    total_rate_hz: float = 50.0
    """Sustained commands per second from all clients together."""
    total_burst: int = 100
    max_clients: int = 1024
    """Buckets remembered (least recently used dropped: a forgotten client starts full)."""
    queue_into_flight: int = 256
    """Validated commands waiting for the flight (more are refused as busy)."""

    def __post_init__(self) -> None:
        for name in ("max_payload_bytes", "max_mission_segments", "client_burst",
                     "total_burst", "max_clients", "queue_into_flight"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{name}: {v!r} must be an integer >= 1")
        for name in ("client_rate_hz", "total_rate_hz"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 < v <= 1e6:
                raise ConfigError(f"{name}: {v!r} Hz must be in (0, 1e6] Hz")


class TokenBucket:
    """``rate_hz`` tokens a second up to ``burst``; ``take(now)`` spends one if there is one."""

    __slots__ = ("burst", "rate_hz", "t_s", "tokens")

    def __init__(self, rate_hz: float, burst: int, now_s: float) -> None:
        self.rate_hz = rate_hz
        self.burst = float(burst)
        self.tokens = float(burst)
        self.t_s = now_s

    def _refill(self, now_s: float) -> None:
        if now_s > self.t_s:
            self.tokens = min(self.burst, self.tokens + (now_s - self.t_s) * self.rate_hz)
            self.t_s = now_s

    def has_token(self, now_s: float) -> bool:
        self._refill(now_s)
        return self.tokens >= 1.0

    def take(self, now_s: float) -> bool:
        self._refill(now_s)
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


@dataclass
class IntakeCounts:
    """Payloads refused before parsing, by reason (the rest were parsed)."""

    received: int = 0
    retained: int = 0
    too_large: int = 0
    too_many_objects: int = 0
    rate_limited: int = 0
    parsed: int = 0


class Gate:
    """The pre-parse checks of one vehicle's intake; ``check`` gives a rejection reason or
    "" (parse it)."""

    def __init__(self, limits: IntakeLimits) -> None:
        self.limits = limits
        self._clients: OrderedDict[str, TokenBucket] = OrderedDict()
        self._total: TokenBucket | None = None
        self.counts = IntakeCounts()

    def _bucket(self, client: str, now_s: float) -> TokenBucket:
        b = self._clients.get(client)
        if b is None:
            b = TokenBucket(self.limits.client_rate_hz, self.limits.client_burst, now_s)
            self._clients[client] = b
            while len(self._clients) > self.limits.max_clients:
                self._clients.popitem(last=False)
        else:
            self._clients.move_to_end(client)
        return b

    def check(self, client: str, payload: bytes, retained: bool, now_s: float) -> str:
        lim, c = self.limits, self.counts
        c.received += 1
        if retained:
            # A retained command would be replayed to every future flight at subscribe time.
            c.retained += 1
            return "retained commands are ignored: publish with retain=false"
        if len(payload) > lim.max_payload_bytes:
            c.too_large += 1
            return f"payload too large: {len(payload)} bytes > {lim.max_payload_bytes}"
        # Each mission segment is a JSON object; the command and its mission are two more.
        objects = payload.count(b"{")
        if objects > lim.max_mission_segments + 2:
            c.too_many_objects += 1
            return (f"too many JSON objects: {objects} > {lim.max_mission_segments + 2} "
                    f"(a mission has at most {lim.max_mission_segments} segments)")
        if self._total is None:
            self._total = TokenBucket(lim.total_rate_hz, lim.total_burst, now_s)
        bucket = self._bucket(client, now_s)
        # Spend from both or from neither: a client refused by the total keeps its own token.
        if not self._total.has_token(now_s):
            c.rate_limited += 1
            return (f"rate limited: more than {lim.total_rate_hz:g} commands/s from all "
                    f"clients (burst {lim.total_burst})")
        if not bucket.take(now_s):
            c.rate_limited += 1
            return (f"rate limited: more than {lim.client_rate_hz:g} commands/s from client "
                    f"{client!r} (burst {lim.client_burst})")
        self._total.take(now_s)
        c.parsed += 1
        return ""


def client_of(cmd_topic: str, topic: str) -> str | None:
    """The client level of a command topic: ``""`` for ``cmd`` itself, ``x`` for
    ``cmd/x``; None for any other topic (deeper levels included)."""
    if topic == cmd_topic:
        return ""
    head = cmd_topic + "/"
    if topic.startswith(head):
        rest = topic[len(head):]
        if rest and "/" not in rest:
            return rest
    return None
