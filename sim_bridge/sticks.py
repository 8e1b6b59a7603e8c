"""PX4's "sticks moving" detection for the user takeover by sticks (COM_RC_OVERRIDE).

Pure; no I/O. PX4 v1.14's ``src/modules/manual_control/ManualControl.cpp``
(``ManualControl::Run``, "User override by stick") feeds each of roll, pitch, yaw and throttle
(normalized to [-1, 1]) through a ``MovingDiff`` (``MovingDiff.hpp``: the rate of change per
second, low-passed by an ``AlphaFilter`` of time constant 0.1 s) and sets
``manual_control_setpoint.sticks_moving`` when any filtered rate exceeds
``0.01 * COM_RC_STICK_OV`` per second: a quick stick movement counts, a stick held still
anywhere does not. (PX4 main later replaced COM_RC_STICK_OV by MAN_OVERRIDE_SPD and added a
same-sign count; the emulator follows v1.14, the version it reports.)

MAVLink MANUAL_CONTROL to those axes as ``mavlink_receiver.cpp``
(``MavlinkReceiver::handle_message_manual_control``): pitch = x / 1000, roll = y / 1000,
yaw = r / 1000, throttle = z / 1000 * 2 - 1 (z in [0, 1000]).
"""

from __future__ import annotations

import math

_TAU_S = 0.1  # MovingDiff's AlphaFilter time constant (v1.14)


class _MovingDiff:
    """MovingDiff: the low-passed rate of change of one stick axis."""

    def __init__(self) -> None:
        self.state = 0.0
        self.last = math.nan

    def update(self, value: float, dt_s: float) -> float:
        if not math.isfinite(value) or dt_s <= 0.0:
            return math.nan
        if math.isfinite(self.last):
            alpha = dt_s / (_TAU_S + dt_s)
            self.state += alpha * ((value - self.last) / dt_s - self.state)
        self.last = value
        return self.state


class StickMovement:
    """Feed each MANUAL_CONTROL sample; ``moving`` as PX4's ``sticks_moving``."""

    def __init__(self) -> None:
        self._axes = (_MovingDiff(), _MovingDiff(), _MovingDiff(), _MovingDiff())
        self._last_t: float | None = None
        self.moving = False

    def update(self, t: float, x: int, y: int, z: int, r: int, stick_ov_pct: float) -> bool:
        """A MANUAL_CONTROL sample at simulated time ``t`` (s); returns ``moving``."""
        dt = 0.0 if self._last_t is None else round((t - self._last_t) * 1e6) / 1e6
        self._last_t = t
        values = (y / 1000.0, x / 1000.0, r / 1000.0, z / 1000.0 * 2.0 - 1.0)
        threshold = 0.01 * stick_ov_pct
        moving = False
        for axis, v in zip(self._axes, values, strict=True):
            rate = axis.update(v, dt)
            if math.isfinite(rate) and abs(rate) > threshold:
                moving = True
        self.moving = moving
        return moving
