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

from quadinv_mav import native
from quadinv_mav.config.vehicle import VehicleParams
from quadinv_mav.control.allocation import Allocation
from quadinv_mav.control.fastinit import fast_constructor
from quadinv_mav.control.gains import Gains
from quadinv_mav.control.limits import Limits
from quadinv_mav.control.types import ControlOutput, Reference, State
from quadinv_mav.errors import ControlInputError as ControlInputError

_PI = math.pi
_TWO_PI = 2.0 * math.pi


def _clamp_limit(gain: float, limit: float) -> float:
    """Bound of an integral state so that gain * state stays within +-limit."""
    return limit / gain if gain > 0.0 else math.inf


_make_output = fast_constructor(ControlOutput)

# The step's constants and state as fixed-length typed tuples: one unpack per step in pure
# Python, and unboxed C doubles in the compiled twin (quadinv_mav/native.py; 5 us vs 17 us).
_Constants = tuple[  # 75 floats, in the order of the unpack in update()
    float, float, float, float, float, float, float, float, float, float, float, float,
    float, float, float, float, float, float, float, float, float, float, float, float,
    float, float, float, float, float, float, float, float, float, float, float, float,
    float, float, float, float, float, float, float, float, float, float, float, float,
    float, float, float, float, float, float, float, float, float, float, float, float,
    float, float, float, float, float, float, float, float, float, float, float, float,
    float, float, float,
]
_StepState = tuple[  # t_prev, 6 integrals, 15 observer, Omega, u_prev; 4 flags; Omega before
    float, float, float, float, float, float, float, float, float, float, float, float,
    float, float, float, float, float, float, float, float, float, float, float, float,
    bool, bool, bool, bool, float,
]


class DynamicInversionController:
    """Dynamic inversion inner loop + zero-dynamics stabilising outer loop (paper Fig. 2)."""

    def __init__(self, vehicle: VehicleParams, gains: Gains, limits: Limits | None = None) -> None:
        limits = limits if limits is not None else Limits()
        self.vehicle, self.gains, self.limits = vehicle, gains, limits
        self.allocation = alloc = Allocation(vehicle, limits.rotor_min_fraction)
        m = vehicle.mass_kg
        g = vehicle.gravity_m_s2
        ix, iy, iz = vehicle.inertia_kg_m2
        w = gains.observer_bandwidth_rad_s
        self._obs_on = w > 0.0
        lim = limits
        k1, k2, k3 = gains.k1, gains.k2, gains.k3
        c1, c2, c3 = gains.c1, gains.c2, gains.c3
        l1, l2 = gains.lambda1, gains.lambda2
        u_min = max(4.0 * alloc.f_min_n, 0.1 * m * g)
        u_max = lim.thrust_max_fraction * 4.0 * vehicle.motor_max_thrust_n
        ia, ig = lim.max_integral_accel_m_s2, lim.max_integral_ang_accel_rad_s2
        r1, r2, r3, r4 = alloc.inverse
        self._priority = lim.attitude_priority
        # every constant of the step, unpacked once per update (see update())
        self._k: _Constants = (
            m, 1.0 / m, g, ix, iy, iz, vehicle.rotor_inertia_kg_m2, 1.0 / vehicle.thrust_coeff_n_s2,
            l1[0], l1[1], l1[2], l1[3], k1[0], k1[1], k1[2], k1[3], k2[0], k2[1], k2[2], k2[3],
            k3[0], k3[1], k3[2], k3[3], l2[0], l2[1], c1[0], c1[1], c2[0], c2[1], c3[0], c3[1],
            gains.p_s[0], gains.p_s[1], gains.q1[0], gains.q1[1], gains.epsilon,
            3.0 * w, 3.0 * w * w, w * w * w, lim.max_disturbance_accel_m_s2,
            math.tan(math.radians(lim.max_tilt_deg)),
            math.cos(math.radians(lim.inversion_tilt_deg)),
            u_max, u_min / m, lim.max_dt_s,
            _clamp_limit(k3[0], ia), _clamp_limit(k3[1], ig), _clamp_limit(k3[2], ig),
            _clamp_limit(k3[3], ig), _clamp_limit(c3[0], ia), _clamp_limit(c3[1], ia),
            r1[0], r1[1], r1[2], r1[3], r2[0], r2[1], r2[2], r2[3],
            r3[0], r3[1], r3[2], r3[3], r4[0], r4[1], r4[2], r4[3],
            alloc.spins[0], alloc.spins[1], alloc.spins[2], alloc.spins[3],
            alloc.f_min_n, alloc.f_max_n,
            vehicle.linear_drag_n_s_m / m,
        )
        self.reset()

    def reset(self) -> None:
        """Forget integrators, observer and warm starts (call before a new flight)."""
        m, g = self.vehicle.mass_kg, self.vehicle.gravity_m_s2
        # t_prev, integrals (z, phi, theta, psi, x, y), observer v-hat, d-hat, d-hat rate,
        # innovation, model acceleration (x, y, z each), Omega, u_prev, saturation flags,
        # observer initialised, the Omega before last (for the extrapolated warm start)
        self._s: _StepState = (math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                               0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                               0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                               0.0, m * g, False, False, False, False, 0.0)

    @property
    def disturbance_estimate_nwu_m_s2(self) -> tuple[float, float, float]:
        """The observer's input-disturbance acceleration (NWU, m/s^2)."""
        s = self._s
        return (s[10], s[11], s[12])

    @property
    def integrals(self) -> tuple[float, float, float, float, float, float]:
        """Integrator states: integral of r1 (z, phi, theta, psi) and of r2 (x, y)."""
        s = self._s
        return (s[1], s[2], s[3], s[4], s[5], s[6])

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
        if not -1.5 < th < 1.5:
            raise ControlInputError(f"theta {th!r} rad: the paper's angles are singular at 90 deg")
        (m, inv_m, g, ix, iy, iz, jp, inv_k,
         lz, lphi, lth, lpsi, k1z, k1phi, k1th, k1psi, k2z, k2phi, k2th, k2psi,
         k3z, k3phi, k3th, k3psi, lx, ly, c1x, c1y, c2x, c2y, c3x, c3y,
         p22, p33, q11, q22, eps, ol1, ol2, ol3, dmax, tan_tilt, cos_floor, u_max, fz_min, max_dt,
         imz, imphi, imth, impsi, imx, imy, m10, m11, m12, m13, m20, m21, m22, m23,
         m30, m31, m32, m33, m40, m41, m42, m43, s1, s2, s3, s4, f_lo, f_hi, kdv) = self._k
        (t_prev, iz_, iphi, ith, ipsi, jx, jy, vhx, vhy, vhz, dhx, dhy, dhz, ddhx, ddhy, ddhz,
         inx, iny, inz, amx, amy, amz, om, u_prev, sat_thrust, sat_tilt, sat_torque,
         obs_init, om_prev) = self._s
        dt = t_s - t_prev
        if not 0.0 < dt <= max_dt:  # first call (t_prev NaN), time jump or time going back
            dt = 0.0

        sphi, cphi, sth, cth = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
        b3x, b3y, b3z = -sth, cth * sphi, cth * cphi

        # 1. disturbance observer: propagate the last step (forward Euler), new innovation
        if self._obs_on:
            if not obs_init or (dt == 0.0 and t_s != t_prev):
                # first call or a time jump: restart the velocity estimate at the measurement
                vhx, vhy, vhz, obs_init = vx, vy, vz, True
            elif dt > 0.0:
                vhx += dt * (amx + dhx + ol1 * inx)
                vhy += dt * (amy + dhy + ol1 * iny)
                vhz += dt * (amz + dhz + ol1 * inz)
                dhx += dt * (ddhx + ol2 * inx)
                dhy += dt * (ddhy + ol2 * iny)
                dhz += dt * (ddhz + ol2 * inz)
                ddhx += dt * ol3 * inx
                ddhy += dt * ol3 * iny
                ddhz += dt * ol3 * inz
                if not (-dmax < dhx < dmax and -dmax < dhy < dmax and -dmax < dhz < dmax):
                    # clamp the estimate and stop its rate from winding up
                    if not -dmax < dhx < dmax:
                        dhx, ddhx = (dmax if dhx > 0.0 else -dmax), 0.0
                    if not -dmax < dhy < dmax:
                        dhy, ddhy = (dmax if dhy > 0.0 else -dmax), 0.0
                    if not -dmax < dhz < dmax:
                        dhz, ddhz = (dmax if dhz > 0.0 else -dmax), 0.0
            inx, iny, inz = vx - vhx, vy - vhy, vz - vhz

        # 2. outer loop (x, y) and z row; errors e = desired - actual (eqs 25, 42)
        ex, ey, ez = xd - x, yd - y, zd - z
        dex, dey, dez = vxd - vx, vyd - vy, vzd - vz
        um = u_prev * inv_m
        ddex = axd - um * b3x + kdv * vx - dhx
        ddey = ayd - um * b3y + kdv * vy - dhy
        ddez = azd - um * b3z + g + kdv * vz - dhz
        r2x, r2y = dex + lx * ex, dey + ly * ey
        r1z = dez + lz * ez
        frozen = sat_thrust or sat_tilt or sat_torque
        if dt > 0.0:
            if not (sat_tilt or sat_thrust):
                jx += r2x * dt
                jx = imx if jx > imx else (-imx if jx < -imx else jx)
                jy += r2y * dt
                jy = imy if jy > imy else (-imy if jy < -imy else jy)
            if not sat_thrust:
                iz_ += r1z * dt
                iz_ = imz if iz_ > imz else (-imz if iz_ < -imz else iz_)
        # specific thrust demand F = a_des + g e_z + drag compensation - disturbance
        fx = axd + c1x * dex + c2x * ex + c3x * jx + kdv * vx - dhx
        fy = ayd + c1y * dey + c2y * ey + c3y * jy + kdv * vy - dhy
        fz = azd + k1z * dez + k2z * ez + k3z * iz_ + kdv * vz - dhz + g
        dfx = jxd + c1x * ddex + c2x * dex + c3x * r2x + kdv * (axd - ddex) - ddhx
        dfy = jyd + c1y * ddey + c2y * dey + c3y * r2y + kdv * (ayd - ddey) - ddhy
        dfz = jzd + k1z * ddez + k2z * dez + k3z * r1z + kdv * (azd - ddez) - ddhz
        ddfx = sxd + c2x * ddex + c3x * (ddex + lx * dex) + kdv * jxd
        ddfy = syd + c2y * ddey + c3y * (ddey + ly * dey) + kdv * jyd
        ddfz = szd + k2z * ddez + k3z * (ddez + lz * dez) + kdv * jzd

        # tilt and thrust limits on the demand, vertical first
        tilt_sat = False
        if fz < fz_min:
            fz, dfz, ddfz, tilt_sat = fz_min, 0.0, 0.0, True
        f_max = u_max * inv_m
        if fz > f_max:
            fz, dfz, ddfz, tilt_sat = f_max, 0.0, 0.0, True
        h2 = fx * fx + fy * fy
        hmax2 = fz * tan_tilt
        hmax2 *= hmax2
        rest2 = f_max * f_max - fz * fz
        if rest2 < hmax2:
            hmax2 = rest2
        if h2 > hmax2:
            kk = math.sqrt(hmax2 / h2)
            fx, fy, dfx, dfy = fx * kk, fy * kk, dfx * kk, dfy * kk
            ddfx, ddfy = ddfx * kk, ddfy * kk
            tilt_sat = True

        # 3. attitude demand as angles with derivatives (flatness.attitude_from_thrust, inlined)
        rho2 = fy * fy + fz * fz
        rho = math.sqrt(rho2)
        n2 = rho2 + fx * fx
        fa = fz * dfy - fy * dfz
        fb = fy * dfy + fz * dfz
        dphid = fa / rho2
        ddphid = ((fz * ddfy - fy * ddfz) * rho2 - 2.0 * fa * fb) / (rho2 * rho2)
        drho = fb / rho
        ddrho = (dfy * dfy + fy * ddfy + dfz * dfz + fz * ddfz) / rho - fb * fb / (rho2 * rho)
        num = fx * drho - rho * dfx
        dthd = num / n2
        ddthd = ((fx * ddrho - rho * ddfx) * n2 - num * 2.0 * (fx * dfx + fb)) / (n2 * n2)
        phid = math.atan2(fy, fz)
        thd = math.atan2(-fx, rho)

        # 4. collective thrust (eq 22, z row)
        u = m * fz / (b3z if b3z > cos_floor else cos_floor)
        thrust_sat = False
        if u > u_max:
            u, thrust_sat = u_max, True

        # 5. attitude rows of eq 29 with V_r
        epsi = psid - psi
        if epsi > _PI or epsi < -_PI:
            epsi = (epsi + _PI) % _TWO_PI - _PI
        ephi, eth = phid - phi, thd - th
        dephi, deth, depsi = dphid - dphi, dthd - dth, dpsid - dpsi
        r1phi = dephi + lphi * ephi
        r1th = deth + lth * eth
        r1psi = depsi + lpsi * epsi
        if dt > 0.0 and not sat_torque:
            iphi += r1phi * dt
            iphi = imphi if iphi > imphi else (-imphi if iphi < -imphi else iphi)
            ith += r1th * dt
            ith = imth if ith > imth else (-imth if ith < -imth else ith)
            ipsi += r1psi * dt
            ipsi = impsi if ipsi > impsi else (-impsi if ipsi < -impsi else ipsi)
        u_m = u * inv_m
        # A-tilde (eq 41) with the paper's sine demands theta_d = -m a_x / u, phi_d = m a_y / u
        nn = u_m * (q11 * r2x * (fx / u_m + sth) + q22 * r2y * (fy / u_m - b3y))
        dd = p22 * p22 * r1phi * r1phi + p33 * p33 * r1th * r1th
        nn /= dd if dd > eps else eps
        vrphi = p22 * r1phi * nn
        vrth = p33 * r1th * nn
        vphi = ddphid + k1phi * dephi + k2phi * ephi + k3phi * iphi + vrphi
        vth = ddthd + k1th * deth + k2th * eth + k3th * ith + vrth
        vpsi = ddpsid + k1psi * depsi + k2psi * epsi + k3psi * ipsi

        # 6. inversion of eq 16 with the implicit Omega (warm-started Newton)
        a0 = ix * vphi + (iy - iz) * dth * dpsi
        b0 = iy * vth + (iz - ix) * dphi * dpsi
        tpsi = iz * vpsi + (ix - iy) * dphi * dth
        gphi, gth = -jp * dth, jp * dphi
        f10 = m10 * u + m11 * a0 + m12 * b0 + m13 * tpsi
        f20 = m20 * u + m21 * a0 + m22 * b0 + m23 * tpsi
        f30 = m30 * u + m31 * a0 + m32 * b0 + m33 * tpsi
        f40 = m40 * u + m41 * a0 + m42 * b0 + m43 * tpsi
        g1 = m11 * gphi + m12 * gth
        g2 = m21 * gphi + m22 * gth
        g3 = m31 * gphi + m32 * gth
        g4 = m41 * gphi + m42 * gth
        hk = 0.5 * inv_k
        om_last = om
        if dt > 0.0:
            om += om - om_prev  # linear extrapolation: one Newton step then usually suffices
        for _ in range(12):
            h = om
            dh_ = 1.0
            f = f10 + g1 * om
            if f > 0.0:
                w = math.sqrt(f * inv_k)
                h += s1 * w
                dh_ += s1 * g1 * hk / w
            f = f20 + g2 * om
            if f > 0.0:
                w = math.sqrt(f * inv_k)
                h += s2 * w
                dh_ += s2 * g2 * hk / w
            f = f30 + g3 * om
            if f > 0.0:
                w = math.sqrt(f * inv_k)
                h += s3 * w
                dh_ += s3 * g3 * hk / w
            f = f40 + g4 * om
            if f > 0.0:
                w = math.sqrt(f * inv_k)
                h += s4 * w
                dh_ += s4 * g4 * hk / w
            # Newton; a plain fixed-point step only where the slope vanishes
            step = h / dh_ if (dh_ > 1e-3 or dh_ < -1e-3) else h
            om -= step
            # quadratic convergence: after a step below 1e-3 rad/s the error left is ~1e-8
            if -1e-3 < step < 1e-3:
                break
        else:
            # No consistent Omega with positive rotor forces (large Jp x rates, PITFALLS 5):
            # keep the warm start's torques and report the rotor speeds they really give.
            om = om_last
            om = self.allocation.omega((f10 + g1 * om, f20 + g2 * om, f30 + g3 * om,
                                        f40 + g4 * om)) if om - om == 0.0 else 0.0
        if om - om != 0.0:
            om = 0.0
        tphi, tth = a0 + gphi * om, b0 + gth * om

        # 7. rotor bounds
        f1, f2, f3, f4 = f10 + g1 * om, f20 + g2 * om, f30 + g3 * om, f40 + g4 * om
        torque_sat = False
        if not (f_lo <= f1 <= f_hi and f_lo <= f2 <= f_hi and f_lo <= f3 <= f_hi
                and f_lo <= f4 <= f_hi):
            alloc = self.allocation
            if self._priority:
                fs, t_chg, torque_sat = alloc.project(u, tphi, tth, tpsi)
                thrust_sat = thrust_sat or t_chg
            else:
                fs = alloc.clip((f1, f2, f3, f4))
                thrust_sat = torque_sat = True
            u, tphi, tth, tpsi = alloc.wrench(fs)
            om = alloc.omega(fs)

        # Every input reaches these outputs, so one check catches NaN/inf anywhere (the state
        # below is only stored when it passes).
        chk = u + tphi + tth + tpsi + phid + thd + psid + t_s
        if chk - chk != 0.0:
            raise ControlInputError(f"controller input not finite at t={t_s!r}: {state!r} {ref!r}")
        # remember for the next step: observer model acceleration, thrust, saturation
        uu = u * inv_m
        self._s = (t_s, iz_, iphi, ith, ipsi, jx, jy, vhx, vhy, vhz, dhx, dhy, dhz,
                   ddhx, ddhy, ddhz, inx, iny, inz, uu * b3x - kdv * vx, uu * b3y - kdv * vy,
                   uu * b3z - g - kdv * vz, om, u,
                   thrust_sat, tilt_sat, torque_sat, obs_init, om_last)
        return _make_output(
            u, (tphi, tth, tpsi), (phid, thd, psid), (dphid, dthd, dpsid),
            (ddphid, ddthd, ddpsid), (vphi, vth, vpsi), (r1z, r1phi, r1th, r1psi), (r2x, r2y),
            (vrphi, vrth), om, thrust_sat, tilt_sat, frozen,
        )


# The compiled twin (mypyc, built by setup.py from this very file) when it is present and
# current; this module's own definitions otherwise (quadinv_mav/native.py).
NATIVE = native.bind_twin(globals(), ("DynamicInversionController",))
"""True when ``DynamicInversionController`` is the compiled twin's."""
