"""Rotor allocation of the paper's eq 10 for any 4-rotor layout, Omega, and force projection.

Inputs are ``(u, tau_phi, tau_theta, tau_psi)``: collective thrust (N) and the paper's torques
(N m). At level attitude these are the body FRD torques ``(-tau_x, tau_y, tau_z)``:

    u = sum f_i,  tau_phi = sum y_i f_i,  tau_theta = sum x_i f_i,  tau_psi = c sum s_i f_i

with rotor positions ``(x_i, y_i)`` in body FRD (``VehicleParams.rotor_positions_frd_m``) and
spin ``s_i = +1`` for a rotor turning CCW seen from above (the same convention as
``quadinv_mav.config.mixer``). For ``plus`` this is exactly eq 10. The rotor speed sum of eq 16
is ``Omega = -sum s_i w_i`` (``w2 + w4 - w1 - w3`` for plus) with ``f_i = k w_i^2``.
"""

from __future__ import annotations

import math

from quadinv_mav.config.mixer import invert4
from quadinv_mav.config.vehicle import VehicleParams

Vec4 = tuple[float, float, float, float]


def rotor_spins(layout: str) -> Vec4:
    """+1 for rotors spinning CCW seen from above (reaction torque +yaw), PX4 motor order."""
    return (1.0, 1.0, -1.0, -1.0) if layout == "x" else (1.0, -1.0, 1.0, -1.0)


class Allocation:
    """Eq 10 and its inverse for one vehicle; rotor bounds ``[f_min_n, f_max_n]``."""

    def __init__(self, vehicle: VehicleParams, rotor_min_fraction: float = 0.0) -> None:
        pos = vehicle.rotor_positions_frd_m()
        c = vehicle.yaw_moment_coeff_m
        self.spins = rotor_spins(vehicle.layout)
        a = [
            [1.0, 1.0, 1.0, 1.0],
            [y for (_, y) in pos],
            [x for (x, _) in pos],
            [c * s for s in self.spins],
        ]
        self.matrix: tuple[Vec4, ...] = tuple((r[0], r[1], r[2], r[3]) for r in a)
        inv = invert4(a)
        # inverse[i] = row of rotor i: f_i = inverse[i] . (u, tau_phi, tau_theta, tau_psi)
        self.inverse: tuple[Vec4, ...] = tuple(
            tuple(0.0 if abs(v) < 1e-12 else v for v in row) for row in inv  # type: ignore[misc]
        )
        self.k = vehicle.thrust_coeff_n_s2
        self.f_max_n = vehicle.motor_max_thrust_n
        self.f_min_n = rotor_min_fraction * vehicle.motor_max_thrust_n

    def rotor_forces(self, u: float, tau_phi: float, tau_theta: float, tau_psi: float) -> Vec4:
        """Rotor thrusts f_1..f_4 in N (unbounded) for a wrench."""
        r1, r2, r3, r4 = self.inverse
        return (r1[0] * u + r1[1] * tau_phi + r1[2] * tau_theta + r1[3] * tau_psi,
                r2[0] * u + r2[1] * tau_phi + r2[2] * tau_theta + r2[3] * tau_psi,
                r3[0] * u + r3[1] * tau_phi + r3[2] * tau_theta + r3[3] * tau_psi,
                r4[0] * u + r4[1] * tau_phi + r4[2] * tau_theta + r4[3] * tau_psi)

    def wrench(self, f: Vec4) -> Vec4:
        """(u N, tau_phi, tau_theta, tau_psi N m) of rotor thrusts f_i in N."""
        f1, f2, f3, f4 = f
        a1, a2, a3, a4 = self.matrix
        return (a1[0] * f1 + a1[1] * f2 + a1[2] * f3 + a1[3] * f4,
                a2[0] * f1 + a2[1] * f2 + a2[2] * f3 + a2[3] * f4,
                a3[0] * f1 + a3[1] * f2 + a3[2] * f3 + a3[3] * f4,
                a4[0] * f1 + a4[1] * f2 + a4[2] * f3 + a4[3] * f4)

    def omega(self, f: Vec4) -> float:
        """Omega = -sum s_i w_i (rad/s) with w_i = sqrt(max(f_i, 0) / k)."""
        k = self.k
        total = 0.0
        for si, fi in zip(self.spins, f, strict=True):
            if fi > 0.0:
                total += si * math.sqrt(fi / k)
        return -total

    def project(self, u: float, tau_phi: float, tau_theta: float,
                tau_psi: float) -> tuple[Vec4, bool, bool]:
        """Rotor thrusts within bounds, keeping attitude authority first.

        Roll/pitch torque is kept whole if the rotor range allows it (else scaled down, yaw
        dropped); then yaw is scaled down until the spread fits; the collective moves last.
        Returns ``(f, thrust_changed, torque_changed)``.
        """
        lo, hi = self.f_min_n, self.f_max_n
        span = hi - lo
        m = self.inverse
        rp = [r[1] * tau_phi + r[2] * tau_theta for r in m]
        yw = [r[3] * tau_psi for r in m]
        torque_changed = False
        spread = max(rp) - min(rp)
        if spread > span:
            k = span / spread
            rp = [v * k for v in rp]
            yw = [0.0] * 4
            torque_changed = True
        else:
            t = [a + b for a, b in zip(rp, yw, strict=True)]
            if max(t) - min(t) > span:
                k_lo, k_hi = 0.0, 1.0
                for _ in range(30):  # spread(rp + k yw) is convex in k: bisection
                    k = 0.5 * (k_lo + k_hi)
                    t = [a + k * b for a, b in zip(rp, yw, strict=True)]
                    if max(t) - min(t) > span:
                        k_hi = k
                    else:
                        k_lo = k
                yw = [v * k_lo for v in yw]
                torque_changed = True
        t = [a + b for a, b in zip(rp, yw, strict=True)]
        c = u * 0.25
        c_lo, c_hi = lo - min(t), hi - max(t)
        c_new = c_hi if c > c_hi else (c_lo if c < c_lo else c)
        f = (c_new + t[0], c_new + t[1], c_new + t[2], c_new + t[3])
        return f, c_new != c, torque_changed

    def clip(self, f: Vec4) -> Vec4:
        """Each rotor clipped to its bounds (what a rotor can physically do)."""
        lo, hi = self.f_min_n, self.f_max_n
        return tuple(lo if v < lo else (hi if v > hi else v) for v in f)  # type: ignore[return-value]
