"""Curved trajectory pieces beyond straight moves and circles: a figure-eight, a smooth
spline through waypoints and the landing descent, each with derivatives up to snap for the
controller's feed-forward.

A :class:`Curve` gives, at ``tau`` seconds into its piece of ``duration_s``, the position,
velocity, acceleration, jerk and snap in the controller frame (NWU, m and s); the trajectory
(``control/trajectory.py``) evaluates it in place of its min-jerk polynomial. The figure-eight
ramps its phase with the min-jerk velocity shape (at rest, zero acceleration and jerk at both
ends); the spline is a minimum-jerk spline: a quintic per interval, C4 at the waypoints, at
rest with zero acceleration at both ends; the descent goes straight down at the land speed
(ramped in and out the same way) well past the ground height it expects, because it ends at
touchdown, which the flight detects (``offboard/ground.py``), not at a height. Built once per
mission, evaluated per control step.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from quadinv_mav.control.types import Vec3

Derivs5 = tuple[Vec3, Vec3, Vec3, Vec3, Vec3]
"""Position, velocity, acceleration, jerk, snap (NWU)."""

_SAMPLES = 200
"""Points per piece for the fence and acceleration checks of a curve."""


def ramped_phase(w: float, ramp_s: float, tau: float, dur: float
                 ) -> tuple[float, float, float, float, float]:
    """A phase that accelerates from rest to ``w`` rad/s over ``ramp_s`` with the min-jerk
    velocity shape, cruises, and slows down symmetrically to rest at ``dur``: the phase (rad)
    and its first four time derivatives at ``tau`` in [0, dur]."""
    tr = ramp_s
    if tau < tr:
        x = tau / tr
        x2 = x * x
        return (w * tr * x2 * x2 * (2.5 - x * (3.0 - x)),
                w * x2 * x * (10.0 - x * (15.0 - 6.0 * x)),
                w * x2 * (30.0 - x * (60.0 - 30.0 * x)) / tr,
                w * x * (60.0 - x * (180.0 - 120.0 * x)) / (tr * tr),
                w * (60.0 - x * (360.0 - 360.0 * x)) / (tr * tr * tr))
    if tau > dur - tr:
        a, da, dda, d3a, d4a = ramped_phase(w, tr, dur - tau, dur)
        return (w * (dur - tr) - a, da, -dda, d3a, -d4a)
    return (w * tr * 0.5 + w * (tau - tr), w, 0.0, 0.0, 0.0)


def ramped_duration_s(angle_rad: float, w: float, ramp_s: float) -> tuple[float, float]:
    """(duration s, peak rate rad/s) to sweep ``angle_rad`` at ``w`` with the two ramps; a
    sweep too short for both ramps at ``w`` gets a slower peak rate and no cruise."""
    cruise = angle_rad / w - ramp_s  # the two ramps together cover w * ramp_s of angle
    if cruise < 0.0:
        return 2.0 * ramp_s, angle_rad / ramp_s
    return cruise + 2.0 * ramp_s, w


class Curve:
    """A curved piece: :meth:`sample`, its end, and the points that bound it."""

    def sample(self, tau: float, dur: float) -> Derivs5:
        raise NotImplementedError

    def points(self, dur: float) -> list[Vec3]:
        """Positions sampled along the piece (NWU): every point a fence must contain."""
        return [self.sample(dur * i / _SAMPLES, dur)[0] for i in range(_SAMPLES + 1)]

    def accel_peak_taus(self, dur: float) -> list[float]:
        """Times into the piece (s) where the acceleration is largest (a sampled search)."""
        acc = [self.sample(dur * i / _SAMPLES, dur)[2] for i in range(_SAMPLES + 1)]
        norms = [math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]) for a in acc]
        k = max(range(len(norms)), key=norms.__getitem__)
        return [dur * k / _SAMPLES, 0.0, dur]


@dataclass(frozen=True, slots=True)
class FigureEight(Curve):
    """A horizontal figure-eight (lemniscate of Gerono) centred on its start point ``c``:
    x = c_x + (L/2) sin(a), y = c_y + (W/2) sin(2a) (NWU), the phase ``a`` ramped by
    :func:`ramped_phase` (peak rate ``omega_rad_s``, ramps ``ramp_s``). The speed peaks at the
    crossing: w sqrt((L/2)^2 + W^2)."""

    center_nwu_m: Vec3
    length_m: float
    width_m: float
    omega_rad_s: float
    ramp_s: float

    def sample(self, tau: float, dur: float) -> Derivs5:
        a, a1, a2, a3, a4 = ramped_phase(self.omega_rad_s, self.ramp_s, tau, dur)
        ax, ay = 0.5 * self.length_m, 0.5 * self.width_m
        s1, c1 = math.sin(a), math.cos(a)
        s2, c2 = math.sin(2.0 * a), math.cos(2.0 * a)
        # d^k/da^k of x = ax sin a and of y = ay sin 2a, k = 0..4
        fx = (ax * s1, ax * c1, -ax * s1, -ax * c1, ax * s1)
        fy = (ay * s2, 2.0 * ay * c2, -4.0 * ay * s2, -8.0 * ay * c2, 16.0 * ay * s2)
        c = self.center_nwu_m

        def chain(f: tuple[float, float, float, float, float]
                  ) -> tuple[float, float, float, float, float]:
            # Faa di Bruno for f(a(t)) up to the fourth derivative
            return (f[0],
                    f[1] * a1,
                    f[2] * a1 * a1 + f[1] * a2,
                    f[3] * a1 ** 3 + 3.0 * f[2] * a1 * a2 + f[1] * a3,
                    f[4] * a1 ** 4 + 6.0 * f[3] * a1 * a1 * a2
                    + f[2] * (3.0 * a2 * a2 + 4.0 * a1 * a3) + f[1] * a4)

        x, y = chain(fx), chain(fy)
        return ((c[0] + x[0], c[1] + y[0], c[2]), (x[1], y[1], 0.0), (x[2], y[2], 0.0),
                (x[3], y[3], 0.0), (x[4], y[4], 0.0))


def figure_eight(center_nwu_m: Vec3, length_m: float, width_m: float, peak_speed_m_s: float,
                 turns: float, ramp_s: float) -> tuple[FigureEight, float]:
    """The figure-eight through ``center_nwu_m`` flown ``turns`` times with its speed peaking
    at ``peak_speed_m_s``: (curve, duration s)."""
    w = peak_speed_m_s / math.hypot(0.5 * length_m, width_m)
    dur, w = ramped_duration_s(2.0 * math.pi * turns, w, ramp_s)
    return FigureEight(center_nwu_m, length_m, width_m, w, ramp_s), dur


@dataclass(frozen=True, slots=True)
class QuinticSegment(Curve):
    """One piece of a spline: per axis (x, y, z NWU) the coefficients c0..c5 of
    ``p(tau) = sum c_k tau^k``."""

    coef: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]

    def sample(self, tau: float, dur: float) -> Derivs5:
        del dur
        out = []
        for c0, c1, c2, c3, c4, c5 in self.coef:
            out.append((
                c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5)))),
                c1 + tau * (2.0 * c2 + tau * (3.0 * c3 + tau * (4.0 * c4 + tau * 5.0 * c5))),
                2.0 * c2 + tau * (6.0 * c3 + tau * (12.0 * c4 + tau * 20.0 * c5)),
                6.0 * c3 + tau * (24.0 * c4 + tau * 60.0 * c5),
                24.0 * c4 + tau * 120.0 * c5,
            ))
        x, y, z = out
        return ((x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2]),
                (x[3], y[3], z[3]), (x[4], y[4], z[4]))


def _basis(tau: float, k: int) -> list[float]:
    """Row of the k-th derivative of (1, tau, ..., tau^5) at ``tau``."""
    row = []
    for n in range(6):
        if n < k:
            row.append(0.0)
        else:
            f = math.prod(range(n - k + 1, n + 1))
            row.append(f * tau ** (n - k))
    return row


def minimum_jerk_spline(points_nwu_m: list[Vec3], durations_s: list[float]
                        ) -> list[QuinticSegment]:
    """The minimum-jerk spline through ``points_nwu_m`` (n + 1 points, n durations): a quintic
    per interval, C4 at the interior points, at rest (zero velocity and acceleration) at both
    ends. One linear system of 6 n unknowns per axis."""
    n = len(durations_s)
    if n < 1 or len(points_nwu_m) != n + 1:
        raise ValueError("minimum_jerk_spline: n + 1 points and n durations")
    m = np.zeros((6 * n, 6 * n))
    rows = 0
    rhs_rows: list[tuple[int, int]] = []  # (row, point index) of the position constraints

    def put(seg: int, tau: float, k: int, sign: float = 1.0, row: int | None = None) -> None:
        r = rows if row is None else row
        m[r, 6 * seg: 6 * seg + 6] += sign * np.asarray(_basis(tau, k))

    for i in range(n):  # positions at both ends of each interval
        put(i, 0.0, 0)
        rhs_rows.append((rows, i))
        rows += 1
        put(i, durations_s[i], 0)
        rhs_rows.append((rows, i + 1))
        rows += 1
    for i in range(n - 1):  # C1..C4 at the interior points
        for k in range(1, 5):
            put(i, durations_s[i], k)
            put(i + 1, 0.0, k, -1.0)
            rows += 1
    for k in (1, 2):  # at rest at both ends
        put(0, 0.0, k)
        rows += 1
        put(n - 1, durations_s[-1], k)
        rows += 1
    assert rows == 6 * n
    coef_axes = []
    for axis in range(3):
        b = np.zeros(6 * n)
        for r, i in rhs_rows:
            b[r] = points_nwu_m[i][axis]
        coef_axes.append(np.linalg.solve(m, b))
    return [QuinticSegment(tuple(  # type: ignore[arg-type]
        tuple(float(v) for v in coef_axes[a][6 * i: 6 * i + 6]) for a in range(3)))
        for i in range(n)]


def waypoint_durations_s(points_nwu_m: list[Vec3], speed_m_s: float, min_s: float
                         ) -> list[float]:
    """Time per interval for a mean ``speed_m_s``, the first and last intervals 1.5x longer
    (starting from and stopping at rest), none shorter than ``min_s``."""
    d = [max(math.dist(a, b) / speed_m_s, min_s)
         for a, b in itertools.pairwise(points_nwu_m)]
    d[0] *= 1.5
    d[-1] *= 1.5 if len(d) > 1 else 1.0
    return d


@dataclass(frozen=True, slots=True)
class Descent(Curve):
    """Straight down from ``start_nwu_m`` at ``speed_m_s`` (NWU z decreasing), the speed ramped
    up from rest over ``ramp_s`` with the min-jerk velocity shape and down to rest at the end
    (``ramped_phase`` with the depth as the phase)."""

    start_nwu_m: Vec3
    speed_m_s: float
    ramp_s: float

    def sample(self, tau: float, dur: float) -> Derivs5:
        s, v, a, j, sn = ramped_phase(self.speed_m_s, self.ramp_s, tau, dur)
        x, y, z = self.start_nwu_m
        return (x, y, z - s), (0.0, 0.0, -v), (0.0, 0.0, -a), (0.0, 0.0, -j), (0.0, 0.0, -sn)


DESCENT_RAMP_S = 1.0
"""Time to reach (and to leave) the land speed, s (0.5 m/s: 0.94 m/s^2 at the peak)."""


def descent(start_nwu_m: Vec3, speed_m_s: float, depth_m: float,
            ramp_s: float = DESCENT_RAMP_S) -> tuple[Descent, float]:
    """A descent of ``depth_m`` at ``speed_m_s`` from ``start_nwu_m``: (curve, duration s)."""
    if not (speed_m_s > 0.0 and depth_m > 0.0 and ramp_s > 0.0):
        raise ValueError("descent: speed_m_s, depth_m and ramp_s must be > 0")
    dur, v = ramped_duration_s(depth_m, speed_m_s, ramp_s)
    return Descent(start_nwu_m, v, ramp_s), dur
