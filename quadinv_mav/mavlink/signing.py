"""MAVLink 2 message signing: the secret key, the signature, the timestamp and replay rules.

As the MAVLink signing specification (mavlink.io, guide/message_signing.html) and its C
library (``mavlink_helpers.h``: ``mavlink_sign_packet``, ``mavlink_signature_check``) define it:

- a signed MAVLink 2 frame has bit 0x01 of its incompatibility flags set (the CRC covers the
  flags) and 13 more bytes after the CRC: ``link_id`` (1), ``timestamp`` (6, little endian,
  10 us units since 2015-01-01 00:00 GMT) and ``signature`` (6):
  ``signature = SHA-256(secret_key + header + payload + CRC + link_id + timestamp)[:6]``;
- the secret key is 32 bytes. Here it comes from a key file holding it as 64 hexadecimal
  digits, or from the environment variable ``QUADINV_SIGNING_KEY`` (same text), never from
  the command line; it is never logged (``repr`` and logs show a fingerprint, the first 8 hex
  digits of SHA-256 of the key, which does not reveal it);
- a receiver keeps the last timestamp of each stream ``(sysid, compid, link_id)``; a frame is
  accepted only if its timestamp is greater than the last one of its stream (replay), or, for
  a stream not seen before, if it is at most one minute behind the receiver's own timestamp;
  the stream table is bounded (16 streams, the C library's MAVLINK_MAX_SIGNING_STREAMS);
- the local timestamp (sending) is ``max(previous + 1, now, newest accepted incoming)``:
  strictly increasing on the link, never behind the wall clock nor behind the peer.

The stream's timestamp is updated only after the signature checked out (pymavlink updates it
before, so one forged frame with a far-future timestamp blocks a stream; the C library does
not). :class:`SigningState` is thread-safe for signing (the offboard watchdog thread signs its
keep-alive frames); verification runs on the event loop.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import stat
import struct
import threading
import time
from collections.abc import Callable, Mapping
from enum import Enum
from pathlib import Path

from quadinv_mav.errors import QuadinvError

log = logging.getLogger(__name__)

ENV_KEY = "QUADINV_SIGNING_KEY"
"""Environment variable holding the key as 64 hex digits (used when no key file is given)."""
EPOCH_2015_UNIX_S = 1_420_070_400
"""2015-01-01 00:00:00 GMT in UNIX seconds: the signing timestamp's epoch."""
TICKS_PER_S = 100_000
"""Signing timestamp units per second (10 us)."""
NEW_STREAM_WINDOW = 60 * TICKS_PER_S
"""A new stream's first timestamp may be at most one minute behind ours (6,000,000 ticks)."""
MAX_STREAMS = 16
"""Streams remembered per receiver (MAVLINK_MAX_SIGNING_STREAMS of the C library)."""
KEY_LEN = 32
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
MAX_TIMESTAMP = (1 << 48) - 1

MSG_HEARTBEAT = 0
MSG_RADIO_STATUS = 109
MSG_SETUP_SIGNING = 256
UNSIGNED_ALLOWED_AUTOPILOT: frozenset[int] = frozenset({MSG_HEARTBEAT, MSG_RADIO_STATUS})
"""Unsigned messages an autopilot with a key accepts on every link: PX4's ``unsigned_messages``
(src/modules/mavlink/mavlink_sign_control.cpp, ``MavlinkSignControl::accept_unsigned``, PX4
main in 2026, the 1.18 line): HEARTBEAT and RADIO_STATUS; ADSB_VEHICLE and COLLISION only on a
traffic-receiver link, which the emulator does not have. Older PX4s (MAV_SIGN_CFG) accepted
RADIO_STATUS, ADSB_VEHICLE and COLLISION unsigned."""
UNSIGNED_ALLOWED_CLIENT: frozenset[int] = frozenset({MSG_RADIO_STATUS})
"""Unsigned messages the offboard client accepts: RADIO_STATUS (a SiK radio cannot sign). Not
HEARTBEAT: an unsigned heartbeat would let anyone announce a phantom autopilot at discovery."""

_TS = struct.Struct("<Q")


class SigningError(QuadinvError):
    """A key that cannot be read or is not 32 bytes as 64 hex digits."""


class Verdict(Enum):
    """What :meth:`SigningState.check` decided about a received frame."""

    OK = "ok"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad_signature"
    REPLAY = "replay"
    """A timestamp not newer than the stream's last one (a replayed or reordered frame)."""
    STALE_STREAM = "stale_stream"
    """A new stream whose first timestamp is more than one minute behind ours."""
    TOO_MANY_STREAMS = "too_many_streams"
    MALFORMED = "malformed"


def now_timestamp(unix_s: float | None = None) -> int:
    """The signing timestamp (10 us units since 2015-01-01 GMT) of ``unix_s`` (default now)."""
    t = time.time() if unix_s is None else unix_s
    return max(0, int((t - EPOCH_2015_UNIX_S) * TICKS_PER_S))


class SigningKey:
    """A 32-byte secret key. ``str``/``repr`` show only its fingerprint."""

    __slots__ = ("_secret",)

    def __init__(self, secret: bytes) -> None:
        if len(secret) != KEY_LEN:
            raise SigningError(f"a MAVLink signing key is {KEY_LEN} bytes, got {len(secret)}")
        self._secret = bytes(secret)

    @classmethod
    def from_hex(cls, text: str, source: str) -> SigningKey:
        """64 hex digits (surrounding whitespace ignored); ``source`` names where they came from
        in the error (the text itself is never echoed)."""
        digits = text.strip()
        if len(digits) != 2 * KEY_LEN:
            raise SigningError(f"{source}: a MAVLink signing key is {2 * KEY_LEN} hexadecimal "
                               f"digits, found {len(digits)} characters")
        try:
            return cls(bytes.fromhex(digits))
        except ValueError:
            raise SigningError(f"{source}: the key is not hexadecimal (64 digits 0-9, a-f)"
                               ) from None

    @property
    def secret(self) -> bytes:
        return self._secret

    @property
    def fingerprint(self) -> str:
        """First 8 hex digits of SHA-256 of the key: names it in logs without revealing it."""
        return hashlib.sha256(self._secret).hexdigest()[:8]

    @property
    def blank(self) -> bool:
        """All zeros (SETUP_SIGNING's "disable signing" key)."""
        return not any(self._secret)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, SigningKey) and hmac.compare_digest(self._secret, other._secret)

    def __hash__(self) -> int:
        return hash(self.fingerprint)

    def __repr__(self) -> str:
        return f"SigningKey(fingerprint={self.fingerprint})"

    __str__ = __repr__


def load_key_file(path: str | Path) -> SigningKey:
    """The key in ``path`` (64 hex digits). A file others can read is used, with a warning."""
    p = Path(path)
    try:
        st = p.stat()
        text = p.read_text(encoding="ascii", errors="replace")
    except OSError as exc:
        raise SigningError(f"signing key file {p}: {exc.strerror or exc}") from None
    if stat.S_ISREG(st.st_mode) and st.st_mode & (stat.S_IRGRP | stat.S_IROTH):
        log.warning("signing key file %s is readable by other users (chmod 600 it)", p)
    return SigningKey.from_hex(text, f"signing key file {p}")


def resolve_key(path: str | Path | None, environ: Mapping[str, str] | None = None
                ) -> SigningKey | None:
    """The key from ``path`` when given, else from ``$QUADINV_SIGNING_KEY``, else None."""
    if path is not None:
        return load_key_file(path)
    env = os.environ if environ is None else environ
    text = env.get(ENV_KEY)
    if text is None or not text.strip():
        return None
    return SigningKey.from_hex(text, f"${ENV_KEY}")


def write_key_file(path: str | Path, key: SigningKey) -> None:
    """Write ``key`` as 64 hex digits, readable by the owner only (tests, provisioning)."""
    p = Path(path)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(key.secret.hex() + "\n")


class SigningState:
    """Signing and verification on one link: the key, our link id, our timestamp, the
    per-stream timestamps of the peers (module docstring).

    ``clock() -> timestamp`` gives the current signing timestamp (default: the wall clock,
    :func:`now_timestamp`); tests inject a fixed one.
    """

    def __init__(self, key: SigningKey, *, link_id: int = 0,
                 clock: Callable[[], int] = now_timestamp,
                 initial_timestamp: int | None = None) -> None:
        if not 0 <= link_id <= 255:
            raise SigningError(f"signing link id {link_id} must be in 0..255")
        self.key = key
        self.link_id = link_id
        self.clock = clock
        self.timestamp = clock() if initial_timestamp is None else initial_timestamp
        """Our timestamp: the last one used or accepted."""
        self.streams: dict[tuple[int, int, int], int] = {}
        """(sysid, compid, link_id) -> last accepted timestamp."""
        self.rejected: dict[str, int] = {}
        """Verdict value -> signed frames rejected for it (unsigned ones: the caller's count)."""
        self.accepted = 0
        self._lock = threading.Lock()
        self._link_byte = bytes((link_id,))

    # --- sending -------------------------------------------------------------------------------
    def next_timestamp(self) -> int:
        """The timestamp of the next frame sent: max(last + 1, the clock), strictly increasing."""
        with self._lock:
            ts = self.timestamp + 1
            now = self.clock()
            if now > ts:
                ts = now
            self.timestamp = ts
            return ts

    def signature(self, signed_body: bytes) -> bytes:
        """The 13-byte signature block for ``signed_body``: a whole frame up to and including
        its CRC, with the signed flag already set in its header."""
        tail = self._link_byte + _TS.pack(self.next_timestamp())[:6]
        h = hashlib.sha256(self.key.secret)
        h.update(signed_body)
        h.update(tail)
        return tail + h.digest()[:6]

    # --- receiving -----------------------------------------------------------------------------
    def check(self, frame: bytes) -> Verdict:
        """Verify one whole MAVLink 2 frame (signature block included) and, when it is good,
        advance its stream's timestamp and ours. Unsigned frames (v1 included) give UNSIGNED,
        which is not counted here: whether one is accepted is the receiver's policy."""
        n = len(frame)
        if n < 12 or frame[0] != 0xFD:
            return Verdict.UNSIGNED if n >= 1 and frame[0] == 0xFE else self._reject(
                Verdict.MALFORMED)
        if not frame[2] & IFLAG_SIGNED:
            return Verdict.UNSIGNED
        if n != 10 + frame[1] + 2 + SIGNATURE_LEN:
            return self._reject(Verdict.MALFORMED)
        link_id = frame[n - 13]
        ts = int.from_bytes(frame[n - 12:n - 6], "little")
        h = hashlib.sha256(self.key.secret)
        h.update(frame[:n - 6])
        if not hmac.compare_digest(h.digest()[:6], frame[n - 6:]):
            return self._reject(Verdict.BAD_SIGNATURE)
        stream = (frame[5], frame[6], link_id)
        last = self.streams.get(stream)
        if last is not None:
            if ts <= last:
                return self._reject(Verdict.REPLAY)
        else:
            if ts + NEW_STREAM_WINDOW < self.timestamp:
                return self._reject(Verdict.STALE_STREAM)
            if len(self.streams) >= MAX_STREAMS:
                return self._reject(Verdict.TOO_MANY_STREAMS)
        self.streams[stream] = ts
        with self._lock:
            if ts > self.timestamp:
                self.timestamp = ts
        self.accepted += 1
        return Verdict.OK

    def _reject(self, verdict: Verdict) -> Verdict:
        self.rejected[verdict.value] = self.rejected.get(verdict.value, 0) + 1
        return verdict

    def __repr__(self) -> str:
        return f"SigningState(key={self.key.fingerprint}, link_id={self.link_id})"


def frame_msgid(frame: bytes) -> int:
    """The message id of a whole MAVLink frame (v2 or v1); -1 if too short."""
    if len(frame) >= 10 and frame[0] == 0xFD:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    if len(frame) >= 6 and frame[0] == 0xFE:
        return frame[5]
    return -1
