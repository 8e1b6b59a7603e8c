"""Pipeline stage 1b: the estimate predicted forward over the telemetry's age (latency).

A telemetry sample describes the vehicle at the autopilot's time of the sample
(``time_boot_ms``), not at the flight's time ``t`` of the control tick. Its age is
``autopilot_now(t) - t_sample``: exact in lockstep (the flight's clock *is* the autopilot's
time, from the tick acknowledgements), and on the wall clock measured against the freshest
sample seen (:class:`AutopilotClock`: the link's minimum latency is invisible to one-way
timestamps, what exceeds it - queueing, jitter, a delayed link - is measured).

:func:`predict` integrates the vehicle model from the sample to ``t`` with the setpoints the
flight sent in between (:class:`CommandHistory`), in NED/FRD:

* rates mode: each body rate follows its command at the rate loop's bandwidth ``b`` (the
  same first-order model the rates mapping inverts, offboard/output.py):
  ``omega' = b (omega_cmd - omega)``; actuators mode: ``omega' = I^-1 (tau - omega x I omega)``;
* attitude ``q' = q (x) (0, omega) / 2``;
* ``v' = g e_down + R(q) (0, 0, -T) / m - (k_lin v + k_quad |v| v) / m``, with ``T`` the
  thrust the normalized command gives (the mapping's thrust model), ``p' = v``.

Semi-implicit Euler in steps of at most ``STEP_S``. Pure: no clock, no I/O. With a zero age
the estimate is returned unchanged (bit for bit), so a flight without latency is the flight
it was. The age is capped at ``max_horizon_s``: beyond it the supervisor's stale-telemetry
rule acts, not a long open-loop extrapolation.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, NamedTuple

from quadinv_mav import frames
from quadinv_mav.config.vehicle import VehicleParams
from quadinv_mav.offboard.estimate import StateEstimate, state_from_ned
from quadinv_mav.offboard.output import Setpoint, ThrustModel

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
_new = tuple.__new__

STEP_S = 0.004
"""Longest integration step, s (one 250 Hz control period)."""
HISTORY = 256
"""Setpoints kept (about 1 s at 250 Hz; more than any horizon the cap allows)."""


class Command(NamedTuple):
    t_s: float
    """Flight time the setpoint was sent (it acts from then), s."""
    thrust_norm: float
    omega_cmd_frd_rad_s: Vec3
    torque_frd_nm: Vec3


class CommandHistory:
    """The setpoints sent, newest last (bounded)."""

    def __init__(self) -> None:
        self.items: deque[Command] = deque(maxlen=HISTORY)

    def add(self, t_s: float, sp: Setpoint) -> None:
        self.items.append(_new(Command, (t_s, sp.thrust_norm, sp.omega_cmd_frd_rad_s,
                                         sp.torque_frd_nm)))

    def clear(self) -> None:
        self.items.clear()


class AutopilotClock:
    """The autopilot's time (s) at a flight time ``t``: the flight's own clock in lockstep,
    otherwise ``t - offset`` with ``offset`` the smallest ``arrival - sample time`` seen,
    forgotten at ``drift_s_per_s`` so that a drifting clock or a changed link is followed."""

    def __init__(self, lockstep: bool, drift_s_per_s: float = 1e-3) -> None:
        self.lockstep = lockstep
        self.drift = drift_s_per_s
        self.offset_s = math.inf
        self._t_last = 0.0

    def observe(self, arrival_s: float, sample_s: float) -> None:
        if self.lockstep:
            return
        if math.isfinite(self.offset_s):
            self.offset_s += self.drift * max(0.0, arrival_s - self._t_last)
        self._t_last = arrival_s
        self.offset_s = min(self.offset_s, arrival_s - sample_s)

    def now(self, t_s: float) -> float:
        if self.lockstep:
            return t_s
        return t_s - self.offset_s if math.isfinite(self.offset_s) else math.nan


class PredictModel(NamedTuple):
    """What the prediction needs of the vehicle and of the autopilot's loops."""

    mass_kg: float
    inertia_kg_m2: Vec3
    gravity_m_s2: float
    linear_drag_n_s_m: float
    quadratic_drag_n_s2_m2: float
    thrust: ThrustModel
    max_horizon_s: float


def model_for(vehicle: VehicleParams, thrust: ThrustModel, max_horizon_s: float) -> PredictModel:
    return PredictModel(vehicle.mass_kg, vehicle.inertia_kg_m2, vehicle.gravity_m_s2,
                        vehicle.linear_drag_n_s_m, vehicle.quadratic_drag_n_s2_m2, thrust,
                        max_horizon_s)


def _quat_step(q: Quat, w: Vec3, h: float) -> Quat:
    """q (x) exp(w h / 2), normalized (w body FRD rad/s, h s)."""
    wx, wy, wz = w
    n = math.sqrt(wx * wx + wy * wy + wz * wz)
    if n * h < 1e-12:
        return q
    a = 0.5 * n * h
    s = math.sin(a) / n
    dw, dx, dy, dz = math.cos(a), wx * s, wy * s, wz * s
    qw, qx, qy, qz = q
    return frames.quat_normalize((qw * dw - qx * dx - qy * dy - qz * dz,
                                  qw * dx + qx * dw + qy * dz - qz * dy,
                                  qw * dy - qx * dz + qy * dw + qz * dx,
                                  qw * dz + qx * dy - qy * dx + qz * dw))


def _command_at(cmds: deque[Command], t: float, i: int) -> tuple[Command | None, int]:
    """The command acting at ``t`` (the newest sent at or before it), scanning from ``i``."""
    cur = None if i == 0 else cmds[i - 1]
    n = len(cmds)
    while i < n and cmds[i].t_s <= t + 1e-9:
        cur = cmds[i]
        i += 1
    return cur, i


def predict(est: StateEstimate, vel_ned_m_s: Vec3, q_ned_frd: Quat, sample_t_s: float,
            horizon_s: float, history: CommandHistory, m: PredictModel,
            bandwidth_rad_s: Vec3 | None, ground_z_ned_m: float | None = None) -> StateEstimate:
    """``est``'s samples (of flight time ``sample_t_s``) moved forward by ``horizon_s``
    (capped at the model's ``max_horizon_s``) under the setpoints sent since; its
    ``horizon_s`` says how far. ``vel_ned_m_s`` and ``q_ned_frd``: the samples' velocity and
    attitude; ``bandwidth_rad_s``: the rate loop's per axis (rates mode), None in actuators
    mode; ``ground_z_ned_m``: the ground while the vehicle stands on it (it cannot sink, and
    with thrust below its weight it rests level, yaw kept, as SIH models it), None in the air."""
    horizon = min(horizon_s, m.max_horizon_s)
    if not horizon > 0.0 or est.pos_ned_m is None or est.state is None:
        return est
    t = sample_t_s
    cmds = history.items
    i = 0
    while i < len(cmds) and cmds[i].t_s <= t - STEP_S * 64:
        i += 1  # skip what is far older than the sample (the history is bounded anyway)
    px, py, pz = est.pos_ned_m
    vx, vy, vz = vel_ned_m_s
    q = q_ned_frd
    wx, wy, wz = est.omega_frd_rad_s
    ix, iy, iz = m.inertia_kg_m2
    b = bandwidth_rad_s
    g, mass = m.gravity_m_s2, m.mass_kg
    kl, kq = m.linear_drag_n_s_m / mass, m.quadratic_drag_n_s2_m2 / mass
    left = horizon
    while left > 1e-9:
        cmd, i = _command_at(cmds, t, i)
        nxt = cmds[i].t_s if i < len(cmds) else math.inf
        h = min(left, STEP_S, max(nxt - t, 1e-6))
        if cmd is None:
            thrust_n = mass * g  # nothing sent yet: hover
            ax = ay = az = 0.0
        else:
            thrust_n = m.thrust.thrust_n(cmd.thrust_norm)
            if b is not None:  # exact over the step (b h may exceed 2: a stiff loop)
                c = cmd.omega_cmd_frd_rad_s
                ax = (c[0] - wx) * (1.0 - math.exp(-b[0] * h)) / h
                ay = (c[1] - wy) * (1.0 - math.exp(-b[1] * h)) / h
                az = (c[2] - wz) * (1.0 - math.exp(-b[2] * h)) / h
            else:
                tq = cmd.torque_frd_nm
                hx, hy, hz = ix * wx, iy * wy, iz * wz
                ax = (tq[0] - (wy * hz - wz * hy)) / ix
                ay = (tq[1] - (wz * hx - wx * hz)) / iy
                az = (tq[2] - (wx * hy - wy * hx)) / iz
        fx, fy, fz = frames.frd_to_ned(q, (0.0, 0.0, -thrust_n / mass))
        sp = math.sqrt(vx * vx + vy * vy + vz * vz)
        d = kl + kq * sp
        vx += h * (fx - d * vx)
        vy += h * (fy - d * vy)
        vz += h * (fz + g - d * vz)
        px, py, pz = px + h * vx, py + h * vy, pz + h * vz
        wx, wy, wz = wx + h * ax, wy + h * ay, wz + h * az
        q = _quat_step(q, (wx, wy, wz), h)
        if ground_z_ned_m is not None and pz >= ground_z_ned_m:
            pz, vz = ground_z_ned_m, min(vz, 0.0)
            qw, qx, qy, qz = q
            if thrust_n < mass * g * (1.0 - 2.0 * (qx * qx + qy * qy)):
                yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
                q = (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))
                vx = vy = vz = wx = wy = wz = 0.0
        t += h
        left -= h
    pos, vel, w = (px, py, pz), (vx, vy, vz), (wx, wy, wz)
    _w, x, y, _z = q
    tilt = math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))
    return _new(StateEstimate, (est.t_s, est.age_s, pos, w, tilt,
                                state_from_ned(pos, vel, q, w), est.sample_age_s, horizon))


class LatencyPredictor:
    """The stage as the sequencer uses it: ``sent`` after every setpoint, ``estimate`` on
    every controlled tick (``samples``: the TelemetryTracker's newest samples)."""

    def __init__(self, model: PredictModel, lockstep: bool, mapper: Any) -> None:
        self.model = model
        self.mapper = mapper
        """The output mapping: its rate-loop bandwidth (set from the autopilot's gains
        before the flight) is the prediction's; an actuators mapping has none."""
        self.clock = AutopilotClock(lockstep)
        self.history = CommandHistory()

    def sent(self, t_s: float, sp: Setpoint) -> None:
        self.history.add(t_s, sp)

    def estimate(self, samples: Any, est: StateEstimate,
                 ground_z_ned_m: float | None) -> StateEstimate:
        """``est`` predicted over its samples' age (``ground_z_ned_m``: the ground's height
        until the vehicle lifted off, offboard/ground.py; None in the air)."""
        pos_s, att_s = samples.pos_sample_s, samples.att_sample_s
        if est.state is None or not (math.isfinite(pos_s) and math.isfinite(att_s)):
            return est
        clock = self.clock
        clock.observe(samples.t_pos_s, pos_s)
        ap_now = clock.now(est.t_s)
        if not math.isfinite(ap_now):
            return est
        age = ap_now - min(pos_s, att_s)
        if not age > 0.0:
            return est._replace(sample_age_s=max(age, 0.0))
        out = predict(est, samples.vel_ned_m_s, samples.q_ned_frd, est.t_s - age, age,
                      self.history, self.model, getattr(self.mapper, "bandwidth_rad_s", None),
                      ground_z_ned_m)
        return out._replace(sample_age_s=age)


def predictor_for(vehicle: VehicleParams, mapper: Any, max_horizon_s: float,
                  lockstep: bool) -> LatencyPredictor | None:
    """The stage for a flight (None when ``max_horizon_s`` is 0: off)."""
    if max_horizon_s <= 0.0:
        return None
    return LatencyPredictor(model_for(vehicle, mapper.thrust, max_horizon_s), lockstep, mapper)
