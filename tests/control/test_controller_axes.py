"""Each axis of the control law against docs/CONTROLLER.md's equations, with gains that differ
on every axis (the shipped gains are equal on x/y and phi/theta, which hides a swapped index).

The reference below is written from the documented steps (outer loop, F and its derivatives,
flatness.py's angles, eq 22's collective, eq 29's rows with V_r of eqs 55-56), not from the
controller's code; observer off, demand away from every limit, so the documented equations are
the whole law. Two steps: the first with zero integrals, the second with the integrals the first
step's dt left.
"""

from __future__ import annotations

import math

import pytest

from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.controller import DynamicInversionController
from quadinv_mav.control.flatness import attitude_from_thrust
from quadinv_mav.control.gains import Gains
from quadinv_mav.control.limits import Limits
from quadinv_mav.control.types import Reference, State
from quadinv_mav.model.quadrotor import PaperQuadrotor

SIH = load_vehicle(vehicle_path("sih_quadx"))
# every axis its own gains (poles: attitude 4.5..6 rad/s, x/y at most 2 rad/s)
ASYM = Gains(lambda1=(2.0, 5.0, 6.0, 2.5), r=(4.0, 10.0, 12.0, 5.0), k3=(4.0, 25.0, 30.0, 5.0),
             lambda2=(1.5, 1.2), s0=(3.0, 2.5), c3=(2.25, 1.5), p_s=(1.3, 0.7),
             q1=(0.9, 1.4), epsilon=1e-3)
LIMITS = Limits(max_tilt_deg=60.0, inversion_tilt_deg=65.0, thrust_max_fraction=1.0,
                max_integral_accel_m_s2=50.0, max_integral_ang_accel_rad_s2=500.0)
DT = 0.004

STATE = State((0.3, -0.2, 4.8), (0.1, 0.05, -0.08), (0.04, -0.03, 0.2), (0.02, -0.01, 0.03))
REF = Reference((0.0, 0.1, 5.0), (0.2, -0.1, 0.05), (0.3, -0.2, 0.1), (0.05, 0.04, -0.03),
                (0.02, -0.01, 0.02), psi_rad=0.35, psi_dot_rad_s=0.1, psi_ddot_rad_s2=-0.05)


def reference_law(s: State, r: Reference, integrals: tuple[float, ...], u_prev: float,
                  g: Gains = ASYM, lim: Limits = LIMITS, dh=(0.0, 0.0, 0.0),
                  ddh=(0.0, 0.0, 0.0)) -> dict[str, tuple[float, ...]]:
    """The documented law, one step: r1, r2, eta_d and its derivatives, thrust, v_b, V_r.
    ``dh``, ``ddh``: the observer's disturbance estimate and its rate, subtracted from F, F'
    and from e'' (docs/CONTROLLER.md step 1)."""
    m, grav = SIH.mass_kg, SIH.gravity_m_s2
    kdv = SIH.linear_drag_n_s_m / m
    iz, iphi, ith, ipsi, jx, jy = integrals
    phi, th, psi = s.eta_rad
    b3 = (-math.sin(th), math.cos(th) * math.sin(phi), math.cos(th) * math.cos(phi))
    e = [r.pos_nwu_m[i] - s.pos_nwu_m[i] for i in range(3)]
    de = [r.vel_nwu_m_s[i] - s.vel_nwu_m_s[i] for i in range(3)]
    # e'' with the last step's thrust (the acceleration the model gives)
    dde = [r.acc_nwu_m_s2[i] - u_prev / m * b3[i] + kdv * s.vel_nwu_m_s[i] + (grav if i == 2 else 0)
           - dh[i] for i in range(3)]
    lam2, lam1 = g.lambda2, g.lambda1
    r2 = [de[i] + lam2[i] * e[i] for i in range(2)]
    r1z = de[2] + lam1[0] * e[2]
    # outer loop (eqs 43-50) and the z row (eq 29): gains (C1, C2, C3) per axis, (K1, K2, K3) z
    gx = [(g.c1[i], g.c2[i], g.c3[i], (jx, jy)[i], r2[i], lam2[i]) for i in range(2)]
    gz = (g.k1[0], g.k2[0], g.k3[0], iz, r1z, lam1[0])
    f, df, ddf = [], [], []
    for i, (a1, a2, a3, integ, ri, lam) in enumerate((*gx, gz)):
        a, jerk, snap = r.acc_nwu_m_s2[i], r.jerk_nwu_m_s3[i], r.snap_nwu_m_s4[i]
        v = s.vel_nwu_m_s[i]
        f.append(a + a1 * de[i] + a2 * e[i] + a3 * integ + kdv * v + (grav if i == 2 else 0)
                 - dh[i])
        df.append(jerk + a1 * dde[i] + a2 * de[i] + a3 * ri + kdv * (a - dde[i]) - ddh[i])
        ddf.append(snap + a2 * dde[i] + a3 * (dde[i] + lam * de[i]) + kdv * jerk)
    phid, thd, dphid, dthd, ddphid, ddthd = attitude_from_thrust(*f, *df, *ddf)
    u = m * f[2] / max(b3[2], math.cos(math.radians(lim.inversion_tilt_deg)))
    epsi = (r.psi_rad - psi + math.pi) % (2 * math.pi) - math.pi
    e_att = (phid - phi, thd - th, epsi)
    de_att = (dphid - s.eta_dot_rad_s[0], dthd - s.eta_dot_rad_s[1],
              r.psi_dot_rad_s - s.eta_dot_rad_s[2])
    dd_att = (ddphid, ddthd, r.psi_ddot_rad_s2)
    r1 = [de_att[i] + lam1[i + 1] * e_att[i] for i in range(3)]
    # V_r (Theorem 1, eqs 55-56) on phi and theta
    um = u / m
    a_tilde = (f[0] / um + math.sin(th), f[1] / um - b3[1])
    (p22, p33), (q11, q22) = g.p_s, g.q1
    band = p22**2 * r1[0] ** 2 + p33**2 * r1[1] ** 2
    nn = um * (q11 * r2[0] * a_tilde[0] + q22 * r2[1] * a_tilde[1]) / max(band, g.epsilon)
    v_r = (p22 * r1[0] * nn, p33 * r1[1] * nn)
    ints = (iphi, ith, ipsi)
    v_b = tuple(dd_att[i] + g.k1[i + 1] * de_att[i] + g.k2[i + 1] * e_att[i]
                + g.k3[i + 1] * ints[i] + (v_r[i] if i < 2 else 0.0) for i in range(3))
    return {"r1": (r1z, *r1), "r2": tuple(r2), "eta_d": (phid, thd, r.psi_rad),
            "eta_d_dot": (dphid, dthd, r.psi_dot_rad_s), "eta_d_ddot": (ddphid, ddthd,
                                                                        r.psi_ddot_rad_s2),
            "thrust": (u,), "v_b": v_b, "v_r": v_r}


def _compare(out, want) -> None:
    assert not (out.thrust_saturated or out.tilt_saturated or out.integrator_frozen)
    got = {"r1": out.r1, "r2": out.r2, "eta_d": out.eta_d_rad, "eta_d_dot": out.eta_d_dot_rad_s,
           "eta_d_ddot": out.eta_d_ddot_rad_s2, "thrust": (out.thrust_n,),
           "v_b": out.eta_ddot_cmd_rad_s2, "v_r": out.v_r}
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key


def _second_state() -> State:
    return State((0.29, -0.19, 4.81), (0.12, 0.04, -0.07), (0.045, -0.035, 0.21),
                 (0.025, -0.012, 0.031))


def test_every_axis_follows_the_documented_law_on_the_first_step():
    ctl = DynamicInversionController(SIH, ASYM, LIMITS)
    out = ctl.update(1.0, STATE, REF)
    _compare(out, reference_law(STATE, REF, (0.0,) * 6, SIH.mass_kg * SIH.gravity_m_s2))
    assert ctl.integrals == (0.0,) * 6  # the first call has no dt


def test_the_second_step_integrates_each_filtered_error_with_its_own_gain():
    ctl = DynamicInversionController(SIH, ASYM, LIMITS)
    first = ctl.update(1.0, STATE, REF)
    s2 = _second_state()
    out = ctl.update(1.0 + DT, s2, REF)
    # integrals (z, phi, theta, psi, x, y) = this step's r1, r2 times dt (integrated first)
    want_int = tuple(x * DT for x in (*out.r1, *out.r2))
    assert ctl.integrals == pytest.approx(want_int, rel=1e-12)
    _compare(out, reference_law(s2, REF, want_int, first.thrust_n))


def test_the_inversion_gives_the_commanded_accelerations_on_every_axis():
    """Eq 16 inverted with the implicit Omega: the model (eqs 15-16) driven by the command
    accelerates each angle exactly as v_b asks, here with integrals and V_r in v_b."""
    ctl = DynamicInversionController(SIH, ASYM, LIMITS)
    ctl.update(1.0, STATE, REF)
    s2 = _second_state()
    out = ctl.update(1.0 + DT, s2, REF)
    model = PaperQuadrotor(SIH)
    model.set_command(out.thrust_n, out.tau_nm)
    assert model.omega_rad_s == pytest.approx(out.rotor_speed_sum_rad_s, abs=1e-6)
    d = model.derivative(0.0, (*s2.pos_nwu_m, *s2.vel_nwu_m_s, *s2.eta_rad, *s2.eta_dot_rad_s))
    assert d[9:12] == pytest.approx(out.eta_ddot_cmd_rad_s2, abs=1e-6)


def test_a_controller_without_limits_uses_the_default_limits():
    a = DynamicInversionController(SIH, ASYM).update(1.0, STATE, REF)
    b = DynamicInversionController(SIH, ASYM, Limits()).update(1.0, STATE, REF)
    assert a == b


@pytest.mark.parametrize("fraction", [0.02, 0.15])
def test_the_rotor_floor_comes_from_the_limits(fraction):
    ctl = DynamicInversionController(SIH, ASYM, Limits(rotor_min_fraction=fraction))
    assert ctl.allocation.f_min_n == pytest.approx(fraction * SIH.motor_max_thrust_n)
    assert ctl.allocation.f_max_n == pytest.approx(SIH.motor_max_thrust_n)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_every_integral_is_clamped_at_its_own_limit(sign):
    """Constant errors on all six channels, integrated for 20 s: each integral term K3 x
    integral (C3 for x, y) stops at its own clamp, translational or angular, with the error's
    sign. Gains and clamps differ per channel, so a clamp taken from another channel shows."""
    lim = Limits(max_tilt_deg=60.0, inversion_tilt_deg=65.0, thrust_max_fraction=1.0,
                 max_integral_accel_m_s2=0.05, max_integral_ang_accel_rad_s2=0.3)
    ctl = DynamicInversionController(SIH, ASYM, lim)
    off = 0.01 * sign
    ref = Reference((off, 2 * off, 5.0 + off), psi_rad=off)
    for i in range(5000):
        out = ctl.update(i * DT, State((0.0, 0.0, 5.0), (0.0,) * 3, (0.0, 0.0, 0.0),
                                       (0.0,) * 3), ref)
    assert not out.integrator_frozen
    gains = (*ASYM.k3, *ASYM.c3)
    clamps = (lim.max_integral_accel_m_s2, *(3 * (lim.max_integral_ang_accel_rad_s2,)),
              lim.max_integral_accel_m_s2, lim.max_integral_accel_m_s2)
    terms = [k * x for k, x in zip(gains, ctl.integrals, strict=True)]
    assert [math.copysign(1.0, t) for t in terms[:1] + terms[3:]] == [sign] * 4
    assert [abs(t) for t in terms] == pytest.approx(list(clamps), rel=1e-12)


def test_a_zero_integral_gain_leaves_its_integral_unclamped():
    g = Gains(**{**ASYM.__dict__, "k3": (0.0, 25.0, 30.0, 5.0)})
    lim = Limits(max_integral_accel_m_s2=0.01)
    ctl = DynamicInversionController(SIH, g, lim)
    ref = Reference((0.0, 0.0, 5.05))
    for i in range(2000):
        ctl.update(i * DT, State((0.0, 0.0, 5.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3), ref)
    # r1z = lambda_z * 0.05 = 0.1 m/s for 8 s: 0.8 m, no clamp (0.01 / 0 would be inf anyway)
    assert ctl.integrals[0] == pytest.approx(0.1 * 1999 * DT, rel=1e-9)


@pytest.mark.parametrize(("dt", "integrates"), [(0.1, True), (0.1 + 1e-9, False), (0.0, False)])
def test_a_step_longer_than_max_dt_is_not_integrated(dt, integrates):
    ctl = DynamicInversionController(SIH, ASYM, Limits(max_dt_s=0.1))
    ref = Reference((0.0, 0.0, 5.1))
    hover = State((0.0, 0.0, 5.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
    ctl.update(0.0, hover, ref)
    out = ctl.update(dt, hover, ref)  # from 0: dt exactly as written
    expected = out.r1[0] * dt if integrates else 0.0
    assert ctl.integrals[0] == pytest.approx(expected, rel=1e-12, abs=0.0)


@pytest.mark.parametrize(("theta", "refused"), [(1.5, True), (-1.5, True), (-1.6, True),
                                                (-2.0, True), (1.4999, False), (-1.4999, False)])
def test_theta_at_or_beyond_1_5_rad_either_way_is_refused(theta, refused):
    from quadinv_mav.control.controller import ControlInputError

    ctl = DynamicInversionController(SIH, ASYM, LIMITS)
    s = State((0.0, 0.0, 5.0), (0.0,) * 3, (0.0, theta, 0.0), (0.0,) * 3)
    if refused:
        with pytest.raises(ControlInputError, match="singular"):
            ctl.update(0.0, s, Reference((0.0, 0.0, 5.0)))
    else:
        assert math.isfinite(ctl.update(0.0, s, Reference((0.0, 0.0, 5.0))).thrust_n)


@pytest.mark.parametrize("psi_ref", [0.35, 0.35 + 2 * math.pi, 0.35 - 2 * math.pi,
                                     0.05 + 4 * math.pi, 0.4 - 6 * math.pi])
def test_the_yaw_error_is_wrapped_to_plus_minus_pi(psi_ref):
    ref = Reference(REF.pos_nwu_m, REF.vel_nwu_m_s, REF.acc_nwu_m_s2, REF.jerk_nwu_m_s3,
                    REF.snap_nwu_m_s4, psi_rad=psi_ref, psi_dot_rad_s=0.1, psi_ddot_rad_s2=-0.05)
    out = DynamicInversionController(SIH, ASYM, LIMITS).update(1.0, STATE, ref)
    want = reference_law(STATE, ref, (0.0,) * 6, SIH.mass_kg * SIH.gravity_m_s2)
    # r1_psi = e_psi' + lambda e_psi with e_psi in [-pi, pi]
    assert abs(out.r1[3] - (0.1 - STATE.eta_dot_rad_s[2])) <= ASYM.lambda1[3] * math.pi
    _compare(out, want)


def test_the_disturbance_estimate_enters_the_demand_and_its_derivative():
    """Observer on: on the third step the estimate (public) and its rate (= estimate x w/3
    there: both come from the one innovation of the second step) are subtracted from F, F'
    and e''; the law with them is the documented one again."""
    w = 6.0
    g = Gains(**{**ASYM.__dict__, "observer_bandwidth_rad_s": w})
    ctl = DynamicInversionController(SIH, g, LIMITS)
    s2 = _second_state()
    s3 = State((0.28, -0.18, 4.82), (0.2, -0.1, -0.15), s2.eta_rad, s2.eta_dot_rad_s)
    ctl.update(1.0, STATE, REF)
    ctl.update(1.0 + DT, s2, REF)
    ints_before = ctl.integrals
    out = ctl.update(1.0 + 2 * DT, s3, REF)
    dh = ctl.disturbance_estimate_nwu_m_s2
    assert min(abs(x) for x in dh) > 1e-5  # an estimate on every axis
    ddh = tuple(x * w / 3.0 for x in dh)
    ints = tuple(a + b * DT for a, b in zip(ints_before, (*out.r1, *out.r2), strict=True))
    assert ctl.integrals == pytest.approx(ints, rel=1e-12)
    prev = DynamicInversionController(SIH, g, LIMITS)
    prev.update(1.0, STATE, REF)
    u_prev = prev.update(1.0 + DT, s2, REF).thrust_n
    _compare(out, reference_law(s3, REF, ints, u_prev, g=g, dh=dh, ddh=ddh))


HOVER = State((0.0, 0.0, 5.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)


@pytest.mark.parametrize("fraction", [0.02, 0.15])
def test_a_dive_demand_is_held_at_the_minimum_collective(fraction):
    """F_z >= u_min / m with u_min = max(4 rotor minimums, 0.1 m g): 0.981 N for the sih_quadx
    with 2 % rotor minimum, 4 x 0.75 = 3 N with 15 %."""
    lim = Limits(max_tilt_deg=60.0, inversion_tilt_deg=65.0, thrust_max_fraction=1.0,
                 rotor_min_fraction=fraction)
    out = DynamicInversionController(SIH, ASYM, lim).update(0.0, HOVER,
                                                             Reference((0.0, 0.0, -50.0)))
    u_min = max(4 * fraction * SIH.motor_max_thrust_n, 0.1 * SIH.mass_kg * SIH.gravity_m_s2)
    assert out.thrust_n == pytest.approx(u_min, rel=1e-12) and out.tilt_saturated
    assert out.eta_d_rad[:2] == (0.0, 0.0) and out.eta_d_dot_rad_s[:2] == (0.0, 0.0)


@pytest.mark.parametrize("fraction", [1.0, 0.8])
def test_a_climb_demand_is_held_at_the_maximum_collective(fraction):
    lim = Limits(max_tilt_deg=60.0, inversion_tilt_deg=65.0, thrust_max_fraction=fraction)
    out = DynamicInversionController(SIH, ASYM, lim).update(0.0, HOVER,
                                                             Reference((0.0, 0.0, 80.0)))
    u_max = fraction * 4 * SIH.motor_max_thrust_n
    assert out.thrust_n == pytest.approx(u_max, rel=1e-12)
    assert out.tilt_saturated and not out.thrust_saturated


def test_near_full_thrust_the_horizontal_demand_gets_only_what_is_left():
    """|F| <= u_max / m before the tilt limit: with F_z at 0.9 of it, a large horizontal demand
    is cut to sqrt(1 - 0.81) of it, a 25.8 deg tilt (the 60 deg limit would allow more)."""
    m, u_max = SIH.mass_kg, 4 * SIH.motor_max_thrust_n
    fz = 0.9 * u_max / m
    dz = (fz - SIH.gravity_m_s2) / ASYM.k2[0]  # the z error that asks for that F_z
    ref = Reference((40.0, -30.0, 5.0 + dz))
    lim = Limits(max_tilt_deg=60.0, inversion_tilt_deg=65.0, thrust_max_fraction=1.0)
    out = DynamicInversionController(SIH, ASYM, lim).update(0.0, HOVER, ref)
    phi_d, theta_d, _ = out.eta_d_rad
    tilt = math.acos(math.cos(phi_d) * math.cos(theta_d))
    assert out.tilt_saturated
    assert math.tan(tilt) == pytest.approx(0.19**0.5 / 0.9, rel=1e-9)
    # and the direction is the demand's: (x, y) errors (40, -30) m, pitch forward, roll left
    assert math.tan(phi_d) / math.tan(-theta_d) * math.cos(phi_d) == pytest.approx(
        -30.0 * ASYM.c2[1] / (40.0 * ASYM.c2[0]), rel=1e-9)


def test_beyond_the_inversion_tilt_the_collective_stops_growing():
    """u = m F_z / max(cos theta cos phi, cos(inversion_tilt)): at 51.6 deg of roll with a 45
    deg inversion tilt the divisor is cos 45 deg (the demand: 45 deg of roll, the tilt limit)."""
    lim = Limits(max_tilt_deg=45.0, inversion_tilt_deg=45.0, thrust_max_fraction=1.0)
    s = State((0.0, 0.0, 5.0), (0.0,) * 3, (0.9, 0.0, 0.0), (0.0,) * 3)
    ref = Reference((0.0, 20.0, 5.0))
    out = DynamicInversionController(SIH, ASYM, lim).update(0.0, s, ref)
    assert out.eta_d_rad[0] == pytest.approx(math.radians(45.0), rel=1e-12)
    assert not out.thrust_saturated
    want = reference_law(s, ref, (0.0,) * 6, SIH.mass_kg * SIH.gravity_m_s2, lim=lim)
    assert out.thrust_n == pytest.approx(want["thrust"][0], rel=1e-12)
    assert out.thrust_n == pytest.approx(SIH.mass_kg * SIH.gravity_m_s2 / math.cos(math.pi / 4),
                                         rel=1e-9)


def test_a_thrust_limited_step_freezes_the_translational_integrals_next_step():
    """Tilted 60 deg and asked to climb, the collective hits its maximum: the next step
    integrates none of z, x, y (their channels are saturated)."""
    lim = Limits(max_tilt_deg=60.0, inversion_tilt_deg=65.0, thrust_max_fraction=1.0)
    ctl = DynamicInversionController(SIH, ASYM, lim)
    s = State((0.1, -0.1, 5.0), (0.0,) * 3, (0.0, 1.05, 0.0), (0.0,) * 3)
    ref = Reference((0.0, 0.0, 6.0))
    first = ctl.update(0.0, s, ref)
    assert first.thrust_saturated
    out = ctl.update(DT, s, ref)
    assert out.integrator_frozen
    iz, _, _, _, jx, jy = ctl.integrals
    assert (iz, jx, jy) == (0.0, 0.0, 0.0)


def test_the_inversion_on_the_plus_layout_gives_the_commanded_accelerations():
    """The paper's vehicle (plus layout, Jp = 2 kg m^2): each rotor's row of eq 10's inverse
    differs there (rotor 1 takes tau_phi but not tau_theta), and Omega, through Jp, feeds back
    into the torques: the model driven by the command still gives v_b exactly."""
    paper = load_vehicle(vehicle_path("paper"))
    # soft gains: the paper vehicle (I = 5 kg m^2) has about 10 N m of torque
    soft = Gains(lambda1=(2.0, 1.0, 1.2, 1.0), r=(2.0, 2.0, 2.4, 2.0), k3=(1.0, 1.0, 1.2, 1.0),
                 lambda2=(0.3, 0.25), s0=(0.3, 0.35), c3=(0.04, 0.03), p_s=(2.0, 3.0),
                 q1=(1.5, 0.5), epsilon=1e-6)
    ctl = DynamicInversionController(paper, soft, LIMITS)
    s = State((0.01, -0.01, 5.0), (0.0,) * 3, (0.01, -0.01, 0.02), (0.003, -0.002, 0.001))
    out = ctl.update(0.0, s, Reference((0.0, 0.0, 5.0), psi_rad=0.03))
    assert not (out.thrust_saturated or out.tilt_saturated)
    model = PaperQuadrotor(paper)
    model.set_command(out.thrust_n, out.tau_nm)
    assert model.omega_rad_s == pytest.approx(out.rotor_speed_sum_rad_s, abs=1e-6)
    assert abs(out.rotor_speed_sum_rad_s) > 1e-3  # Omega is not trivially zero here
    d = model.derivative(0.0, (*s.pos_nwu_m, *s.vel_nwu_m_s, *s.eta_rad, *s.eta_dot_rad_s))
    assert d[9:12] == pytest.approx(out.eta_ddot_cmd_rad_s2, abs=1e-6)
