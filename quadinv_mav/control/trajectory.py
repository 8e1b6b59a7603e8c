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
from quadinv_mav.control.types import Reference, Vec3
from quadinv_mav.errors import QuadinvError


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
        i = self.index_at(t_s)
        p = self.pieces[i]
        tau = t_s - p.t0_s
        if tau < 0.0:
            tau = 0.0
        elif tau > p.duration_s:
            tau = p.duration_s
        cx, cy, cz, cp = self._coef[i]
        x = minjerk.evaluate(cx[0], cx[1], cx[2], cx[3], tau)
        y = minjerk.evaluate(cy[0], cy[1], cy[2], cy[3], tau)
        z = minjerk.evaluate(cz[0], cz[1], cz[2], cz[3], tau)
        w = minjerk.evaluate(cp[0], cp[1], cp[2], cp[3], tau)
        if t_s >= self.duration_s or t_s < 0.0:
            z0 = (0.0, 0.0, 0.0)
            return Reference((x[0], y[0], z[0]), z0, z0, z0, z0, frames.wrap_pi(w[0]), 0.0, 0.0)
        return Reference(
            (x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2]),
            (x[3], y[3], z[3]), (x[4], y[4], z[4]), frames.wrap_pi(w[0]), w[1], w[2],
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
