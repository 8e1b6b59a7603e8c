"""The telemetry gate: each position and attitude sample is checked before it reaches the state.

A sample is rejected (counted by reason, the state keeps the last good one) when it is not
finite, when its quaternion is not a unit quaternion, when its speed or body rate exceeds what
any multicopter does, when it jumps from the last good sample by more than the vehicle can move
in the time between them (with a slack for an estimator's corrections), or when the autopilot's
timestamp goes back. A run of rejected samples that agree with each other for ``reanchor_s``
(and at least ``reanchor_samples``) is taken (an estimator reset or a reboot is real; random
corruption is not consistent, a short forged burst is not followed), so a persistent change is
followed after a hold while no single frame, or short burst, reaches the controller.
The failsafe is unchanged: it acts on the age of the last good sample (the safety supervisor's
stale -> hold -> land), so good samples missing for ``telemetry_timeout_s`` hold the vehicle.

Pure: the caller passes the receive time (flight clock, s) and the sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Sample = tuple[float, ...]
Jump = Callable[[float, Sample, float, Sample], "str | None"]
"""(t0, last good, t1, new) -> the reason the new one cannot follow the last, or None."""


@dataclass(frozen=True)
class GateLimits:
    max_speed_m_s: float = 60.0
    """Fastest credible speed (racing quadrotors reach about 50 m/s)."""
    max_accel_m_s2: float = 60.0
    """Largest credible acceleration, about 6 g."""
    max_rate_rad_s: float = 35.0
    """Largest credible body rate (PX4's gyros range to 2000 deg/s = 35 rad/s)."""
    position_slack_m: float = 0.5
    """Jump allowed on top of the motion (an EKF's GNSS correction)."""
    velocity_slack_m_s: float = 1.0
    max_angular_accel_rad_s2: float = 200.0
    """Largest credible angular acceleration (a 5-inch racer's is about 100 rad/s^2)."""
    attitude_slack_rad: float = 0.05
    """Rotation allowed on top of the measured rates' (an estimator's attitude correction):
    small, so that a random attitude passes about once in 10^5 samples, not once in 10^3."""
    quat_norm_tolerance: float = 0.02
    max_gap_s: float = 0.05
    """The tolerance of a jump grows with the time since the last good sample up to this
    (s): after a longer gap (a dropout, a run of rejections) a sample must still be close to
    the last good one, or the start of a consistent run, so that random attitudes do not pass
    once enough time has gone by for any rotation to be possible."""
    reanchor_samples: int = 5
    """Consecutive rejected samples that agree with each other and are then taken..."""
    reanchor_s: float = 0.5
    """... once they have lasted this long (s): a short consistent burst (a replayed or
    forged sequence) is not followed; a real estimator reset is, after this much hold."""


@dataclass
class _Stream:
    """The last good sample of one kind, and the run of rejected ones that agree."""

    t_s: float = -math.inf
    value: tuple[float, ...] | None = None
    boot_ms: int | None = None
    run: list[tuple[float, tuple[float, ...]]] = field(default_factory=list)


def _finite(v: tuple[float, ...]) -> bool:
    return all(math.isfinite(x) for x in v)


def _angle(q1: tuple[float, ...], q2: tuple[float, ...]) -> float:
    """Rotation angle between two unit quaternions (rad)."""
    d = abs(sum(a * b for a, b in zip(q1, q2, strict=True)))
    return 2.0 * math.acos(min(1.0, d))


class TelemetryGate:
    """Checks position (LOCAL_POSITION_NED, ODOMETRY) and attitude (ATTITUDE_QUATERNION,
    ODOMETRY, ATTITUDE) samples; ``rejected`` counts the rejections by reason."""

    def __init__(self, limits: GateLimits | None = None) -> None:
        self.lim = limits or GateLimits()
        self.rejected: dict[str, int] = {}
        self.reanchored = 0
        self._pos = _Stream()
        self._att = _Stream()

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def _reject(self, reason: str) -> str:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        return reason

    # --- the rules -------------------------------------------------------------------------

    def _pos_jump(self, t0: float, a: tuple[float, ...], t1: float, b: tuple[float, ...]
                  ) -> str | None:
        lim = self.lim
        dt = max(t1 - t0, 0.0)
        tol = min(dt, lim.max_gap_s)
        dv = math.dist(a[3:], b[3:])
        if dv > lim.max_accel_m_s2 * tol + lim.velocity_slack_m_s:
            return "velocity jump"
        mean_v = tuple(0.5 * (x + y) for x, y in zip(a[3:], b[3:], strict=True))
        moved = tuple(a[i] + mean_v[i] * dt for i in range(3))
        if math.dist(moved, b[:3]) > 0.5 * lim.max_accel_m_s2 * tol * tol + lim.position_slack_m:
            return "position jump"
        return None

    def _att_jump(self, t0: float, a: tuple[float, ...], t1: float, b: tuple[float, ...]
                  ) -> str | None:
        lim = self.lim
        tol = min(max(t1 - t0, 0.0), lim.max_gap_s)
        # the rotation the measured rates allow (either end's, plus what an angular
        # acceleration adds meanwhile), not the largest rate any vehicle has
        w = max(math.sqrt(a[4] * a[4] + a[5] * a[5] + a[6] * a[6]),
                math.sqrt(b[4] * b[4] + b[5] * b[5] + b[6] * b[6]))
        allowed = (w + lim.max_angular_accel_rad_s2 * tol) * tol + lim.attitude_slack_rad
        if _angle(a[:4], b[:4]) > allowed:
            return "attitude jump"
        return None

    def _gate(self, s: _Stream, t_s: float, value: Sample, boot_ms: int | None,
              check: Jump) -> str | None:
        reason: str | None = None
        if s.value is not None:
            if boot_ms is not None and s.boot_ms is not None and boot_ms < s.boot_ms:
                reason = "time went back"
            else:
                reason = check(s.t_s, s.value, t_s, value)
        if reason is None:
            s.t_s, s.value, s.boot_ms = t_s, value, boot_ms
            s.run.clear()
            return None
        # rejected: does it continue a consistent run of rejected samples?
        if s.run and check(s.run[-1][0], s.run[-1][1], t_s, value) is not None:
            s.run.clear()
        s.run.append((t_s, value))
        if (len(s.run) >= self.lim.reanchor_samples
                and s.run[-1][0] - s.run[0][0] >= self.lim.reanchor_s):
            s.t_s, s.value, s.boot_ms = t_s, value, boot_ms
            s.run.clear()
            self.reanchored += 1
            return None
        return self._reject(reason)

    def position(self, t_s: float, pos_ned_m: Vec3, vel_ned_m_s: Vec3,
                 boot_ms: int | None = None) -> str | None:
        """None to take the sample, else the reason it is rejected."""
        v = (*pos_ned_m, *vel_ned_m_s)
        if not _finite(v):
            return self._reject("position not finite")
        if math.hypot(*vel_ned_m_s) > self.lim.max_speed_m_s:
            return self._reject("speed beyond the vehicle's")
        return self._gate(self._pos, t_s, v, boot_ms, self._pos_jump)

    def attitude(self, t_s: float, q_ned_frd: Quat, omega_frd_rad_s: Vec3,
                 boot_ms: int | None = None) -> str | None:
        """None to take the sample (``q`` then normalized by the caller), else the reason."""
        v = (*q_ned_frd, *omega_frd_rad_s)
        if not _finite(v):
            return self._reject("attitude not finite")
        n = math.sqrt(sum(x * x for x in q_ned_frd))
        if abs(n - 1.0) > self.lim.quat_norm_tolerance:
            return self._reject("not a unit quaternion")
        if max(abs(w) for w in omega_frd_rad_s) > self.lim.max_rate_rad_s:
            return self._reject("body rate beyond the vehicle's")
        q = tuple(x / n for x in q_ned_frd)
        return self._gate(self._att, t_s, (*q, *omega_frd_rad_s), boot_ms, self._att_jump)

    def rates(self, omega_frd_rad_s: Vec3) -> str | None:
        """Body rates alone (HIGHRES_IMU's gyro): finite and credible."""
        if not _finite(omega_frd_rad_s):
            return self._reject("body rate not finite")
        if max(abs(w) for w in omega_frd_rad_s) > self.lim.max_rate_rad_s:
            return self._reject("body rate beyond the vehicle's")
        return None
