"""Pipeline stage 1: telemetry samples -> :class:`StateEstimate` at the flight's time t.

Today the estimate is the newest sample of each stream (``TelemetryTracker``: position and
velocity NED from LOCAL_POSITION_NED / ODOMETRY, attitude q_ned_frd and body rates FRD from
ATTITUDE_QUATERNION / HIGHRES_IMU), converted once to the controller's frame (NWU/FLU, the
paper's angles) through ``quadinv_mav.frames``. This is the place of a telemetry gate (reject
non-finite or implausible samples, hold the last good one) and of a predictor (the state
forward to the instant the setpoint acts): stages with the same input and output types, put
between :func:`latest_estimate` and the controller. No clock, no I/O: ``t_s`` is passed in.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

from quadinv_mav import frames
from quadinv_mav.control.fastinit import fast_constructor
from quadinv_mav.control.types import State

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
_new = tuple.__new__
_make_state = fast_constructor(State)


def state_from_ned(pos_ned_m: Vec3, vel_ned_m_s: Vec3, q_ned_frd: Quat,
                   omega_frd_rad_s: Vec3) -> State:
    """The controller's state (NWU position and velocity, the paper's angles and their
    rates) from a NED/FRD sample."""
    eta = frames.q_ned_frd_to_paper_angles(q_ned_frd)
    eta_dot = frames.omega_frd_to_paper_rates(eta[0], eta[1], eta[2], omega_frd_rad_s)
    return _make_state(frames.ned_to_nwu(pos_ned_m), frames.ned_to_nwu(vel_ned_m_s), eta, eta_dot)


class TelemetrySamples(Protocol):
    """The newest samples (``TelemetryTracker`` and the MAVSDK backend's subclass)."""

    pos_ned_m: Vec3 | None
    q_ned_frd: Quat | None
    omega_frd_rad_s: Vec3

    @property
    def has_state(self) -> bool: ...

    def age_s(self, now: float) -> float: ...

    def tilt_rad(self) -> float: ...

    def state(self) -> State: ...


class StateEstimate(NamedTuple):
    """The vehicle's state as the controller and the safety supervisor see it at ``t_s``."""

    t_s: float
    """Flight-clock time the estimate is for, s."""
    age_s: float
    """Age of the older of position and attitude at ``t_s``, s (inf before both arrived)."""
    pos_ned_m: Vec3 | None
    """Position NED, m (None before the first position sample)."""
    omega_frd_rad_s: Vec3
    """Body rates FRD, rad/s."""
    tilt_rad: float
    """Angle between body z and world z (0 level)."""
    state: State | None
    """The controller's state (NWU, paper angles, their rates); None until position and
    attitude both arrived."""
    sample_age_s: float = math.nan
    """Age of the older sample in the autopilot's time (offboard/predict.py), s; NaN where
    not measured."""
    horizon_s: float = 0.0
    """How far the state was predicted forward to ``t_s`` (0: the samples as they are), s."""


def latest_estimate(samples: TelemetrySamples, t_s: float) -> StateEstimate:
    """The estimate from the newest samples (no gating, no prediction yet)."""
    # tuple.__new__: the NamedTuple without its generated __new__ (half the cost, per tick)
    return _new(StateEstimate, (t_s, samples.age_s(t_s), samples.pos_ned_m,
                                samples.omega_frd_rad_s, samples.tilt_rad(),
                                samples.state() if samples.has_state else None,
                                math.nan, 0.0))
