"""Pipeline stage 2: the reference at the flight's time t (the trajectory being flown).

A :class:`ReferenceStage` holds one trajectory (the mission's, a remote command's, or the
landing descent) with the flight-clock time it started at. ``at(t_s)`` gives the controller's
:class:`~quadinv_mav.control.types.Reference` (NWU, m, m/s, ... rad) and the same position in
NED for the record. In lockstep the trajectory time is rounded to whole milliseconds so that
the same mission time gives bit-identical references in every run. Pure: ``t_s`` is passed in.
"""

from __future__ import annotations

from typing import NamedTuple

from quadinv_mav import frames
from quadinv_mav.control.trajectory import Trajectory
from quadinv_mav.control.types import Reference

Vec3 = tuple[float, float, float]
_new = tuple.__new__


def since(t_s: float, t0_s: float, *, lockstep: bool) -> float:
    """``t_s - t0_s``; in lockstep exactly the whole milliseconds between them."""
    d = t_s - t0_s
    return round(d * 1e3) * 1e-3 if lockstep else d


class ReferenceSample(NamedTuple):
    t_traj_s: float
    """Time into the trajectory, s."""
    ref: Reference
    ref_ned_m: Vec3
    """The reference position in NED, m."""
    trajectory: Trajectory

    @property
    def segment(self) -> str:
        """The mission segment's name at this time (progress lines, MQTT)."""
        return self.trajectory.phase_at(self.t_traj_s)

    @property
    def within(self) -> bool:
        """The trajectory has not ended yet."""
        return self.t_traj_s <= self.trajectory.duration_s


class ReferenceStage:
    """The trajectory being flown and when it started (flight clock, s)."""

    def __init__(self, trajectory: Trajectory, t0_s: float, *, is_mission: bool,
                 lockstep: bool) -> None:
        self.trajectory = trajectory
        self.t0_s = t0_s
        self.is_mission = is_mission
        """The mission's own trajectory (its samples count in the tracking figures; its end
        completes the mission), not a remote command's or the landing descent."""
        self.lockstep = lockstep

    def elapsed(self, t_s: float) -> float:
        """Time into the trajectory at flight time ``t_s`` (:func:`since`)."""
        d = t_s - self.t0_s
        return round(d * 1e3) * 1e-3 if self.lockstep else d

    def ended(self, t_s: float) -> bool:
        return self.elapsed(t_s) >= self.trajectory.duration_s

    def at(self, t_s: float) -> ReferenceSample:
        return self.sample(self.elapsed(t_s))

    def sample(self, t_traj_s: float) -> ReferenceSample:
        """The reference ``t_traj_s`` into the trajectory (:meth:`elapsed` of the tick)."""
        ref = self.trajectory.reference_at(t_traj_s)
        # tuple.__new__: the NamedTuple without its generated __new__ (half the cost, per tick)
        return _new(ReferenceSample,
                    (t_traj_s, ref, frames.nwu_to_ned(ref.pos_nwu_m), self.trajectory))
