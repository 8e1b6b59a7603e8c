"""The paper's nonlinear quadrotor model (eqs 15-16), sign-consistent, with real rotors.

State ``s`` (12-tuple): position NWU (m), velocity NWU (m/s), the paper's angles
(phi, theta, psi) (rad) and their rates (rad/s).

    x'' = -(u/m) sin theta, y'' = (u/m) cos theta sin phi, z'' = (u/m) cos theta cos phi - g
    phi''   = -(Iy - Iz)/Ix theta' psi' + (Jp/Ix) theta' Omega + tau_phi / Ix
    theta'' = -(Iz - Ix)/Iy phi' psi'   - (Jp/Iy) phi' Omega   + tau_theta / Iy
    psi''   = -(Ix - Iy)/Iz phi' theta'                         + tau_psi / Iz

Eq 16's Euler and gyroscopic terms are printed with the opposite handedness to eq 15 under the
angle convention of PITFALLS 1 (PITFALLS 2; docs/ERRATA.md derives the signs above). The command
``(u, tau)`` goes through eq 10 to rotor forces, clipped to what rotors can do ([0, f_max]);
Omega comes from those rotor speeds (f = k w^2). The input disturbance is added to the
wrench after the rotors (an external generalised force). Two vehicle terms the paper does not
have, both zero for the paper vehicle: linear drag ``-(k_dv/m) v`` on eq 15 and a first-order
rotor lag (``motor_time_constant_s``, applied exactly per command hold).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from quadinv_mav.config.vehicle import VehicleParams
from quadinv_mav.control.allocation import Allocation
from quadinv_mav.model.disturbance import Disturbance, no_disturbance

State12 = tuple[float, ...]


class PaperQuadrotor:
    """Eqs 15-16 of one vehicle; :meth:`set_command` holds a command until the next call."""

    def __init__(self, vehicle: VehicleParams, disturbance: Disturbance = no_disturbance) -> None:
        self.vehicle = vehicle
        self.allocation = Allocation(vehicle, 0.0)
        self.disturbance = disturbance
        ix, iy, iz = vehicle.inertia_kg_m2
        self._c = (
            (iy - iz) / ix, vehicle.rotor_inertia_kg_m2 / ix, 1.0 / ix,
            (iz - ix) / iy, vehicle.rotor_inertia_kg_m2 / iy, 1.0 / iy,
            (ix - iy) / iz, 1.0 / iz,
        )
        self._inv_m = 1.0 / vehicle.mass_kg
        self._g = vehicle.gravity_m_s2
        self._kdv = vehicle.linear_drag_n_s_m / vehicle.mass_kg
        self._tau_m = vehicle.motor_time_constant_s
        w = vehicle.weight_n / 4.0
        self.rotor_forces_n: tuple[float, ...] = (w, w, w, w)
        self.set_command(vehicle.weight_n, (0.0, 0.0, 0.0))

    def set_command(self, thrust_n: float, tau_nm: tuple[float, float, float],
                    hold_s: float = 0.0) -> None:
        """Apply a command held for ``hold_s``: rotor forces (clipped to [0, f_max]; with the
        rotor lag, the value they reach over the hold), their wrench and Omega."""
        a = self.allocation
        cmd = a.rotor_forces(thrust_n, tau_nm[0], tau_nm[1], tau_nm[2])
        hi = a.f_max_n
        f = [0.0 if v < 0.0 else (hi if v > hi else v) for v in cmd]
        if self._tau_m > 0.0 and hold_s > 0.0:
            k = 1.0 - math.exp(-hold_s / self._tau_m)
            f = [p + k * (c - p) for p, c in zip(self.rotor_forces_n, f, strict=True)]
        f4 = (f[0], f[1], f[2], f[3])
        self.rotor_forces_n = f4
        self.applied_wrench = a.wrench(f4)
        self.omega_rad_s = a.omega(f4)

    def derivative(self, t: float, s: Sequence[float]) -> State12:
        """ds/dt at time t under the held command and the disturbance."""
        u, tphi, tth, tpsi = self.applied_wrench
        du, dphi_t, dth_t, dpsi_t = self.disturbance(t)
        u += du
        tphi += dphi_t
        tth += dth_t
        tpsi += dpsi_t
        _, _, _, vx, vy, vz, phi, th, _, dphi, dth, dpsi = s
        um = u * self._inv_m
        cth = math.cos(th)
        c0, c1, c2, c3, c4, c5, c6, c7 = self._c
        om = self.omega_rad_s
        kd = self._kdv
        return (
            vx, vy, vz,
            -um * math.sin(th) - kd * vx, um * cth * math.sin(phi) - kd * vy,
            um * cth * math.cos(phi) - self._g - kd * vz,
            dphi, dth, dpsi,
            -c0 * dth * dpsi + c1 * dth * om + c2 * tphi,
            -c3 * dphi * dpsi - c4 * dphi * om + c5 * tth,
            -c6 * dphi * dth + c7 * tpsi,
        )

    def rk4_step(self, t: float, s: State12, h: float) -> State12:
        """One classical Runge-Kutta step of length h (s) with the command held.

        Scalar and unrolled (the paper's cases take 25 000 of these); equal to RK4 on
        :meth:`derivative` (tests/control/test_model.py).
        """
        u0, tphi0, tth0, tpsi0 = self.applied_wrench
        dist = self.disturbance
        c0, c1, c2, c3, c4, c5, c6, c7 = self._c
        om = self.omega_rad_s
        inv_m, g, kd = self._inv_m, self._g, self._kdv
        sin, cos = math.sin, math.cos
        _, _, _, vx, vy, vz, ph, th, _, dph, dth, dps = s
        hh = 0.5 * h
        acc = []  # (k_v, k_eta_dd) of each stage
        # the derivative does not depend on position or psi: only these stage values are needed
        svx, svy, svz, sph, sth, sdph, sdth, sdps = vx, vy, vz, ph, th, dph, dth, dps
        for tt, step in ((t, hh), (t + hh, hh), (t + hh, h), (t + h, 0.0)):
            du, d1, d2, d3 = dist(tt)
            um = (u0 + du) * inv_m
            cth = cos(sth)
            ax = -um * sin(sth) - kd * svx
            ay = um * cth * sin(sph) - kd * svy
            az = um * cth * cos(sph) - g - kd * svz
            aph = -c0 * sdth * sdps + c1 * sdth * om + c2 * (tphi0 + d1)
            ath = -c3 * sdph * sdps - c4 * sdph * om + c5 * (tth0 + d2)
            aps = -c6 * sdph * sdth + c7 * (tpsi0 + d3)
            acc.append((svx, svy, svz, ax, ay, az, sdph, sdth, sdps, aph, ath, aps))
            if step:
                sph, sth = ph + step * sdph, th + step * sdth
                svx, svy, svz = vx + step * ax, vy + step * ay, vz + step * az
                sdph, sdth, sdps = dph + step * aph, dth + step * ath, dps + step * aps
        k1, k2, k3, k4 = acc
        h6 = h / 6.0
        return tuple([a + h6 * (b + 2.0 * (c + d) + e)
                      for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)])

    def rk4_step_reference(self, t: float, s: State12, h: float) -> State12:
        """Textbook RK4 on :meth:`derivative` (the check for :meth:`rk4_step`)."""
        f = self.derivative
        hh = 0.5 * h
        k1 = f(t, s)
        k2 = f(t + hh, [a + hh * b for a, b in zip(s, k1, strict=True)])
        k3 = f(t + hh, [a + hh * b for a, b in zip(s, k2, strict=True)])
        k4 = f(t + h, [a + h * b for a, b in zip(s, k3, strict=True)])
        h6 = h / 6.0
        return tuple([a + h6 * (b + 2.0 * (c + d) + e)
                      for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)])
