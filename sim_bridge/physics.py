"""6-DoF multicopter rigid body: scalar pure Python (numpy is ~20x slower for 3-vectors).

State in PX4 frames: position and velocity in world NED (m, m/s), attitude ``q_ned_frd``
(w, x, y, z), body rates in FRD (rad/s), four first-order motors (output u in [0, 1]).

Forces: rotor thrust along body -z through the vehicle's thrust curve (via the mixer),
gravity, SIH's linear drag ``-linear_drag_n_s_m (v - wind)`` and an external force (the input
disturbance). Torques: rotor thrust moments and rotor drag torque (``c f_i``), SIH's angular
damping, the rigid-body term ``-omega x I omega``, the rotor gyroscopic term
``-omega x (0, 0, h_z)`` with ``h_z = -Jp sum(s_i w_i)`` (s_i = +1 for a CCW rotor, w_i =
sqrt(f_i / k)), and an external torque. The reaction to rotor *acceleration* (Jp dw/dt) is not
modelled, as in the paper's eq 16.

Integration: semi-implicit Euler at the physics rate (velocity first, then position; rates first,
then attitude with a first-order quaternion update renormalised each step), chosen for speed
(PERFORMANCE_FACTS: 2.3 us vs 8 us for RK4) and adequate at 1 kHz against the fastest modes here
(rate loop ~20-40 rad/s, motor lag 20 rad/s).

Ground: the plane z_ned = 0 (home). In contact, the body cannot sink: vertical velocity is
clipped, and while thrust is below weight the vehicle rests level on the ground (yaw kept,
velocity and rates zeroed), as PX4's SIH does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from quadinv_mav import native
from quadinv_mav.config.mixer import Mixer
from quadinv_mav.config.vehicle import VehicleParams

Vec3 = tuple[float, float, float]
# RigidBody.step's constants (configure): a fixed-length float tuple is unpacked into C
# doubles in the compiled twin (quadinv_mav/native.py)
_Consts = tuple[float, float, float, float, float, float, float, float, float, float, float,
                float, float, float, float, float, float, float, float, float, float, float,
                float, float, float, float, float]


@dataclass(frozen=True)
class TruthState:
    """Ground truth at ``time_s`` (simulated seconds since boot)."""

    time_s: float
    position_ned_m: Vec3
    velocity_ned_m_s: Vec3
    q_ned_frd: tuple[float, float, float, float]
    omega_frd_rad_s: Vec3
    accel_ned_m_s2: Vec3
    specific_force_frd_m_s2: Vec3
    motor_outputs: tuple[float, float, float, float]
    on_ground: bool


class RigidBody:
    """The simulated vehicle. Mutable by design: it is the simulation state, stepped in place."""

    __slots__ = ("_a_dt", "_a_val", "_consts", "_cx", "_cy", "_cz", "_h_gain", "ax", "ay", "az",
                 "fac", "g", "ixx", "iyy", "izz", "jp", "k", "kdq", "kdv", "kdw", "m", "mixer",
                 "on_ground", "px", "py", "pz", "qw", "qx", "qy", "qz", "spin", "t_max", "tau_m",
                 "thrust_n", "u", "vehicle", "vx", "vy", "vz", "wx", "wy", "wz")

    def __init__(self, vehicle: VehicleParams, mixer: Mixer) -> None:
        self.configure(vehicle, mixer)
        self.reset()

    def configure(self, vehicle: VehicleParams, mixer: Mixer) -> None:
        """Take the vehicle's constants (also in flight: the state is kept)."""
        self.vehicle = vehicle
        self.mixer = mixer
        self.m = vehicle.mass_kg
        self.g = vehicle.gravity_m_s2
        self.ixx, self.iyy, self.izz = vehicle.inertia_kg_m2
        self.jp = vehicle.rotor_inertia_kg_m2
        self.k = vehicle.thrust_coeff_n_s2
        self.kdv = vehicle.linear_drag_n_s_m
        self.kdq = vehicle.quadratic_drag_n_s2_m2
        self.kdw = vehicle.angular_damping_nm_s_rad
        self.tau_m = vehicle.motor_time_constant_s
        self.spin = (1.0, 1.0, -1.0, -1.0) if vehicle.layout == "x" else (1.0, -1.0, 1.0, -1.0)
        self.t_max = vehicle.motor_max_thrust_n
        self.fac = vehicle.thrust_model_factor
        self._h_gain = -self.jp / math.sqrt(self.k)  # h_z = -Jp sum(s_i sqrt(f_i / k))
        self._a_dt = math.nan  # motor lag factor 1 - exp(-dt / tau) of the last dt
        self._a_val = 1.0
        # torque per newton of each rotor (linear): columns of the wrench map
        cols = [mixer.wrench_from_rotor_thrusts(tuple(1.0 if j == i else 0.0  # type: ignore[arg-type]
                                                      for j in range(4))) for i in range(4)]
        self._cx = cx = (cols[0][0], cols[1][0], cols[2][0], cols[3][0])
        self._cy = cy = (cols[0][1], cols[1][1], cols[2][1], cols[3][1])
        self._cz = cz = (cols[0][2], cols[1][2], cols[2][2], cols[3][2])
        sp = self.spin
        self._consts: _Consts = (
            self.m * self.g, 1.0 / self.m, self.kdv, self.kdw, self.ixx, self.iyy, self.izz,
            self.jp, self._h_gain, sp[0], sp[1], sp[2], sp[3], self.t_max, self.fac,
            cx[0], cx[1], cx[2], cx[3], cy[0], cy[1], cy[2], cy[3], cz[0], cz[1], cz[2], cz[3])

    def reset(self, position_ned_m: Vec3 = (0.0, 0.0, 0.0), yaw_rad: float = 0.0) -> None:
        self.px, self.py, self.pz = position_ned_m
        self.vx = self.vy = self.vz = 0.0
        self.qw, self.qx, self.qy, self.qz = math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2)
        self.wx = self.wy = self.wz = 0.0
        self.u = [0.0, 0.0, 0.0, 0.0]
        self.ax = self.ay = 0.0
        self.az = 0.0
        self.on_ground = self.pz >= 0.0
        self.thrust_n = 0.0

    def step(self, dt: float, u_cmd: tuple[float, float, float, float],
             force_ned: Vec3, torque_frd: Vec3, wind_ned: Vec3, thrust_extra_n: float) -> None:
        """Advance by ``dt`` s with motor commands ``u_cmd`` in [0, 1]."""
        # the hot loop of the emulator (4 calls per quantum): constants come as one tuple
        # (configure), state is read once into locals and written back once
        (mg, inv_m, kdv, kdw, ixx, iyy, izz, jp, h_gain, s0, s1, s2, s3, tm, fac,
         cx0, cx1, cx2, cx3, cy0, cy1, cy2, cy3, cz0, cz1, cz2, cz3) = self._consts
        if dt == self._a_dt:
            a = self._a_val
        else:
            a = (1.0 - math.exp(-dt / self.tau_m)) if self.tau_m > 0 else 1.0
            self._a_dt, self._a_val = dt, a
        u = self.u
        p0, p1, p2, p3 = u
        u0 = p0 + (u_cmd[0] - p0) * a
        u1 = p1 + (u_cmd[1] - p1) * a
        u2 = p2 + (u_cmd[2] - p2) * a
        u3 = p3 + (u_cmd[3] - p3) * a
        if u0 + u1 + u2 + u3 < 1e-9:  # motors stopped: avoid subnormal floats (very slow)
            u0 = u1 = u2 = u3 = 0.0
        u[0], u[1], u[2], u[3] = u0, u1, u2, u3
        if fac > 0.0:
            lin = 1.0 - fac
            f0, f1, f2, f3 = (tm * (lin * u0 + fac * u0 * u0), tm * (lin * u1 + fac * u1 * u1),
                              tm * (lin * u2 + fac * u2 * u2), tm * (lin * u3 + fac * u3 * u3))
        else:
            f0, f1, f2, f3 = tm * u0, tm * u1, tm * u2, tm * u3
        tx = cx0 * f0 + cx1 * f1 + cx2 * f2 + cx3 * f3
        ty = cy0 * f0 + cy1 * f1 + cy2 * f2 + cy3 * f3
        tz = cz0 * f0 + cz1 * f1 + cz2 * f2 + cz3 * f3
        thrust = f0 + f1 + f2 + f3 + thrust_extra_n
        self.thrust_n = thrust
        qw, qx, qy, qz = self.qw, self.qx, self.qy, self.qz
        # body z axis in NED (third column of R)
        r02 = 2 * (qx * qz + qw * qy)
        r12 = 2 * (qy * qz - qw * qx)
        r22 = 1 - 2 * (qx * qx + qy * qy)
        vx, vy, vz = self.vx, self.vy, self.vz
        fx = -thrust * r02 - kdv * (vx - wind_ned[0]) + force_ned[0]
        fy = -thrust * r12 - kdv * (vy - wind_ned[1]) + force_ned[1]
        fz = -thrust * r22 + mg - kdv * (vz - wind_ned[2]) + force_ned[2]
        kdq = self.kdq
        if kdq > 0.0:  # quadratic drag -k |v_air| v_air (not in SIH: a mismatch to fly)
            rx, ry, rz = vx - wind_ned[0], vy - wind_ned[1], vz - wind_ned[2]
            kv = kdq * math.sqrt(rx * rx + ry * ry + rz * rz)
            fx -= kv * rx
            fy -= kv * ry
            fz -= kv * rz
        ax, ay, az = fx * inv_m, fy * inv_m, fz * inv_m
        # rotational dynamics
        wx, wy, wz = self.wx, self.wy, self.wz
        hz = 0.0
        if jp > 0.0:
            sq = math.sqrt
            hz = h_gain * (s0 * sq(f0) + s1 * sq(f1) + s2 * sq(f2) + s3 * sq(f3))
        # I w_dot = tau - w x (I w + h)
        lx, ly, lz = ixx * wx, iyy * wy, izz * wz + hz
        mx = tx - kdw * wx + torque_frd[0] - (wy * lz - wz * ly)
        my = ty - kdw * wy + torque_frd[1] - (wz * lx - wx * lz)
        mz = tz - kdw * wz + torque_frd[2] - (wx * ly - wy * lx)
        wx += mx / ixx * dt
        wy += my / iyy * dt
        wz += mz / izz * dt
        vx = vx + ax * dt
        vy = vy + ay * dt
        vz = vz + az * dt
        px = self.px + vx * dt
        py = self.py + vy * dt
        pz = self.pz + vz * dt
        h = 0.5 * dt
        nqw = qw + h * (-qx * wx - qy * wy - qz * wz)
        nqx = qx + h * (qw * wx + qy * wz - qz * wy)
        nqy = qy + h * (qw * wy - qx * wz + qz * wx)
        nqz = qz + h * (qw * wz + qx * wy - qy * wx)
        n = 1.0 / math.sqrt(nqw * nqw + nqx * nqx + nqy * nqy + nqz * nqz)
        qw, qx, qy, qz = nqw * n, nqx * n, nqy * n, nqz * n
        on_ground = False
        if pz >= 0.0:
            pz = 0.0
            if vz > 0.0:
                vz = 0.0
            if thrust < mg * r22 or thrust < 1e-3:
                # resting: level, keep yaw, no motion
                on_ground = True
                yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
                qw, qx, qy, qz = math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)
                vx = vy = vz = 0.0
                wx = wy = wz = 0.0
                ax = ay = az = 0.0
        self.px, self.py, self.pz = px, py, pz
        self.vx, self.vy, self.vz = vx, vy, vz
        self.qw, self.qx, self.qy, self.qz = qw, qx, qy, qz
        self.wx, self.wy, self.wz = wx, wy, wz
        self.ax, self.ay, self.az = ax, ay, az
        self.on_ground = on_ground

    def specific_force_frd(self) -> Vec3:
        """What an accelerometer measures, body FRD (m/s^2): R^T (a - g)."""
        qw, qx, qy, qz = self.qw, self.qx, self.qy, self.qz
        sx, sy, sz = self.ax, self.ay, self.az - self.g
        return ((1 - 2 * (qy * qy + qz * qz)) * sx + 2 * (qx * qy + qw * qz) * sy
                + 2 * (qx * qz - qw * qy) * sz,
                2 * (qx * qy - qw * qz) * sx + (1 - 2 * (qx * qx + qz * qz)) * sy
                + 2 * (qy * qz + qw * qx) * sz,
                2 * (qx * qz + qw * qy) * sx + 2 * (qy * qz - qw * qx) * sy
                + (1 - 2 * (qx * qx + qy * qy)) * sz)

    def truth(self, time_s: float) -> TruthState:
        return TruthState(
            time_s=time_s,
            position_ned_m=(self.px, self.py, self.pz),
            velocity_ned_m_s=(self.vx, self.vy, self.vz),
            q_ned_frd=(self.qw, self.qx, self.qy, self.qz),
            omega_frd_rad_s=(self.wx, self.wy, self.wz),
            accel_ned_m_s2=(self.ax, self.ay, self.az),
            specific_force_frd_m_s2=self.specific_force_frd(),
            motor_outputs=(self.u[0], self.u[1], self.u[2], self.u[3]),
            on_ground=self.on_ground,
        )


# The compiled twin (mypyc, built by setup.py from this very file) when it is present and
# current; this module's own definitions otherwise (quadinv_mav/native.py).
NATIVE = native.bind_twin(globals(), ("RigidBody", "TruthState"))
