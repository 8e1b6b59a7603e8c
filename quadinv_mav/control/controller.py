"""The paper's dynamic-inversion controller (Das, Subbarao & Lewis 2009), pure and scalar.

``DynamicInversionController(vehicle, gains, limits).update(t_s, state, ref) -> ControlOutput``.
Frames: world NWU, the paper's angles (quadinv_mav/control/types.py). One step:

1. Optional translational disturbance observer (3rd-order ESO on velocity, per NWU axis) gives
   the input-disturbance acceleration d and its rate (the Case 3 rejection, docs/CONTROLLER.md).
2. Outer loop x, y (eqs 37-38, 43-50 with the integral of PITFALLS 11) and the z row of the
   inner loop (eq 29) give the desired specific thrust F = a_des + g e_z, its derivatives F', F''
   from the reference jerk/snap and the feedback terms' derivatives; tilt and thrust limits
   (vertical priority) act on F.
3. F -> (phi_d, theta_d) as angles, with derivatives (flatness.py; PITFALLS 10, 12).
4. u = m F_z / (cos theta cos phi) (eq 22's z row, sign fixed, PITFALLS 7) bounded.
5. Attitude rows of eq 29 with V_r of Theorem 1 (epsilon switch of eqs 55-56, PITFALLS 13).
6. Inversion of eq 16 (sign-consistent, PITFALLS 2; g = I^-1, PITFALLS 4) with the rotor speed
   sum Omega solved implicitly by warm-started Newton (PITFALLS 5).
7. Rotor forces projected into their bounds keeping attitude authority (allocation.py).

No I/O, no clocks, no logging: ``t_s`` is the caller's time, parameters are fixed at
construction; the only state is integrators, the observer, the Omega warm start and the
previous thrust/saturation (``reset()`` clears them). The code is written with scalar locals
for speed (docs/BENCHMARKS.md "Controller step").
"""

from __future__ import annotations

import math

from quadinv_mav.config.vehicle import VehicleParams
from quadinv_mav.control.allocation import Allocation
from quadinv_mav.control.flatness import attitude_from_thrust
from quadinv_mav.control.gains import Gains
from quadinv_mav.control.limits import Limits
from quadinv_mav.control.types import ControlOutput, Reference, State
from quadinv_mav.errors import QuadinvError

_sqrt = math.sqrt
_sin = math.sin
_cos = math.cos
_PI = math.pi
_TWO_PI = 2.0 * math.pi


class ControlInputError(QuadinvError, ValueError):
    """The state or reference given to the controller is not finite."""


def _clamp_limit(gain: float, limit: float) -> float:
    """Bound of an integral state so that gain * state stays within +-limit."""
    return limit / gain if gain > 0.0 else math.inf


class DynamicInversionController:
    """Dynamic inversion inner loop + zero-dynamics stabilising outer loop (paper Fig. 2)."""

    def __init__(self, vehicle: VehicleParams, gains: Gains, limits: Limits | None = None) -> None:
        limits = limits if limits is not None else Limits()
        self.vehicle, self.gains, self.limits = vehicle, gains, limits
        self.allocation = alloc = Allocation(vehicle, limits.rotor_min_fraction)
        m = vehicle.mass_kg
        self._m, self._inv_m, self._g = m, 1.0 / m, vehicle.gravity_m_s2
        self._ix, self._iy, self._iz = vehicle.inertia_kg_m2
        self._jp = vehicle.rotor_inertia_kg_m2
        self._inv_k = 1.0 / vehicle.thrust_coeff_n_s2
        self._minv = alloc.inverse
        self._spins = alloc.spins
        self._f_lo, self._f_hi = alloc.f_min_n, alloc.f_max_n
        self._priority = limits.attitude_priority
        g_ = gains
        self._lam1 = g_.lambda1
        self._k1, self._k2, self._k3 = g_.k1, g_.k2, g_.k3
        self._lam2, self._c1, self._c2, self._c3 = g_.lambda2, g_.c1, g_.c2, g_.c3
        self._p22, self._p33 = g_.p_s
        self._q11, self._q22 = g_.q1
        self._eps = g_.epsilon
        w = g_.observer_bandwidth_rad_s
        self._obs_on = w > 0.0
        self._l1, self._l2, self._l3 = 3.0 * w, 3.0 * w * w, w * w * w
        lim = limits
        self._tan_tilt = math.tan(math.radians(lim.max_tilt_deg))
        self._cos_floor = math.cos(math.radians(lim.inversion_tilt_deg))
        self._u_max = lim.thrust_max_fraction * 4.0 * vehicle.motor_max_thrust_n
        self._u_min = max(4.0 * alloc.f_min_n, 0.1 * m * self._g)
        self._fz_min = self._u_min / m
        self._max_dt = lim.max_dt_s
        self._dmax = lim.max_disturbance_accel_m_s2
        ia, ig = lim.max_integral_accel_m_s2, lim.max_integral_ang_accel_rad_s2
        self._imax = (
            _clamp_limit(self._k3[0], ia), _clamp_limit(self._k3[1], ig),
            _clamp_limit(self._k3[2], ig), _clamp_limit(self._k3[3], ig),
            _clamp_limit(self._c3[0], ia), _clamp_limit(self._c3[1], ia),
        )
        self.reset()

    def reset(self) -> None:
        """Forget integrators, observer and warm starts (call before a new flight)."""
        self._t_prev: float | None = None
        self._iz = self._iphi = self._ith = self._ipsi = 0.0
        self._jx = self._jy = 0.0
        self._vh = [0.0, 0.0, 0.0]
        self._dh = [0.0, 0.0, 0.0]
        self._ddh = [0.0, 0.0, 0.0]
        self._innov = [0.0, 0.0, 0.0]
        self._am = [0.0, 0.0, 0.0]
        self._obs_init = False
        self._omega = 0.0
        self._u_prev = self._m * self._g
        self._sat_thrust = self._sat_tilt = self._sat_torque = False

    @property
    def disturbance_estimate_nwu_m_s2(self) -> tuple[float, float, float]:
        """The observer's input-disturbance acceleration (NWU, m/s^2)."""
        d = self._dh
        return (d[0], d[1], d[2])

    # ------------------------------------------------------------------------------------
    def update(self, t_s: float, state: State, ref: Reference) -> ControlOutput:
        """One control step at time ``t_s`` (s, any monotonic origin)."""
        x, y, z = state.pos_nwu_m
        vx, vy, vz = state.vel_nwu_m_s
        phi, th, psi = state.eta_rad
        dphi, dth, dpsi = state.eta_dot_rad_s
        xd, yd, zd = ref.pos_nwu_m
        vxd, vyd, vzd = ref.vel_nwu_m_s
        axd, ayd, azd = ref.acc_nwu_m_s2
        jxd, jyd, jzd = ref.jerk_nwu_m_s3
        sxd, syd, szd = ref.snap_nwu_m_s4
        psid, dpsid, ddpsid = ref.psi_rad, ref.psi_dot_rad_s, ref.psi_ddot_rad_s2
        chk = (x + y + z + vx + vy + vz + phi + th + psi + dphi + dth + dpsi + xd + yd + zd
               + vxd + vyd + vzd + axd + ayd + azd + jxd + jyd + jzd + sxd + syd + szd
               + psid + dpsid + ddpsid + t_s)
        if chk - chk != 0.0:
            raise ControlInputError(f"controller input not finite at t={t_s!r}: {state!r} {ref!r}")
        if not -1.5 < th < 1.5:
            raise ControlInputError(f"theta {th!r} rad: the paper's angles are singular at 90 deg")

        tp = self._t_prev
        dt = 0.0 if tp is None else t_s - tp
        if dt < 0.0 or dt > self._max_dt:
            dt = 0.0
        self._t_prev = t_s
        m, inv_m, g = self._m, self._inv_m, self._g

        sphi, cphi, sth, cth = _sin(phi), _cos(phi), _sin(th), _cos(th)
        b3x, b3y, b3z = -sth, cth * sphi, cth * cphi

        # 1. disturbance observer (forward-Euler propagation of the last step, then innovation)
        if self._obs_on:
            vh, dh, ddh, inn, am = self._vh, self._dh, self._ddh, self._innov, self._am
            if not self._obs_init:
                vh[0], vh[1], vh[2] = vx, vy, vz
                self._obs_init = True
            elif dt > 0.0:
                l1, l2, l3, dmax = self._l1, self._l2, self._l3, self._dmax
                for i in range(3):
                    e = inn[i]
                    vh[i] += dt * (am[i] + dh[i] + l1 * e)
                    d = dh[i] + dt * (ddh[i] + l2 * e)
                    dh[i] = dmax if d > dmax else (-dmax if d < -dmax else d)
                    ddh[i] += dt * l3 * e
            inn[0], inn[1], inn[2] = vx - vh[0], vy - vh[1], vz - vh[2]
            dhx, dhy, dhz = dh
            ddhx, ddhy, ddhz = ddh
        else:
            dhx = dhy = dhz = ddhx = ddhy = ddhz = 0.0

        # 2. outer loop (x, y) and z row; errors e = desired - actual (eqs 25, 42)
        ex, ey, ez = xd - x, yd - y, zd - z
        dex, dey, dez = vxd - vx, vyd - vy, vzd - vz
        um = self._u_prev * inv_m
        ddex = axd - (um * b3x + dhx)
        ddey = ayd - (um * b3y + dhy)
        ddez = azd - (um * b3z - g + dhz)
        lam1, lam2 = self._lam1, self._lam2
        k1, k2, k3 = self._k1, self._k2, self._k3
        c1, c2, c3 = self._c1, self._c2, self._c3
        r2x, r2y = dex + lam2[0] * ex, dey + lam2[1] * ey
        r1z = dez + lam1[0] * ez
        frozen = self._sat_thrust or self._sat_tilt or self._sat_torque
        if dt > 0.0:
            imax = self._imax
            if not (self._sat_tilt or self._sat_thrust):
                v = self._jx + r2x * dt
                self._jx = imax[4] if v > imax[4] else (-imax[4] if v < -imax[4] else v)
                v = self._jy + r2y * dt
                self._jy = imax[5] if v > imax[5] else (-imax[5] if v < -imax[5] else v)
            if not self._sat_thrust:
                v = self._iz + r1z * dt
                self._iz = imax[0] if v > imax[0] else (-imax[0] if v < -imax[0] else v)
        fx = axd + c1[0] * dex + c2[0] * ex + c3[0] * self._jx - dhx
        fy = ayd + c1[1] * dey + c2[1] * ey + c3[1] * self._jy - dhy
        fz = azd + k1[0] * dez + k2[0] * ez + k3[0] * self._iz - dhz + g
        dfx = jxd + c1[0] * ddex + c2[0] * dex + c3[0] * r2x - ddhx
        dfy = jyd + c1[1] * ddey + c2[1] * dey + c3[1] * r2y - ddhy
        dfz = jzd + k1[0] * ddez + k2[0] * dez + k3[0] * r1z - ddhz
        ddfx = sxd + c2[0] * ddex + c3[0] * (ddex + lam2[0] * dex)
        ddfy = syd + c2[1] * ddey + c3[1] * (ddey + lam2[1] * dey)
        ddfz = szd + k2[0] * ddez + k3[0] * (ddez + lam1[0] * dez)

        # tilt and thrust limits on the demand, vertical first
        tilt_sat = False
        if fz < self._fz_min:
            fz, dfz, ddfz, tilt_sat = self._fz_min, 0.0, 0.0, True
        f_max = self._u_max * inv_m
        if fz > f_max:
            fz, dfz, ddfz, tilt_sat = f_max, 0.0, 0.0, True
        h2 = fx * fx + fy * fy
        hmax = fz * self._tan_tilt
        hmax2 = hmax * hmax
        rest2 = f_max * f_max - fz * fz
        if rest2 < hmax2:
            hmax2 = rest2
        if h2 > hmax2:
            kk = _sqrt(hmax2 / h2)
            fx, fy, dfx, dfy = fx * kk, fy * kk, dfx * kk, dfy * kk
            ddfx, ddfy = ddfx * kk, ddfy * kk
            tilt_sat = True

        # 3. attitude demand as angles, with derivatives
        phid, thd, dphid, dthd, ddphid, ddthd = attitude_from_thrust(
            fx, fy, fz, dfx, dfy, dfz, ddfx, ddfy, ddfz)

        # 4. collective thrust (eq 22, z row)
        cc = b3z if b3z > self._cos_floor else self._cos_floor
        u = m * fz / cc
        thrust_sat = False
        if u > self._u_max:
            u, thrust_sat = self._u_max, True

        # 5. attitude rows of eq 29 with V_r
        epsi = psid - psi
        if epsi > _PI or epsi < -_PI:
            epsi = (epsi + _PI) % _TWO_PI - _PI
        ephi, eth = phid - phi, thd - th
        dephi, deth, depsi = dphid - dphi, dthd - dth, dpsid - dpsi
        r1phi = dephi + lam1[1] * ephi
        r1th = deth + lam1[2] * eth
        r1psi = depsi + lam1[3] * epsi
        if dt > 0.0 and not self._sat_torque:
            imax = self._imax
            v = self._iphi + r1phi * dt
            self._iphi = imax[1] if v > imax[1] else (-imax[1] if v < -imax[1] else v)
            v = self._ith + r1th * dt
            self._ith = imax[2] if v > imax[2] else (-imax[2] if v < -imax[2] else v)
            v = self._ipsi + r1psi * dt
            self._ipsi = imax[3] if v > imax[3] else (-imax[3] if v < -imax[3] else v)
        u_m = u * inv_m
        # A-tilde (eq 41) with the paper's sine demands: theta_d = -m a_x / u, phi_d = m a_y / u
        at1 = fx / u_m + sth
        at2 = fy / u_m - b3y
        p22, p33 = self._p22, self._p33
        nn = u_m * (self._q11 * r2x * at1 + self._q22 * r2y * at2)
        dd = p22 * p22 * r1phi * r1phi + p33 * p33 * r1th * r1th
        if dd < self._eps:
            dd = self._eps
        vrphi = p22 * r1phi * nn / dd
        vrth = p33 * r1th * nn / dd
        vphi = ddphid + k1[1] * dephi + k2[1] * ephi + k3[1] * self._iphi + vrphi
        vth = ddthd + k1[2] * deth + k2[2] * eth + k3[2] * self._ith + vrth
        vpsi = ddpsid + k1[3] * depsi + k2[3] * epsi + k3[3] * self._ipsi

        # 6. inversion of eq 16 with the implicit Omega
        ix, iy, iz, jp = self._ix, self._iy, self._iz, self._jp
        a0 = ix * vphi + (iy - iz) * dth * dpsi
        b0 = iy * vth + (iz - ix) * dphi * dpsi
        tpsi = iz * vpsi + (ix - iy) * dphi * dth
        gphi, gth = -jp * dth, jp * dphi
        r_1, r_2, r_3, r_4 = self._minv
        s1, s2, s3, s4 = self._spins
        f10 = r_1[0] * u + r_1[1] * a0 + r_1[2] * b0 + r_1[3] * tpsi
        f20 = r_2[0] * u + r_2[1] * a0 + r_2[2] * b0 + r_2[3] * tpsi
        f30 = r_3[0] * u + r_3[1] * a0 + r_3[2] * b0 + r_3[3] * tpsi
        f40 = r_4[0] * u + r_4[1] * a0 + r_4[2] * b0 + r_4[3] * tpsi
        g1 = r_1[1] * gphi + r_1[2] * gth
        g2 = r_2[1] * gphi + r_2[2] * gth
        g3 = r_3[1] * gphi + r_3[2] * gth
        g4 = r_4[1] * gphi + r_4[2] * gth
        inv_k = self._inv_k
        hk = 0.5 * inv_k
        om = self._omega
        for _ in range(8):
            h = om
            dh_ = 1.0
            f = f10 + g1 * om
            if f > 0.0:
                w = _sqrt(f * inv_k)
                h += s1 * w
                dh_ += s1 * g1 * hk / w
            f = f20 + g2 * om
            if f > 0.0:
                w = _sqrt(f * inv_k)
                h += s2 * w
                dh_ += s2 * g2 * hk / w
            f = f30 + g3 * om
            if f > 0.0:
                w = _sqrt(f * inv_k)
                h += s3 * w
                dh_ += s3 * g3 * hk / w
            f = f40 + g4 * om
            if f > 0.0:
                w = _sqrt(f * inv_k)
                h += s4 * w
                dh_ += s4 * g4 * hk / w
            step = h / dh_ if dh_ > 0.1 else h  # fixed-point step if Newton's slope collapses
            om -= step
            if -1e-9 < step < 1e-9:
                break
        if om != om or om - om != 0.0:
            om = 0.0
        tphi, tth = a0 + gphi * om, b0 + gth * om

        # 7. rotor bounds
        f1, f2, f3, f4 = f10 + g1 * om, f20 + g2 * om, f30 + g3 * om, f40 + g4 * om
        lo, hi = self._f_lo, self._f_hi
        torque_sat = False
        if not (lo <= f1 <= hi and lo <= f2 <= hi and lo <= f3 <= hi and lo <= f4 <= hi):
            alloc = self.allocation
            if self._priority:
                fs, t_chg, q_chg = alloc.project(u, tphi, tth, tpsi)
                thrust_sat = thrust_sat or t_chg
                torque_sat = q_chg
            else:
                fs = alloc.clip((f1, f2, f3, f4))
                thrust_sat = torque_sat = True
            u, tphi, tth, tpsi = alloc.wrench(fs)
            om = alloc.omega(fs)
        self._omega = om

        # remember for the next step: model acceleration (observer), thrust, saturation
        if self._obs_on:
            uu = u * inv_m
            am = self._am
            am[0], am[1], am[2] = uu * b3x, uu * b3y, uu * b3z - g
        self._u_prev = u
        self._sat_thrust, self._sat_tilt, self._sat_torque = thrust_sat, tilt_sat, torque_sat
        return ControlOutput(
            u, (tphi, tth, tpsi), (phid, thd, psid), (dphid, dthd, dpsid),
            (ddphid, ddthd, ddpsid), (vphi, vth, vpsi), (r1z, r1phi, r1th, r1psi), (r2x, r2y),
            (vrphi, vrth), om, thrust_sat, tilt_sat, frozen,
        )
