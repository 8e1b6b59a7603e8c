"""Remote commands (``VehicleCommander.submit``): the trajectory of a command, and the checks
that reject it before anything changes (geofence, altitude, more tilt or thrust than the
vehicle has). Pure: the flight applies an accepted trajectory atomically."""

from __future__ import annotations

import math

from quadinv_mav import frames
from quadinv_mav.config.vehicle import VehicleParams
from quadinv_mav.control.mission import mission_from_mapping
from quadinv_mav.control.trajectory import Trajectory, goto_trajectory
from quadinv_mav.offboard.interfaces import Command, GotoCommand, HoldCommand, MissionCommand
from quadinv_mav.offboard.params import OffboardParams

Vec3 = tuple[float, float, float]

TILT_MARGIN = 0.8
"""A commanded trajectory may need at most this share of ``max_tilt_deg`` (tracking adds)."""
THRUST_MARGIN = 0.8
"""... and at most this share of the motors' thrust (the attitude loop needs the rest)."""
_RAMP_SAMPLES = 24
"""Samples of each speed ramp of a circle piece for the speed check."""
_MINJERK_ACCEL_PEAKS = (0.5 - math.sqrt(3.0) / 6.0, 0.5 + math.sqrt(3.0) / 6.0)
"""Where a min-jerk move's acceleration peaks, as fractions of its duration."""


def command_trajectory(command: Command, here_ned_m: Vec3, psi_rad: float) -> Trajectory | None:
    """The trajectory a Hold / Goto / Mission command flies from here (None: not one of
    those); raises QuadinvError when the command cannot be flown."""
    if isinstance(command, HoldCommand):
        return goto_trajectory(here_ned_m, here_ned_m, duration_s=1.0, start_yaw_rad=psi_rad)
    if isinstance(command, GotoCommand):
        if command.speed_m_s is None and command.duration_s is None:
            speed: float | None = 1.0
        else:
            speed = command.speed_m_s
        yaw = None if command.yaw_deg is None else math.radians(command.yaw_deg)
        return goto_trajectory(here_ned_m, command.position_ned_m, speed_m_s=speed,
                               duration_s=command.duration_s, start_yaw_rad=psi_rad,
                               yaw_rad=yaw)
    if isinstance(command, MissionCommand):
        return mission_from_mapping(command.mission).trajectory(here_ned_m, psi_rad)
    return None


def _fence_points(traj: Trajectory, center_nwu_m: Vec3) -> list[Vec3]:
    """Points (NWU, m) whose being inside a convex fence centred on ``center_nwu_m`` means
    ``traj`` is: a straight piece's two ends; for a circle piece, the points of its horizontal
    circle nearest to and farthest from the centre."""
    home = center_nwu_m
    pts: list[Vec3] = []
    for p in traj.pieces:
        c = p.circle
        if c is None:
            pts += [p.p0_nwu_m, p.p1_nwu_m]
            continue
        dx, dy = c.center_nwu_m[0] - home[0], c.center_nwu_m[1] - home[1]
        d = math.hypot(dx, dy)
        ux, uy = (dx / d, dy / d) if d > 0.0 else (1.0, 0.0)
        for k in (-1.0, 1.0):
            pts.append((c.center_nwu_m[0] + k * c.radius_m * ux,
                        c.center_nwu_m[1] + k * c.radius_m * uy, c.center_nwu_m[2]))
    return pts


def _accel_peak_times(traj: Trajectory) -> list[float]:
    """Times (s) at which ``traj``'s acceleration is largest: each straight piece's two
    peaks; a circle piece's speed ramps (sampled) and its cruise (centripetal, constant)."""
    out: list[float] = []
    for p in traj.pieces:
        c = p.circle
        if c is None:
            out += [p.t0_s + p.duration_s * f for f in _MINJERK_ACCEL_PEAKS]
            continue
        ramp = min(c.ramp_s, p.duration_s / 2.0)
        for i in range(_RAMP_SAMPLES + 1):
            f = ramp * i / _RAMP_SAMPLES
            out += [p.t0_s + f, p.t1_s - f]
        out.append(p.t0_s + p.duration_s / 2.0)
    return out


def outside_fence(traj: Trajectory, home_ned_m: Vec3, p: OffboardParams) -> str:
    """Why ``traj`` leaves the geofence or the altitude limit, or "". The fence (a disc
    around home, a ceiling) is convex and a straight min-jerk piece stays on the segment
    between its ends: its two ends decide. A circle piece is sampled."""
    home = home_ned_m
    for q in map(frames.nwu_to_ned, _fence_points(traj, frames.ned_to_nwu(home))):
        if math.hypot(q[0] - home[0], q[1] - home[1]) > p.geofence_radius_m:
            return f"outside the geofence ({p.geofence_radius_m:g} m from the start)"
        if home[2] - q[2] > p.max_altitude_m:
            return f"above the altitude limit ({p.max_altitude_m:g} m)"
    return ""


def too_fast(traj: Trajectory, v: VehicleParams, p: OffboardParams) -> str:
    """Why ``traj`` cannot be flown (its reference needs more tilt than TILT_MARGIN of the
    tilt that aborts the mission, or more thrust than THRUST_MARGIN of the motors'), or
    "". Checked at each straight piece's two acceleration peaks (a min-jerk move's
    acceleration peaks at 0.211 and 0.789 of it) and along each circle piece."""
    g = v.gravity_m_s2
    tilt_max = math.radians(p.max_tilt_deg) * TILT_MARGIN
    acc_max = THRUST_MARGIN * 4.0 * v.motor_max_thrust_n / v.mass_kg
    for t in _accel_peak_times(traj):
        a = traj.reference_at(t).acc_nwu_m_s2
        up = a[2] + g  # the specific force the thrust must give, NWU (z up)
        horiz = math.hypot(a[0], a[1])
        tilt = math.atan2(horiz, up)
        if tilt > tilt_max or math.hypot(horiz, up) > acc_max:
            return (f"too fast to fly: the reference needs a tilt of {math.degrees(tilt):.0f}"
                    f" deg and {math.hypot(horiz, up):.1f} m/s^2 of thrust (limits "
                    f"{math.degrees(tilt_max):.0f} deg, {acc_max:.1f} m/s^2): slow it down")
    return ""
