"""Output mapping: the controller's (u, tau) -> what the autopilot accepts.

``rates`` (default): SET_ATTITUDE_TARGET with body rates and normalized collective thrust.
The paper's generalised torque tau (on phi, theta, psi) becomes a body FLU torque through
``frames.paper_torque_to_torque_flu``; the body angular acceleration it would produce is
``alpha = I^-1 (tau_flu - omega x I omega)``; the autopilot's rate loop, of bandwidth ``b``,
reaches ``omega_dot = b (omega_cmd - omega)``, so ``omega_cmd = omega + alpha / b`` (FLU, then
FRD for MAVLink). Thrust in N -> normalized through the vehicle's thrust curve
(``VehicleParams.normalized_from_thrust``), or a measured hover thrust (PX4 MPC_THR_HOVER)
scaling the linear model.

``actuators``: SET_ACTUATOR_CONTROL_TARGET group 0 with normalized FRD torques and thrust from
the PX4-style mixer's effectiveness (``quadinv_mav.config.mixer``). PX4 >= 1.14 ignores it.

Both record the physical and the normalized values in :class:`Setpoint`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from quadinv_mav import frames
from quadinv_mav.config.mixer import Mixer
from quadinv_mav.config.vehicle import VehicleParams
from quadinv_mav.control.fastinit import fast_constructor
from quadinv_mav.control.types import ControlOutput
from quadinv_mav.offboard.params import OffboardParams

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class Setpoint:
    """One setpoint: physical demand and what goes on the wire (FRD, normalized)."""

    thrust_n: float
    thrust_norm: float
    torque_frd_nm: Vec3
    omega_cmd_frd_rad_s: Vec3
    """Rates mode: the body-rate command; actuators mode: zeros."""
    controls: tuple[float, float, float, float]
    """Actuators mode: (roll, pitch, yaw, thrust) normalized; rates mode: (0, 0, 0, thrust)."""
    saturated: bool = False


_make_setpoint = fast_constructor(Setpoint)
"""Setpoint(...) from every field, without the frozen __init__'s per-field object.__setattr__
(the mapping builds one per control tick)."""


class ThrustModel:
    """Collective thrust N <-> PX4 normalized thrust."""

    def __init__(self, vehicle: VehicleParams, hover_thrust_norm: float = 0.0) -> None:
        self.vehicle = vehicle
        self.hover_override = hover_thrust_norm
        self.hover_norm = hover_thrust_norm or vehicle.hover_thrust_norm

    def normalized(self, thrust_n: float) -> float:
        if self.hover_override:
            return self.hover_override * thrust_n / self.vehicle.weight_n
        return self.vehicle.normalized_from_thrust(thrust_n)

    def thrust_n(self, thrust_norm: float) -> float:
        if self.hover_override:
            return thrust_norm / self.hover_override * self.vehicle.weight_n
        return self.vehicle.thrust_from_normalized(thrust_norm)


def _clamp(v: float, lo: float, hi: float, nan: float = 0.0) -> float:
    """``v`` within [lo, hi]; a NaN becomes ``nan`` (comparisons with NaN are all false, so a
    plain clamp would pass it through to the autopilot)."""
    if v != v:
        return nan
    return lo if v < lo else hi if v > hi else v


class RatesMapper:
    """(u, tau) -> body-rate command and normalized thrust (module docstring)."""

    mode = "rates"

    def __init__(self, vehicle: VehicleParams, params: OffboardParams) -> None:
        self.ixx, self.iyy, self.izz = vehicle.inertia_kg_m2
        b = params.rate_loop_bandwidth_rad_s or params.fallback_bandwidth_rad_s
        self.bandwidth_rad_s: Vec3 = (b, b, b)
        self._inv_b = (1.0 / b, 1.0 / b, 1.0 / b)
        self.max_rp = params.max_roll_pitch_rate_rad_s
        self.max_y = params.max_yaw_rate_rad_s
        self.t_lo = params.thrust_min_norm
        self.t_hi = params.thrust_max_norm
        self.thrust = ThrustModel(vehicle, params.hover_thrust_norm)
        self.hover_norm = self.thrust.normalized(vehicle.weight_n)
        """Thrust sent in place of a NaN (hover rather than a drop)."""

    def set_bandwidth(self, bandwidth_rad_s: Vec3) -> None:
        """Per-axis (roll, pitch, yaw) rate-loop bandwidth, e.g. from the autopilot's gains."""
        if not all(b > 0.0 for b in bandwidth_rad_s):
            raise ValueError(f"rate-loop bandwidth must be > 0, got {bandwidth_rad_s!r}")
        self.bandwidth_rad_s = bandwidth_rad_s
        self._inv_b = (1.0 / bandwidth_rad_s[0], 1.0 / bandwidth_rad_s[1],
                       1.0 / bandwidth_rad_s[2])

    def map(self, out: ControlOutput, eta_rad: Vec3, omega_frd_rad_s: Vec3) -> Setpoint:
        tau_flu = frames.paper_torque_to_torque_flu(eta_rad[0], eta_rad[1], eta_rad[2], out.tau_nm)
        wx, wy, wz = frames.frd_to_flu(omega_frd_rad_s)
        ix, iy, iz = self.ixx, self.iyy, self.izz
        # omega x (I omega), FLU
        gx = wy * iz * wz - wz * iy * wy
        gy = wz * ix * wx - wx * iz * wz
        gz = wx * iy * wy - wy * ix * wx
        ax = (tau_flu[0] - gx) / ix
        ay = (tau_flu[1] - gy) / iy
        az = (tau_flu[2] - gz) / iz
        ib = self._inv_b
        cmd_flu = (wx + ax * ib[0], wy + ay * ib[1], wz + az * ib[2])
        c = (_clamp(cmd_flu[0], -self.max_rp, self.max_rp),
             _clamp(cmd_flu[1], -self.max_rp, self.max_rp),
             _clamp(cmd_flu[2], -self.max_y, self.max_y))
        t_raw = self.thrust.normalized(out.thrust_n)
        t = _clamp(t_raw, self.t_lo, self.t_hi, self.hover_norm)
        sat = c != cmd_flu or t != t_raw  # a NaN never equals itself: counted as saturated
        return _make_setpoint(out.thrust_n, t, frames.flu_to_frd(tau_flu),
                              frames.flu_to_frd(c), (0.0, 0.0, 0.0, t), sat)

    def hold(self, thrust_norm: float) -> Setpoint:
        """Zero body rates at the given thrust (level hover without state)."""
        return Setpoint(self.thrust.thrust_n(thrust_norm), thrust_norm, ZERO3, ZERO3,
                        (0.0, 0.0, 0.0, thrust_norm))


class ActuatorsMapper:
    """(u, tau) -> normalized (roll, pitch, yaw, thrust) through the mixer's effectiveness."""

    mode = "actuators"

    def __init__(self, vehicle: VehicleParams, params: OffboardParams) -> None:
        self.mixer = Mixer(vehicle)
        self.t_lo = params.thrust_min_norm
        self.t_hi = params.thrust_max_norm
        self.thrust = ThrustModel(vehicle, params.hover_thrust_norm)
        self.hover_norm = self.thrust.normalized(vehicle.weight_n)

    def map(self, out: ControlOutput, eta_rad: Vec3, omega_frd_rad_s: Vec3) -> Setpoint:
        tau_flu = frames.paper_torque_to_torque_flu(eta_rad[0], eta_rad[1], eta_rad[2], out.tau_nm)
        tau_frd = frames.flu_to_frd(tau_flu)
        r, p, y, t_raw = self.mixer.normalized_from_physical(tau_frd, out.thrust_n)
        rc, pc, yc = _clamp(r, -1.0, 1.0), _clamp(p, -1.0, 1.0), _clamp(y, -1.0, 1.0)
        t = _clamp(t_raw, self.t_lo, self.t_hi, self.hover_norm)
        sat = (rc, pc, yc, t) != (r, p, y, t_raw)
        return _make_setpoint(out.thrust_n, t, tau_frd, ZERO3, (rc, pc, yc, t), sat)

    def hold(self, thrust_norm: float) -> Setpoint:
        return Setpoint(self.thrust.thrust_n(thrust_norm), thrust_norm, ZERO3, ZERO3,
                        (0.0, 0.0, 0.0, thrust_norm))


Mapper = RatesMapper | ActuatorsMapper


def make_mapper(mode: str, vehicle: VehicleParams, params: OffboardParams) -> Mapper:
    if mode == "rates":
        return RatesMapper(vehicle, params)
    if mode == "actuators":
        return ActuatorsMapper(vehicle, params)
    raise ValueError(f"output mode {mode!r}: expected rates or actuators")


def finite_output(out: ControlOutput) -> bool:
    isf, tau = math.isfinite, out.tau_nm
    return isf(out.thrust_n) and isf(tau[0]) and isf(tau[1]) and isf(tau[2])
