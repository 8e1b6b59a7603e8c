"""Pipeline stage: the hover thrust learnt in flight (a wrong mass or thrust curve corrected).

The output mapping turns the law's thrust (N, for the config's mass) into PX4's normalized
thrust through the hover thrust: ``T_norm = h u / (m g)`` (offboard/output.py ThrustModel). A
wrong mass or thrust curve makes every thrust, and so every horizontal acceleration, wrong by
the same factor (sih_quadx on a 3 m/s circle with the flown mass x1.25: 39 mm RMS instead of
1.4 mm). This stage runs PX4's hover thrust estimator (quadinv_mav/estimation/hover_thrust.py,
``mc_hover_thrust_estimator``) on the specific force along body -z (HIGHRES_IMU) against the
normalized thrust sent, and gives the mapping its estimate.

The measurement is the thrust's share of the specific force: the accelerometer's -z less the
config's drag along body z (``F = -(k_lin + k_quad |v|) v``, rotated into FRD), which on a
3 m/s circle of the SIH quadx otherwise biased the estimate by 1.2 %.

It starts from the prior (the config's hover thrust), fuses only in the air (after lift-off)
and below HTE_VZ_THR of vertical speed, once per new IMU sample; an estimate outside
``[prior / 2, prior * 2]`` is implausible and falls back to the prior. Pure: no clock, no I/O.
"""

from __future__ import annotations

import math
from typing import Any

from quadinv_mav import frames
from quadinv_mav.estimation.hover_thrust import (
    HoverThrustParams,
    HoverThrustState,
    initial_state,
    update,
)

MAX_DT_S = 0.1
"""A gap between IMU samples longer than this restarts the step (no fusion across it)."""


class HoverThrustStage:
    def __init__(self, prior_norm: float, drag_per_kg: tuple[float, float] = (0.0, 0.0),
                 params: HoverThrustParams | None = None) -> None:
        """``drag_per_kg``: the config's (linear N s/m, quadratic N s^2/m^2) drag over the
        mass."""
        self.prior = prior_norm
        self.drag = drag_per_kg
        self.p = params = params or HoverThrustParams()
        self.state: HoverThrustState = initial_state(prior_norm, params)
        self.fused = 0
        """IMU samples fused so far."""
        self.fallbacks = 0
        """Times an implausible estimate was replaced by the prior."""
        self._t_imu = math.nan

    @property
    def hover_norm(self) -> float:
        return self.state.hover_thrust

    def step(self, samples: Any, thrust_norm: float | None, airborne: bool) -> float:
        """Fuse the newest IMU sample of ``samples`` (the tracker: ``t_imu_s``,
        ``accel_frd_m_s2``, ``vel_ned_m_s``) against ``thrust_norm`` (the setpoint acting
        since the last sample); the hover thrust to use."""
        t = samples.t_imu_s
        if t == self._t_imu:
            return self.state.hover_thrust
        dt = t - self._t_imu
        self._t_imu = t
        vz = samples.vel_ned_m_s[2]
        if not (airborne and thrust_norm is not None and 0.0 < dt <= MAX_DT_S
                and abs(vz) < self.p.vz_threshold_m_s):
            return self.state.hover_thrust
        kl, kq = self.drag
        v = samples.vel_ned_m_s
        q = samples.q_ned_frd
        f_up = -samples.accel_frd_m_s2[2]
        if q is not None and (kl or kq):
            sp = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
            d = kl + kq * sp
            qw, qx, qy, qz = q
            drag_z = frames.frd_to_ned((qw, -qx, -qy, -qz), (-d * v[0], -d * v[1], -d * v[2]))[2]
            f_up += drag_z  # a = (-T e_z + F_drag) / m in FRD: T / m = -a_z + F_drag_z / m
        s = update(self.state, dt, thrust_norm, f_up, self.p)
        self.fused += 1
        if not (0.5 * self.prior <= s.hover_thrust <= 2.0 * self.prior):
            s = initial_state(self.prior, self.p)
            self.fallbacks += 1
        self.state = s
        return s.hover_thrust
