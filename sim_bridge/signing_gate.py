"""The emulator's MAVLink 2 signing: what it signs, which received frames it lets through.

PX4's rules (src/modules/mavlink/mavlink_sign_control.cpp of PX4 main in 2026, the 1.18 line:
``MavlinkSignControl`` ``check_for_signing``, ``accept_unsigned``; the timestamp and stream
rules are the MAVLink C library's, quadinv_mav/mavlink/signing.py):

- no key: nothing is signed and every frame is accepted; a SETUP_SIGNING for us installs a
  key (trust on first use, as PX4 with no key stored);
- a key: every frame sent is signed; a signed frame is accepted only when its signature,
  stream and timestamp check out; an unsigned one only if it is HEARTBEAT or RADIO_STATUS
  (PX4's ``unsigned_messages``) or, when signing is not required (``require=False``, the
  emulator's "optional" mode for clients that cannot sign yet), any message except
  SETUP_SIGNING;
- with a key active, a SETUP_SIGNING must itself be signed with that key; an all-zero key
  with timestamp 0 turns signing off (PX4: "Changing an active link to disabled requires a
  signed message").

PX4 keeps the key in a file; the emulator keeps it in memory (a restart forgets a key set by
SETUP_SIGNING; ``sim --signing-key FILE`` gives one at boot). Rejected frames are counted by
reason in ``rejected`` and announced with a STATUSTEXT at most once per second (wall time:
simulated time may stand still in lockstep) per reason.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from quadinv_mav.mavlink.signing import (
    MSG_SETUP_SIGNING,
    UNSIGNED_ALLOWED_AUTOPILOT,
    SigningKey,
    SigningState,
    Verdict,
)

log = logging.getLogger("sim_bridge.bridge")

NOTICE_PERIOD_S = 1.0
"""At most one STATUSTEXT per reason per this many wall seconds."""
SEV_WARNING = 4
SEV_INFO = 6
_LABELS = {"bad_signature": "bad sig", "replay": "replayed", "stale_stream": "stale stream",
           "too_many_streams": "streams full"}
"""Short words for the STATUSTEXT (50 characters): reason -> label."""


class SigningGate:
    """Signing state and receive policy of one emulator (module docstring).

    ``notify(text, severity)`` sends a STATUSTEXT; ``name(msgid)`` names a message.
    """

    def __init__(self, key: SigningKey | None, require: bool,
                 notify: Callable[[str, int], None], name: Callable[[int], str],
                 mono: Callable[[], float] = time.monotonic) -> None:
        self.require = require
        self.state: SigningState | None = None if key is None else SigningState(key)
        self.notify = notify
        self.name = name
        self.mono = mono
        self.rejected: dict[str, int] = {}
        """Reason (unsigned, bad_signature, replay, stale_stream, ...) -> frames rejected."""
        self.accepted_signed = 0
        self.accepted_unsigned = 0
        self._last_notice: dict[str, float] = {}

    @property
    def active(self) -> bool:
        return self.state is not None

    def accept(self, frame: bytes, msgid: int, sysid: int, compid: int) -> bool:
        """Whether the received ``frame`` (one whole, CRC-checked frame) may be handled."""
        state = self.state
        if state is None:
            return True
        verdict = state.check(frame)
        if verdict is Verdict.OK:
            self.accepted_signed += 1
            return True
        if verdict is Verdict.UNSIGNED and (msgid in UNSIGNED_ALLOWED_AUTOPILOT or (
                not self.require and msgid != MSG_SETUP_SIGNING)):
            self.accepted_unsigned += 1
            return True
        self._reject(verdict.value, msgid, sysid, compid)
        return False

    def _reject(self, reason: str, msgid: int, sysid: int, compid: int) -> None:
        n = self.rejected.get(reason, 0) + 1
        self.rejected[reason] = n
        now = self.mono()
        if now - self._last_notice.get(reason, -1e9) < NOTICE_PERIOD_S:
            return
        self._last_notice[reason] = now
        text = f"Signing: {_LABELS.get(reason, reason)} #{n} {sysid}/{compid} {self.name(msgid)}"
        log.warning("%s", text)
        self.notify(text[:50], SEV_WARNING)  # STATUSTEXT holds 50 characters

    def setup(self, secret: bytes, initial_timestamp: int) -> str:
        """Handle a SETUP_SIGNING for us (already accepted by :meth:`accept`); returns what
        happened, for the log and a STATUSTEXT."""
        key = SigningKey(secret)
        if key.blank and initial_timestamp == 0:
            if self.state is None:
                return "Signing: already off"
            self.state = None
            return "Signing: disabled by SETUP_SIGNING"
        self.state = SigningState(key, initial_timestamp=max(initial_timestamp, 0))
        return f"Signing: key {key.fingerprint} set"
