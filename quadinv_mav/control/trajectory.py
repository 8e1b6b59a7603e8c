"""Piecewise min-jerk reference trajectories in the controller frame (NWU, paper yaw).

A :class:`Trajectory` is a sequence of :class:`Piece` (move, hover or land), each a min-jerk
segment in x, y, z and yaw (hover: constant). ``reference_at(t_s)`` gives the flat-output
:class:`~quadinv_mav.control.types.Reference` with derivatives up to snap; before the start it
holds the start, after the end the last point.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from quadinv_mav import frames
from quadinv_mav.control import minjerk
from quadinv_mav.control.fastinit import fast_constructor
from quadinv_mav.control.paths import Curve, ramped_phase
from quadinv_mav.control.types import Reference, Vec3
from quadinv_mav.errors import QuadinvError

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_ZERO3 = (0.0, 0.0, 0.0)


_make_reference = fast_constructor(Reference)


class TrajectoryError(QuadinvError, ValueError):
    """A trajectory cannot be built from the given points (non-finite, zero duration...)."""


@dataclass(frozen=True, slots=True)
class Piece:
    """One segment: ``p0`` -> ``p1`` (NWU, m), ``psi0`` -> ``psi1`` (rad) in ``duration_s``."""

    phase: str
    t0_s: float
    duration_s: float
    p0_nwu_m: Vec3
    p1_nwu_m: Vec3
    psi0_rad: float
    psi1_rad: float
    circle: Circle | None = None
    """A circle piece flies this instead of the straight min-jerk move (p1 = p0)."""
    curve: Curve | None = None
    """A curved piece (figure-eight, spline: control/paths.py) flies this instead; p1 is where
    it ends."""

    @property
    def t1_s(self) -> float:
        return self.t0_s + self.duration_s


@dataclass(frozen=True, slots=True)
class Circle:
    """Horizontal circle through a piece's start: centre NWU (m), radius (m), peak angular
    speed (rad/s, signed: > 0 counter-clockwise seen from above), speed ramp time (s).

    The angular speed rises and falls with the min-jerk velocity shape over ``ramp_s``, so the
    piece starts and ends at rest with zero acceleration and jerk.
    """

    center_nwu_m: Vec3
    radius_m: float
    omega_rad_s: float
    ramp_s: float


def circle_piece(phase: str, t0_s: float, start_nwu_m: Vec3, psi_rad: float, radius_m: float,
                 speed_m_s: float, turns: float, ramp_s: float, clockwise: bool) -> Piece:
    """A circle of ``turns`` turns through ``start_nwu_m`` whose centre lies ``radius_m`` to the
    south of it (the vehicle starts at the circle's north point)."""
    if not (radius_m > 0.0 and speed_m_s > 0.0 and turns > 0.0 and ramp_s > 0.0):
        raise TrajectoryError("circle: radius_m, speed_m_s, turns and ramp_s must be > 0")
    w = speed_m_s / radius_m
    angle = 2.0 * math.pi * turns
    cruise = angle / w - ramp_s  # the two ramps together cover w * ramp_s of angle
    if cruise < 0.0:  # too few turns for the ramps at this speed: slower peak speed
        w = angle / ramp_s
        cruise = 0.0
    c = (start_nwu_m[0] - radius_m, start_nwu_m[1], start_nwu_m[2])
    circ = Circle(c, radius_m, -w if clockwise else w, ramp_s)
    return Piece(phase, t0_s, cruise + 2.0 * ramp_s, start_nwu_m, start_nwu_m, psi_rad, psi_rad,
                 circ)


def piece_end_nwu_m(p: Piece) -> Vec3:
    """Where a piece ends (NWU, m)."""
    if p.curve is not None:
        return p.curve.sample(p.duration_s, p.duration_s)[0]
    if p.circle is None:
        return p.p1_nwu_m
    return _circle_reference(p.circle, p.duration_s, p.duration_s)[0]


def _circle_angle(c: Circle, tau: float, dur: float) -> tuple[float, float, float, float, float]:
    """Angle from north (rad) and its first four derivatives at tau in [0, dur]."""
    return ramped_phase(c.omega_rad_s, c.ramp_s, tau, dur)


def _circle_reference(c: Circle, tau: float, dur: float) -> tuple[Vec3, Vec3, Vec3, Vec3, Vec3]:
    """Position, velocity, acceleration, jerk and snap (NWU) of a circle piece."""
    a, a1, a2, a3, a4 = _circle_angle(c, tau, dur)
    r = c.radius_m
    ca, sa = math.cos(a), math.sin(a)
    p = (c.center_nwu_m[0] + r * ca, c.center_nwu_m[1] + r * sa, c.center_nwu_m[2])
    v = (-r * sa * a1, r * ca * a1, 0.0)
    acc = (-r * (ca * a1 * a1 + sa * a2), r * (-sa * a1 * a1 + ca * a2), 0.0)
    j = (r * (sa * a1**3 - 3.0 * ca * a1 * a2 - sa * a3),
         r * (-ca * a1**3 - 3.0 * sa * a1 * a2 + ca * a3), 0.0)
    sn = (r * (ca * a1**4 + 6.0 * sa * a1 * a1 * a2 - 3.0 * ca * a2 * a2 - 4.0 * ca * a1 * a3
               - sa * a4),
          r * (sa * a1**4 - 6.0 * ca * a1 * a1 * a2 - 3.0 * sa * a2 * a2 - 4.0 * sa * a1 * a3
               + ca * a4), 0.0)
    return p, v, acc, j, sn


class Trajectory:
    """Time-indexed min-jerk reference (start time 0)."""

    def __init__(self, pieces: list[Piece] | tuple[Piece, ...]) -> None:
        if not pieces:
            raise TrajectoryError("a trajectory needs at least one segment")
        self.pieces: tuple[Piece, ...] = tuple(pieces)
        self._starts = [p.t0_s for p in self.pieces]
        # coefficients per piece: x, y, z, psi -> (x0, a3, a4, a5)
        self._coef = []
        for p in self.pieces:
            row = []
            for i in range(3):
                a = minjerk.coefficients(p.p0_nwu_m[i], p.p1_nwu_m[i], p.duration_s)
                row.append((p.p0_nwu_m[i], *a))
            row.append((p.psi0_rad, *minjerk.coefficients(p.psi0_rad, p.psi1_rad, p.duration_s)))
            self._coef.append(tuple(row))

    @property
    def duration_s(self) -> float:
        return self.pieces[-1].t1_s

    @property
    def phases(self) -> tuple[str, ...]:
        return tuple(p.phase for p in self.pieces)

    @property
    def start_nwu_m(self) -> Vec3:
        return self.pieces[0].p0_nwu_m

    @property
    def end_nwu_m(self) -> Vec3:
        return self.pieces[-1].p1_nwu_m

    def index_at(self, t_s: float) -> int:
        i = bisect.bisect_right(self._starts, t_s) - 1
        return 0 if i < 0 else i

    def phase_at(self, t_s: float) -> str:
        return self.pieces[self.index_at(t_s)].phase

    def reference_at(self, t_s: float) -> Reference:
        """Reference at time t_s (s from the trajectory start), NWU."""
        pieces = self.pieces
        i = bisect.bisect_right(self._starts, t_s) - 1
        if i < 0:
            i = 0
        p = pieces[i]
        tau = t_s - p.t0_s
        if tau < 0.0:
            tau = 0.0
        elif tau > p.duration_s:
            tau = p.duration_s
        if p.circle is not None or p.curve is not None:
            if p.curve is not None:
                pos, vel, acc, jerk, snap = p.curve.sample(tau, p.duration_s)
            else:
                assert p.circle is not None
                pos, vel, acc, jerk, snap = _circle_reference(p.circle, tau, p.duration_s)
            psi = p.psi0_rad
            if psi > _PI or psi < -_PI:
                psi = (psi + _PI) % _TWO_PI - _PI
            if t_s >= self.duration_s or t_s < 0.0:
                return _make_reference(pos, _ZERO3, _ZERO3, _ZERO3, _ZERO3, psi, 0.0, 0.0)
            return _make_reference(pos, vel, acc, jerk, snap, psi, 0.0, 0.0)
        # minjerk.evaluate, inlined for the four axes (this runs every control step)
        t2 = tau * tau
        t3 = t2 * tau
        out = []
        for x0, a3, a4, a5 in self._coef[i]:
            out.append((
                x0 + t3 * (a3 + tau * (a4 + tau * a5)),
                t2 * (3.0 * a3 + tau * (4.0 * a4 + tau * 5.0 * a5)),
                tau * (6.0 * a3 + tau * (12.0 * a4 + tau * 20.0 * a5)),
                6.0 * a3 + tau * (24.0 * a4 + tau * 60.0 * a5),
                24.0 * a4 + tau * 120.0 * a5,
            ))
        x, y, z, w = out
        psi = w[0]
        if psi > _PI or psi < -_PI:
            psi = (psi + _PI) % _TWO_PI - _PI
        if t_s >= self.duration_s or t_s < 0.0:
            z3 = _ZERO3
            return _make_reference((x[0], y[0], z[0]), z3, z3, z3, z3, psi, 0.0, 0.0)
        return _make_reference(
            (x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2]),
            (x[3], y[3], z[3]), (x[4], y[4], z[4]), psi, w[1], w[2],
        )


def _check_point(name: str, p: Vec3) -> Vec3:
    if len(p) != 3 or not all(math.isfinite(v) for v in p):
        raise TrajectoryError(f"{name}: expected 3 finite coordinates, got {p!r}")
    return (float(p[0]), float(p[1]), float(p[2]))


def unwrap_to(psi_from: float, psi_to: float) -> float:
    """psi_to shifted by 2 pi k to be the nearest to psi_from (shortest yaw turn)."""
    return psi_from + frames.wrap_pi(psi_to - psi_from)


MIN_SPEED_SEGMENT_S = 1.0
"""Shortest segment a mean speed may produce (s): a 5 um move at 3 m/s must not become a
2 us min-jerk segment with a mega-g acceleration peak."""
YAW_RATE_MEAN_RAD_S = 0.5
"""Mean yaw rate a speed-given segment allows (rad/s); long yaw turns get longer segments."""


def speed_segment_duration_s(distance_m: float, speed_m_s: float, yaw_change_rad: float = 0.0,
                             min_duration_s: float = MIN_SPEED_SEGMENT_S) -> float:
    """Duration (s) of a min-jerk segment given its mean speed (m/s) along ``distance_m`` (m).

    Bounded below by ``min_duration_s`` and by the yaw change at ``YAW_RATE_MEAN_RAD_S``.
    """
    return max(distance_m / speed_m_s, abs(yaw_change_rad) / YAW_RATE_MEAN_RAD_S, min_duration_s)


def goto_trajectory(start_ned_m: Vec3, target_ned_m: Vec3, *, speed_m_s: float | None = None,
                    duration_s: float | None = None, start_yaw_rad: float = 0.0,
                    yaw_rad: float | None = None,
                    min_duration_s: float = MIN_SPEED_SEGMENT_S) -> Trajectory:
    """One min-jerk segment from ``start_ned_m`` to ``target_ned_m`` (PX4 local NED, m).

    Give ``duration_s`` or ``speed_m_s`` (mean speed along the segment). Yaw in PX4 convention
    (rad, clockwise from north = the paper's psi); ``yaw_rad`` None keeps the start yaw.
    """
    a = _check_point("start_ned_m", start_ned_m)
    b = _check_point("target_ned_m", target_ned_m)
    if (duration_s is None) == (speed_m_s is None):
        raise TrajectoryError("goto: give exactly one of duration_s or speed_m_s")
    if not math.isfinite(start_yaw_rad) or (yaw_rad is not None and not math.isfinite(yaw_rad)):
        raise TrajectoryError("yaw: must be finite")
    psi1 = start_yaw_rad if yaw_rad is None else unwrap_to(start_yaw_rad, yaw_rad)
    if duration_s is None:
        assert speed_m_s is not None
        if not (math.isfinite(speed_m_s) and speed_m_s > 0.0):
            raise TrajectoryError(f"speed_m_s: must be > 0, got {speed_m_s!r}")
        duration_s = speed_segment_duration_s(math.dist(a, b), speed_m_s, psi1 - start_yaw_rad,
                                              min_duration_s)
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise TrajectoryError(f"duration_s: must be > 0, got {duration_s!r}")
    return Trajectory([Piece("goto", 0.0, float(duration_s), frames.ned_to_nwu(a),
                             frames.ned_to_nwu(b), start_yaw_rad, psi1)])
