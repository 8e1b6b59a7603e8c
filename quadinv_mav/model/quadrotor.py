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
wrench after the rotors (an external generalised force).
"""

from __future__ import annotations

import math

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
        self.set_command(vehicle.weight_n, (0.0, 0.0, 0.0))

    def set_command(self, thrust_n: float, tau_nm: tuple[float, float, float]) -> None:
        """Apply a command: rotor forces (clipped to [0, f_max]), their wrench and Omega."""
        a = self.allocation
        f = a.rotor_forces(thrust_n, tau_nm[0], tau_nm[1], tau_nm[2])
        f = tuple(0.0 if v < 0.0 else (a.f_max_n if v > a.f_max_n else v) for v in f)  # type: ignore[assignment]
        self.rotor_forces_n = f
        self.applied_wrench = a.wrench(f)
        self.omega_rad_s = a.omega(f)

    def derivative(self, t: float, s: State12) -> State12:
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
        return (
            vx, vy, vz,
            -um * math.sin(th), um * cth * math.sin(phi), um * cth * math.cos(phi) - self._g,
            dphi, dth, dpsi,
            -c0 * dth * dpsi + c1 * dth * om + c2 * tphi,
            -c3 * dphi * dpsi - c4 * dphi * om + c5 * tth,
            -c6 * dphi * dth + c7 * tpsi,
        )

    def rk4_step(self, t: float, s: State12, h: float) -> State12:
        """One classical Runge-Kutta step of length h (s) with the command held."""
        f = self.derivative
        k1 = f(t, s)
        hh = 0.5 * h
        k2 = f(t + hh, tuple(a + hh * b for a, b in zip(s, k1, strict=True)))
        k3 = f(t + hh, tuple(a + hh * b for a, b in zip(s, k2, strict=True)))
        k4 = f(t + h, tuple(a + h * b for a, b in zip(s, k3, strict=True)))
        h6 = h / 6.0
        return tuple(
            a + h6 * (b + 2.0 * c + 2.0 * d + e)
            for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)
        )
