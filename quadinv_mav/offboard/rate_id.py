"""Pipeline stage: the autopilot's rate-loop bandwidth identified in flight.

The rates mapping (offboard/output.py) commands ``omega_cmd = omega + alpha / b`` and the
latency prediction (offboard/predict.py) integrates ``omega' = b (omega_cmd - omega)``: both
need the bandwidth ``b`` of the autopilot's rate loop, which is computed from PX4's
MC_*RATE_P/D/K and the config's inertia and effectiveness (offboard/rate_loop.py), or guessed
(12 rad/s) when the autopilot does not report them. A wrong ``b`` costs tracking, a 10x wrong
one diverges (issue "Fly the vehicle you have").

Per axis, between consecutive attitude samples ``dt`` apart, the first-order loop gives
``omega_k - omega_{k-1} = theta (c - omega_{k-1})`` with ``theta = 1 - exp(-b dt)`` and ``c``
the command acting ``d`` samples earlier (the loop's dead time). A scalar recursive least
squares per axis and per dead time 0..``MAX_DELAY`` (forgetting factor ``FORGET``) estimates
``theta``; the dead time with the smallest residual wins. A sample is fused only when the
command differs from the rate by more than ``EXCITE_RAD_S`` (no excitation, no learning); an
axis reports a bandwidth once ``MIN_SAMPLES`` were fused and its estimate lies within
``[B_MIN, B_MAX]``, otherwise the prior stands. Pure: no clock, no I/O.
"""

from __future__ import annotations

import math
from collections import deque

Vec3 = tuple[float, float, float]

MAX_DELAY = 4
"""Dead times tried, in samples (0..4: up to 16 ms at 250 Hz)."""
FORGET = 0.998
EXCITE_RAD_S = 0.02
MIN_SAMPLES = 200
B_MIN, B_MAX = 0.5, 200.0
"""Plausible bandwidths, rad/s."""


class _Rls:
    """theta in y = theta x, recursive least squares with forgetting."""

    __slots__ = ("n", "p", "res", "theta")

    def __init__(self, theta0: float) -> None:
        self.theta = theta0
        self.p = 1.0
        self.res = 0.0
        """Low-passed squared a-priori residual."""
        self.n = 0

    def fuse(self, x: float, y: float) -> None:
        e = y - self.theta * x
        k = self.p * x / (FORGET + x * self.p * x)
        self.theta += k * e
        self.p = (self.p - k * x * self.p) / FORGET
        self.res = 0.99 * self.res + 0.01 * e * e
        self.n += 1


class RateLoopIdentifier:
    """Bandwidth per axis (roll, pitch, yaw FRD) from the samples and the commands sent."""

    def __init__(self, prior_rad_s: Vec3, dt_s: float) -> None:
        self.prior = prior_rad_s
        self.dt = dt_s
        theta0 = [1.0 - math.exp(-b * dt_s) for b in prior_rad_s]
        self._rls = [[_Rls(theta0[a]) for _ in range(MAX_DELAY + 1)] for a in range(3)]
        self._cmds: deque[Vec3] = deque(maxlen=MAX_DELAY + 1)
        self._last: Vec3 | None = None

    def step(self, omega_frd_rad_s: Vec3, new_sample: bool, cmd_frd_rad_s: Vec3) -> None:
        """At each control tick: the newest body rates (``new_sample``: a new attitude sample
        since the last tick) and the rate command just sent."""
        if new_sample:
            last = self._last
            cmds = self._cmds
            if last is not None and len(cmds) == MAX_DELAY + 1:
                for a in range(3):
                    y = omega_frd_rad_s[a] - last[a]
                    for d in range(MAX_DELAY + 1):
                        x = cmds[-1 - d][a] - last[a]
                        if abs(x) > EXCITE_RAD_S:
                            self._rls[a][d].fuse(x, y)
            self._last = omega_frd_rad_s
        self._cmds.append(cmd_frd_rad_s)

    def axis(self, a: int) -> tuple[float, int] | None:
        """(bandwidth rad/s, dead time in samples) of axis ``a`` once identified, else None."""
        best = min(self._rls[a], key=lambda r: r.res if r.n >= MIN_SAMPLES else math.inf)
        if best.n < MIN_SAMPLES or not 0.0 < best.theta < 1.0:
            return None
        b = -math.log(1.0 - best.theta) / self.dt
        if not B_MIN <= b <= B_MAX:
            return None
        return b, self._rls[a].index(best)

    def bandwidth(self) -> Vec3:
        """Per axis: the identified bandwidth, or the prior where none is."""
        out = []
        for a in range(3):
            r = self.axis(a)
            out.append(r[0] if r is not None else self.prior[a])
        return (out[0], out[1], out[2])
