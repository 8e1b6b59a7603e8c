"""The emulated autopilot core: commander + PX4-like control cascade + mixer + physics.

No sockets and no clocks: :meth:`Autopilot.step` advances simulated time by one physics step
(integer microseconds, so lockstep runs are bit-for-bit deterministic). Outer loops (mode
logic, position and attitude control) run at ``outer_rate_hz`` (250 Hz, PX4's attitude rate),
the rate loop, mixer and physics at the physics rate (1 kHz, PX4's gyro rate).
"""

from __future__ import annotations

import dataclasses
import math
import random
from typing import NamedTuple

from quadinv_mav import native
from quadinv_mav.config.mixer import Mixer
from quadinv_mav.config.spec import ConfigError
from quadinv_mav.config.vehicle import VehicleParams
from quadinv_mav.frames import q_ned_frd_to_euler_zyx
from sim_bridge.attitude_control import AttitudeGains, attitude_rate_setpoint, dcm_z
from sim_bridge.commander import Commander, Event
from sim_bridge.mission_nav import MissionNavigator, NavParams
from sim_bridge.modes import Mode
from sim_bridge.params import ParamStore
from sim_bridge.physics import RigidBody, TruthState
from sim_bridge.position_control import PositionController, PositionGains
from sim_bridge.rate_control import _I_FADE_RAD_S, RateController, RateGains

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
NAN = float("nan")
_ZERO3 = (0.0, 0.0, 0.0)
_RTL_IDLE = 3  # Return entered on the ground: RtlDirect::RTLState::IDLE
_ZERO4 = (0.0, 0.0, 0.0, 0.0)
_RATE_KEYS = ("MC_ROLLRATE", "MC_PITCHRATE", "MC_YAWRATE", "MC_RR_", "MC_PR_", "MC_YR_",
              "IMU_DGYRO")
_VEHICLE_KEYS = ("SIH_MASS", "SIH_IXX", "SIH_IYY", "SIH_IZZ", "SIH_T_MAX", "SIH_Q_MAX",
                 "SIH_L_ROLL", "SIH_KDV", "SIH_KDW", "SIH_T_TAU", "SIM_JP", "SIM_KDV2")
_ATT_KEYS = ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P", "MC_YAW_WEIGHT", "MC_ROLLRATE_MAX",
             "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX")


def sih_params(v: VehicleParams) -> dict[str, float]:
    """The vehicle as PX4 SIH parameters (their boot values in the emulator)."""
    arm_factor = math.sqrt(2.0) if v.layout == "x" else 1.0
    return {"SIH_MASS": v.mass_kg, "SIH_IXX": v.inertia_kg_m2[0], "SIH_IYY": v.inertia_kg_m2[1],
            "SIH_IZZ": v.inertia_kg_m2[2], "SIH_T_MAX": v.motor_max_thrust_n,
            "SIH_Q_MAX": v.yaw_moment_coeff_m * v.motor_max_thrust_n,
            "SIH_L_ROLL": v.arm_length_m / arm_factor, "SIH_KDV": v.linear_drag_n_s_m,
            "SIH_KDW": v.angular_damping_nm_s_rad, "SIH_T_TAU": v.motor_time_constant_s,
            "SIM_JP": v.rotor_inertia_kg_m2, "SIM_KDV2": v.quadratic_drag_n_s2_m2}


class Setpoint(NamedTuple):
    """The newest offboard setpoint, in PX4 frames (NaN = not set).

    Immutable; a NamedTuple rather than a frozen dataclass because one is built per received
    setpoint, i.e. per lockstep quantum (0.5 us instead of 4.6 us here)."""

    kind: str
    """"rates", "attitude", "position" or "actuator"."""
    rates_frd: Vec3 = (NAN, NAN, NAN)
    q_ned_frd: Quat = (1.0, 0.0, 0.0, 0.0)
    thrust: float = NAN
    position_ned: Vec3 = (NAN, NAN, NAN)
    velocity_ned: Vec3 = (NAN, NAN, NAN)
    accel_ned: Vec3 = (NAN, NAN, NAN)
    yaw_rad: float = NAN
    yaw_rate_rad_s: float = NAN
    controls: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


class Autopilot:
    """One emulated vehicle. Mutable simulation state, stepped by the bridge."""

    def __init__(self, vehicle: VehicleParams, params: ParamStore, physics_rate_hz: int = 1000,
                 outer_rate_hz: int = 250, seed: int = 1) -> None:
        if physics_rate_hz % outer_rate_hz:
            raise ValueError("physics_rate_hz must be a multiple of outer_rate_hz")
        self.vehicle = vehicle
        self.params = params
        self.mixer = Mixer(vehicle)
        self.body = RigidBody(vehicle, self.mixer)
        self._mix_rows = self.mixer.mix_matrix
        self._mix_linear = vehicle.thrust_model_factor <= 1e-9
        self.commander = Commander(params)
        self.commander.body = self.body  # the geofence reads the position
        self.dt_us = 1_000_000 // physics_rate_hz
        self.dt = self.dt_us * 1e-6
        self.outer_div = physics_rate_hz // outer_rate_hz
        self.time_us = 0
        self._step_count = 0
        self.rate_ctrl = RateController(RateGains.from_params(params))
        self.att_gains = AttitudeGains.from_params(params)
        self.pos_ctrl = PositionController(PositionGains.from_params(params, vehicle.gravity_m_s2))
        self.setpoint: Setpoint | None = None
        self.setpoint_accepted_actuator = True
        # outputs of the cascade (for ATTITUDE_TARGET, SERVO_OUTPUT_RAW, tests)
        self.rate_sp: Vec3 = (0.0, 0.0, 0.0)
        self.q_sp: Quat = (1.0, 0.0, 0.0, 0.0)
        self.thrust_sp = 0.0
        self.torque_sp: Vec3 = (0.0, 0.0, 0.0)
        self.motor_cmd: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._sat_pos = (False, False, False)
        self._sat_neg = (False, False, False)
        self._sat_any = False
        self._direct_actuators = False
        # mode targets
        self._hold_pos: Vec3 = (0.0, 0.0, 0.0)
        self._hold_yaw = 0.0
        self._mode_seen: Mode | None = None
        self._armed_seen = False
        self._rtl_phase = 0
        self._tko_z = 0.0
        self._keep_hold: Vec3 | None = None
        self.mission_nav = MissionNavigator()
        """AUTO.MISSION: the active mission's items and progress (sim_bridge/mission_nav.py)."""
        # environment
        self.rng = random.Random(seed)
        self.gust: list[float] = [0.0, 0.0, 0.0]
        self.wind_ned: Vec3 = (0.0, 0.0, 0.0)
        self.dist_case = 0
        self.dist_t0_us = 0
        self._pv: dict[str, float] = params.live_values
        params.on_change(self._param_changed)

    # --- parameters ------------------------------------------------------------------------

    def _param_changed(self, name: str, value: float) -> None:
        if name.startswith(_RATE_KEYS):
            self.rate_ctrl.gains = RateGains.from_params(self.params)
        elif name in _ATT_KEYS:
            self.att_gains = AttitudeGains.from_params(self.params)
        elif name.startswith("MPC_"):
            self.pos_ctrl.gains = PositionGains.from_params(self.params,
                                                            self.vehicle.gravity_m_s2)
        elif name in _VEHICLE_KEYS:
            self._set_vehicle(name, value)
        elif name == "SIM_DIST_CASE":
            self.dist_case = int(value)
            self.dist_t0_us = self.time_us
        elif name == "SIM_FI_SEED":
            self.rng.seed(int(value))

    def _set_vehicle(self, name: str, value: float) -> None:
        """A SIH_* parameter changed: rebuild vehicle, mixer and body constants in place."""
        v = self.vehicle
        arm_factor = math.sqrt(2.0) if v.layout == "x" else 1.0
        changes: dict[str, object] = {
            "SIH_MASS": {"mass_kg": value},
            "SIH_IXX": {"inertia_kg_m2": (value, v.inertia_kg_m2[1], v.inertia_kg_m2[2])},
            "SIH_IYY": {"inertia_kg_m2": (v.inertia_kg_m2[0], value, v.inertia_kg_m2[2])},
            "SIH_IZZ": {"inertia_kg_m2": (v.inertia_kg_m2[0], v.inertia_kg_m2[1], value)},
            "SIH_T_MAX": {"motor_max_thrust_n": value,
                          "yaw_moment_coeff_m": v.yaw_moment_coeff_m},
            "SIH_Q_MAX": {"yaw_moment_coeff_m": max(value / v.motor_max_thrust_n, 1e-6)},
            "SIH_L_ROLL": {"arm_length_m": value * arm_factor},
            "SIH_KDV": {"linear_drag_n_s_m": value},
            "SIH_KDW": {"angular_damping_nm_s_rad": value},
            "SIH_T_TAU": {"motor_time_constant_s": value},
            "SIM_JP": {"rotor_inertia_kg_m2": value},
            "SIM_KDV2": {"quadratic_drag_n_s2_m2": value},
        }[name]  # type: ignore[assignment]
        try:
            new = dataclasses.replace(v, **changes)  # type: ignore[arg-type]
        except ConfigError as exc:
            raise ConfigError(f"{name}: {exc}") from None
        if new == v:
            return
        self.vehicle = new
        self.mixer = Mixer(new)
        self._mix_rows = self.mixer.mix_matrix
        self._mix_linear = new.thrust_model_factor <= 1e-9
        self.body.configure(new, self.mixer)

    # --- state -----------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        return self.time_us * 1e-6

    def truth(self) -> TruthState:
        return self.body.truth(self.time_s)

    def yaw(self) -> float:
        b = self.body
        return math.atan2(2 * (b.qw * b.qz + b.qx * b.qy), 1 - 2 * (b.qy * b.qy + b.qz * b.qz))

    def tilt(self) -> float:
        b = self.body
        return math.acos(max(-1.0, min(1.0, 1 - 2 * (b.qx * b.qx + b.qy * b.qy))))

    # --- the loop --------------------------------------------------------------------------

    def step(self) -> None:
        """One physics step: outer loops (every outer_div steps), rate loop, mixer, physics.

        The hot path (armed, rate loop in charge) runs PX4's rate controller and the mixer's
        unsaturated case inline on local variables, with the same floating-point operations in
        the same order as :meth:`RateController.update` and :meth:`Mixer.mix_ex` (bit-for-bit
        the same results: ``tests/sim_bridge/test_fused_step.py``)."""
        n = self._step_count
        div = self.outer_div
        if n % div == 0:
            self._outer(div * self.dt)
        n += 1
        self._step_count = n
        b = self.body
        if not self.commander.armed:
            if n % div == 1:
                self.rate_ctrl.reset()
            self.motor_cmd = _ZERO4
            b.step(self.dt, _ZERO4, _ZERO3, _ZERO3, self.wind_ned, 0.0)
            self.time_us += self.dt_us
            return
        dt = self.dt
        thrust = self.thrust_sp
        if self._direct_actuators:
            c = self.setpoint.controls  # type: ignore[union-attr]
            self.torque_sp = (c[0], c[1], c[2])
            self.thrust_sp = thrust = c[3]
            tr, tp, ty = self.torque_sp
        else:
            # RateController.update, inlined
            rc = self.rate_ctrl
            g = rc.gains
            wx, wy, wz = b.wx, b.wy, b.wz
            a = rc._alpha
            prev = rc._prev_rate
            if prev is not None and dt > 0.0:
                k = rc._k_cache.get(dt)
                if k is None:
                    fc = g.dgyro_cutoff_hz
                    k = rc._k_cache[dt] = 1.0 if fc <= 0.0 else \
                        1.0 - math.exp(-2 * math.pi * fc * dt)
                inv = 1.0 / dt
                a0 = a[0] + ((wx - prev[0]) * inv - a[0]) * k
                a1 = a[1] + ((wy - prev[1]) * inv - a[1]) * k
                a2 = a[2] + ((wz - prev[2]) * inv - a[2]) * k
                a[0] = a0
                a[1] = a1
                a[2] = a2
            else:
                a0, a1, a2 = a
            rc._prev_rate = (wx, wy, wz)
            integ = rc.integral
            i0, i1, i2 = integ
            gp, gd, gff = g.p, g.d, g.ff
            sp0, sp1, sp2 = self.rate_sp
            e0 = sp0 - wx
            e1 = sp1 - wy
            e2 = sp2 - wz
            tr = gp[0] * e0 + i0 - gd[0] * a0 + gff[0] * sp0
            tp = gp[1] * e1 + i1 - gd[1] * a1 + gff[1] * sp1
            ty = gp[2] * e2 + i2 - gd[2] * a2 + gff[2] * sp2
            self.torque_sp = (tr, tp, ty)
            if not self.commander.landed:  # PX4 keeps the integrator frozen while landed
                # rate_control._integrate per axis, inlined
                gi0, gi1, gi2 = g.i
                l0, l1, l2 = g.int_lim
                if self._sat_any:
                    sat_pos, sat_neg = self._sat_pos, self._sat_neg
                    if (sat_pos[0] and e0 > 0.0) or (sat_neg[0] and e0 < 0.0):
                        e0 = 0.0
                    if (sat_pos[1] and e1 > 0.0) or (sat_neg[1] and e1 < 0.0):
                        e1 = 0.0
                    if (sat_pos[2] and e2 > 0.0) or (sat_neg[2] and e2 < 0.0):
                        e2 = 0.0
                f = e0 / _I_FADE_RAD_S
                f = 1.0 - f * f
                i0 += (f if f > 0.0 else 0.0) * gi0 * e0 * dt
                integ[0] = -l0 if i0 < -l0 else (l0 if i0 > l0 else i0)
                f = e1 / _I_FADE_RAD_S
                f = 1.0 - f * f
                i1 += (f if f > 0.0 else 0.0) * gi1 * e1 * dt
                integ[1] = -l1 if i1 < -l1 else (l1 if i1 > l1 else i1)
                f = e2 / _I_FADE_RAD_S
                f = 1.0 - f * f
                i2 += (f if f > 0.0 else 0.0) * gi2 * e2 * dt
                integ[2] = -l2 if i2 < -l2 else (l2 if i2 > l2 else i2)
        # Mixer.mix_ex's common case (linear thrust curve, nothing clipped or saturated) inline
        u: tuple[float, float, float, float] | None = None
        if self._mix_linear and -1.0 <= tr <= 1.0 and -1.0 <= tp <= 1.0 \
                and -1.0 <= ty <= 1.0 and 0.0 <= thrust <= 1.0:
            mr, mp, my, mt = self._mix_rows
            s0 = mr[0] * tr + mp[0] * tp + mt[0] * thrust + my[0] * ty
            s1 = mr[1] * tr + mp[1] * tp + mt[1] * thrust + my[1] * ty
            s2 = mr[2] * tr + mp[2] * tp + mt[2] * thrust + my[2] * ty
            s3 = mr[3] * tr + mp[3] * tp + mt[3] * thrust + my[3] * ty
            if 0.0 <= s0 <= 1.0 and 0.0 <= s1 <= 1.0 and 0.0 <= s2 <= 1.0 and 0.0 <= s3 <= 1.0:
                u = (s0, s1, s2, s3)
                if self._sat_any:
                    self._sat_pos = self._sat_neg = (False, False, False)
                    self._sat_any = False
        if u is None:
            u, saturated = self.mixer.mix_ex(tr, tp, ty, thrust)
            if saturated:
                self._saturation(u)
            elif self._sat_any:
                self._sat_pos = self._sat_neg = (False, False, False)
                self._sat_any = False
        self.motor_cmd = u
        if self.dist_case == 3 and not b.on_ground:
            s = math.sin(5.0 * (self.time_us - self.dist_t0_us) * 1e-6)
            d = 0.01 * s
            b.step(dt, u, _ZERO3, (d, d, d), self.wind_ned, s)
        else:
            b.step(dt, u, _ZERO3, _ZERO3, self.wind_ned, 0.0)
        self.time_us += self.dt_us

    def _saturation(self, u: tuple[float, float, float, float]) -> None:
        """Axis saturation flags for the rate integrator (achieved vs requested torque)."""
        mix = self.mixer
        f = tuple(mix.rotor_thrust_n(x) for x in u)
        w = mix.wrench_from_rotor_thrusts(f)  # type: ignore[arg-type]
        got = mix.normalized_from_physical((w[0], w[1], w[2]), w[3])
        req = self.torque_sp
        self._sat_pos = tuple(got[i] < req[i] - 1e-4 for i in range(3))  # type: ignore[assignment]
        self._sat_neg = tuple(got[i] > req[i] + 1e-4 for i in range(3))  # type: ignore[assignment]
        self._sat_any = True

    def _flush_tiny(self) -> None:
        """Zero values decaying towards 0: subnormal floats make every operation on them
        ~100x slower (a long hover otherwise slows the whole emulator down)."""
        b = self.body
        for name in ("wx", "wy", "wz", "vx", "vy", "vz", "qx", "qy", "qz", "ax", "ay", "az"):
            v = getattr(b, name)
            if v != 0.0 and -1e-150 < v < 1e-150:
                setattr(b, name, 0.0)
        for arr in (self.rate_ctrl._alpha, self.rate_ctrl.integral, self.pos_ctrl.vel_int,
                    b.u):
            for i, v in enumerate(arr):
                if v != 0.0 and -1e-150 < v < 1e-150:
                    arr[i] = 0.0

    def _outer(self, dt: float) -> None:
        cmd = self.commander
        b = self.body
        if self._step_count % 1000 == 0:
            self._flush_tiny()
        p = self.params
        mode = cmd.mode
        pos = (b.px, b.py, b.pz)
        if mode is not self._mode_seen or cmd.armed != self._armed_seen:
            self._enter_mode(mode, pos)
            self._mode_seen = mode
            self._armed_seen = cmd.armed
        self._update_gusts(dt)
        sp0 = self.setpoint
        self._direct_actuators = (mode is Mode.OFFBOARD and sp0 is not None
                                  and sp0.kind == "actuator" and self.setpoint_accepted_actuator)
        if not cmd.armed:
            self.thrust_sp = 0.0
            self.rate_sp = (0.0, 0.0, 0.0)
            return
        sp = self.setpoint
        if mode is Mode.OFFBOARD and sp is not None:
            kind = sp.kind
            if kind == "rates":  # the hot case of an offboard rate controller
                r0, r1, r2 = sp.rates_frd
                self.rate_sp = (0.0 if r0 != r0 else r0, 0.0 if r1 != r1 else r1,
                                0.0 if r2 != r2 else r2)
                if sp.thrust == sp.thrust:
                    self.thrust_sp = min(max(sp.thrust, 0.0), 1.0)
                return
            if kind == "actuator":
                return
        q = (b.qw, b.qx, b.qy, b.qz)
        vel = (b.vx, b.vy, b.vz)
        acc = (b.ax, b.ay, b.az)
        yaw_ff = 0.0
        if mode is Mode.OFFBOARD and sp is not None:
            if sp.kind == "attitude":
                self.q_sp = sp.q_ned_frd
                if sp.thrust == sp.thrust:
                    self.thrust_sp = min(max(sp.thrust, 0.0), 1.0)
                if sp.yaw_rate_rad_s == sp.yaw_rate_rad_s:
                    yaw_ff = sp.yaw_rate_rad_s
            else:  # position / velocity / acceleration
                if sp.yaw_rad == sp.yaw_rad:  # yaw wins over yaw rate, as in PX4
                    yaw = self._hold_yaw = sp.yaw_rad
                elif sp.yaw_rate_rad_s == sp.yaw_rate_rad_s:
                    self._hold_yaw += sp.yaw_rate_rad_s * dt
                    yaw = self._hold_yaw
                    yaw_ff = sp.yaw_rate_rad_s
                else:
                    yaw = self._hold_yaw
                self.q_sp, self.thrust_sp = self.pos_ctrl.update(
                    dt, pos, vel, acc, sp.position_ned, sp.velocity_ned, sp.accel_ned, yaw)
        elif mode is Mode.MISSION:
            self._mission_step(dt, pos, vel, acc)
        elif mode in (Mode.MANUAL, Mode.STABILIZED, Mode.ACRO):
            # no sticks: level attitude, hover throttle
            self.q_sp = (math.cos(self._hold_yaw / 2), 0.0, 0.0, math.sin(self._hold_yaw / 2))
            self.thrust_sp = p["MPC_THR_HOVER"]
        else:
            pos_sp, vel_sp = self._auto_setpoint(mode, pos, dt)
            if mode is Mode.ALTCTL:
                pos_sp = (NAN, NAN, pos_sp[2])
                vel_sp = (0.0, 0.0, vel_sp[2])
            self.q_sp, self.thrust_sp = self.pos_ctrl.update(
                dt, pos, vel, acc, pos_sp, vel_sp, (NAN, NAN, NAN), self._hold_yaw)
            if cmd.landed and (mode is Mode.LAND or mode is Mode.HOLD
                               or (mode is Mode.RTL and self._rtl_phase == _RTL_IDLE)):
                # on the ground these modes do not take off: PX4's takeoff handling keeps the
                # motors at idle (and rtl_direct.cpp, RtlDirect::getActivationState: "For
                # safety reasons don't go into Return if landed")
                self.thrust_sp = 0.0
        self.rate_sp = attitude_rate_setpoint(self.att_gains, q, self.q_sp, yaw_ff)

    def _mission_step(self, dt: float, pos: Vec3, vel: Vec3, acc: Vec3) -> None:
        """AUTO.MISSION: the navigator's setpoints through the position controller."""
        cmd = self.commander
        nav = self.mission_nav
        p = self.params
        pos_sp, vel_sp, acc_sp = nav.update(dt, pos, vel, cmd.landed, NavParams.from_params(p))
        if nav.yaw_rad == nav.yaw_rad:
            self._hold_yaw = nav.yaw_rad
        self.q_sp, self.thrust_sp = self.pos_ctrl.update(dt, pos, vel, acc, pos_sp, vel_sp,
                                                         acc_sp, self._hold_yaw)
        if cmd.landed and nav.landing:
            self.thrust_sp = 0.0
        if nav.changed:  # PX4's mission_result: the bridge sends MISSION_CURRENT / _REACHED
            nav.changed = False
            cmd.events.append(Event("mission", f"mission item {nav.current}"))
        if nav.want_rtl:  # a NAV_RETURN_TO_LAUNCH item: navigator commands Return
            nav.want_rtl = False
            cmd.set_mode(self.time_s, Mode.RTL)

    def _enter_mode(self, mode: Mode, pos: Vec3) -> None:
        b = self.body
        # PX4 brakes to a stop; holding the entry point plus the braking distance is close
        stop = 0.35
        self._hold_pos = (pos[0] + b.vx * stop, pos[1] + b.vy * stop, pos[2] + b.vz * stop)
        if self.commander.landed:
            self._hold_pos = (pos[0], pos[1], pos[2])
        if self._keep_hold is not None:  # e.g. Hold after a completed takeoff: its target
            self._hold_pos = self._keep_hold
            self._keep_hold = None
        self._hold_yaw = self.yaw()
        self._rtl_phase = _RTL_IDLE if mode is Mode.RTL and self.commander.landed else 0
        self._tko_z = pos[2]
        if mode is not Mode.OFFBOARD or not self.commander.armed:
            self.pos_ctrl.reset()
        if self.commander.landed:
            self.pos_ctrl.reset()
            # start from hover thrust feed-forward: integrator zero
        if mode is Mode.OFFBOARD:
            self.pos_ctrl.reset()
        if mode is Mode.MISSION and self.commander.armed:  # (disarming keeps the progress)
            self.mission_nav.activate(pos, self.commander.landed)

    def _auto_setpoint(self, mode: Mode, pos: Vec3, dt: float) -> tuple[Vec3, Vec3]:
        """Position and velocity setpoints of the auto/assisted modes (NED)."""
        p = self.params
        hx, hy, hz = self._hold_pos
        cmd = self.commander
        if mode is Mode.TAKEOFF:
            target = -p["MIS_TAKEOFF_ALT"]
            v = p["MPC_TKO_SPEED"]
            # climb at MPC_TKO_SPEED, slowing down over the last metre (PX4 smooths it too)
            left = self._tko_z - target
            v_ff = v * min(1.0, max(left, 0.0))
            self._tko_z = max(target, self._tko_z - v_ff * dt) if left > 0.02 else target
            if abs(pos[2] - target) < 0.1 and abs(self.body.vz) < 0.2:
                cmd.set_mode(self.time_s, Mode.HOLD)
                cmd.announce("Takeoff complete")
                self._keep_hold = (hx, hy, target)
            return (hx, hy, self._tko_z), (0.0, 0.0, -v_ff)
        if mode is Mode.LAND:
            return (hx, hy, NAN), (0.0, 0.0, p["MPC_LAND_SPEED"])
        if mode is Mode.RTL:
            ret_z = -max(p["RTL_RETURN_ALT"], -pos[2])
            if self._rtl_phase == 0:  # climb
                if abs(pos[2] - ret_z) < 0.5 or pos[2] < ret_z:
                    self._rtl_phase = 1
                    self._hold_pos = (hx, hy, ret_z)
                return (hx, hy, ret_z), (0.0, 0.0, 0.0)
            if self._rtl_phase == 1:  # return at cruise speed
                dx, dy = -hx, -hy
                d = math.hypot(dx, dy)
                step = p["MPC_XY_CRUISE"] * dt
                if d <= step:
                    self._hold_pos = (0.0, 0.0, hz)
                    self._rtl_phase = 2
                else:
                    self._hold_pos = (hx + dx / d * step, hy + dy / d * step, hz)
                vx = dx / d * p["MPC_XY_CRUISE"] if d > step else 0.0
                vy = dy / d * p["MPC_XY_CRUISE"] if d > step else 0.0
                return self._hold_pos, (vx, vy, 0.0)
            if self._rtl_phase == _RTL_IDLE:
                return (hx, hy, hz), (0.0, 0.0, 0.0)
            return (0.0, 0.0, NAN), (0.0, 0.0, p["MPC_LAND_SPEED"])
        # HOLD, POSCTL, ALTCTL
        return (hx, hy, hz), (0.0, 0.0, 0.0)

    def _update_gusts(self, dt: float) -> None:
        p = self._pv
        std = p["SIM_GUST_STD"]
        if std <= 0.0:
            if self.gust[0] or self.gust[1] or self.gust[2]:
                self.gust = [0.0, 0.0, 0.0]
            self.wind_ned = (p["SIM_WIND_N"], p["SIM_WIND_E"], p["SIM_WIND_D"])
            return
        tau = p["SIM_GUST_TAU"]
        a = math.exp(-dt / tau)
        s = std * math.sqrt(1 - a * a)
        g = self.gust
        for i in range(3):
            g[i] = a * g[i] + s * self.rng.gauss(0.0, 1.0)
        self.wind_ned = (p["SIM_WIND_N"] + g[0], p["SIM_WIND_E"] + g[1], p["SIM_WIND_D"] + g[2])

    # --- helpers for telemetry -------------------------------------------------------------

    def euler(self) -> Vec3:
        b = self.body
        return q_ned_frd_to_euler_zyx((b.qw, b.qx, b.qy, b.qz))

    def body_z(self) -> Vec3:
        b = self.body
        return dcm_z((b.qw, b.qx, b.qy, b.qz))


# The compiled twin (mypyc, built by setup.py from this very file) when it is present and
# current; this module's own definitions otherwise (quadinv_mav/native.py).
NATIVE = native.bind_twin(globals(), ("Autopilot", "Setpoint"))
