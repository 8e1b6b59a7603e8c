"""Piecewise min-jerk reference trajectories in the controller frame (NWU, paper yaw).

A :class:`Trajectory` is a sequence of :class:`Piece` (move, hover or land), each a min-jerk
segment in x, y, z and yaw (hover: constant). ``reference_at(t_s)`` gives the flat-output
:class:`~quadinv_mav.control.types.Reference` with derivatives up to snap; before the start it
holds the start, after the end the last point.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from quadinv_mav import frames
from quadinv_mav.control import minjerk
from quadinv_mav.control.types import Reference, Vec3
from quadinv_mav.errors import QuadinvError

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_ZERO3 = (0.0, 0.0, 0.0)


def _reference_factory() -> Callable[..., Reference]:
    """Positional Reference constructor that skips the frozen dataclass ``__init__`` (3x faster)."""
    setters = [getattr(Reference, f.name).__set__ for f in dataclasses.fields(Reference)]
    if len(setters) != 8:  # types.py grew fields: use the plain constructor
        return Reference
    new = object.__new__
    s0, s1, s2, s3, s4, s5, s6, s7 = setters

    def make(a: Any, b: Any, c: Any, d: Any, e: Any, f: Any, g: Any, h: Any) -> Reference:
        o = new(Reference)
        s0(o, a)
        s1(o, b)
        s2(o, c)
        s3(o, d)
        s4(o, e)
        s5(o, f)
        s6(o, g)
        s7(o, h)
        return o

    return make


_make_reference = _reference_factory()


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

    @property
    def t1_s(self) -> float:
        return self.t0_s + self.duration_s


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


def goto_trajectory(start_ned_m: Vec3, target_ned_m: Vec3, *, speed_m_s: float | None = None,
                    duration_s: float | None = None, start_yaw_rad: float = 0.0,
                    yaw_rad: float | None = None, min_duration_s: float = 1.0) -> Trajectory:
    """One min-jerk segment from ``start_ned_m`` to ``target_ned_m`` (PX4 local NED, m).

    Give ``duration_s`` or ``speed_m_s`` (mean speed along the segment). Yaw in PX4 convention
    (rad, clockwise from north = the paper's psi); ``yaw_rad`` None keeps the start yaw.
    """
    a = _check_point("start_ned_m", start_ned_m)
    b = _check_point("target_ned_m", target_ned_m)
    if (duration_s is None) == (speed_m_s is None):
        raise TrajectoryError("goto: give exactly one of duration_s or speed_m_s")
    if duration_s is None:
        assert speed_m_s is not None
        if not (math.isfinite(speed_m_s) and speed_m_s > 0.0):
            raise TrajectoryError(f"speed_m_s: must be > 0, got {speed_m_s!r}")
        duration_s = max(math.dist(a, b) / speed_m_s, min_duration_s)
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise TrajectoryError(f"duration_s: must be > 0, got {duration_s!r}")
    if not math.isfinite(start_yaw_rad) or (yaw_rad is not None and not math.isfinite(yaw_rad)):
        raise TrajectoryError("yaw: must be finite")
    psi1 = start_yaw_rad if yaw_rad is None else unwrap_to(start_yaw_rad, yaw_rad)
    return Trajectory([Piece("goto", 0.0, float(duration_s), frames.ned_to_nwu(a),
                             frames.ned_to_nwu(b), start_yaw_rad, psi1)])
