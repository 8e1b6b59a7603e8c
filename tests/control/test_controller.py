"""The controller's blocks against the model they invert (no network, no clocks)."""

import math

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.controller import ControlInputError, DynamicInversionController
from quadinv_mav.control.gains import Gains, gains_path, load_gains
from quadinv_mav.control.limits import Limits, load_limits
from quadinv_mav.control.types import Reference, State
from quadinv_mav.model.quadrotor import PaperQuadrotor

PAPER = load_vehicle(vehicle_path("paper"))
SIH = load_vehicle(vehicle_path("sih_quadx"))
SIH_GAINS = load_gains(gains_path("sih_quadx"))
GAINS = Gains(lambda1=(4.0, 10.0, 10.0, 4.0), r=(8.0, 20.0, 20.0, 8.0),
              k3=(16.0, 100.0, 100.0, 16.0), lambda2=(2.0, 2.0), s0=(4.0, 4.0), c3=(4.0, 4.0),
              p_s=(2.0, 3.0), q1=(1.5, 0.5), epsilon=1e-6)
# The paper vehicle (I = 5 kg m^2, l = 1 m) has about 10 N m of torque: soft gains keep
# arbitrary states within it (the few saturated steps are excluded below)
SOFT = Gains(lambda1=(2.0, 1.0, 1.0, 1.0), r=(2.0, 2.0, 2.0, 2.0), k3=(1.0, 1.0, 1.0, 1.0),
             lambda2=(0.3, 0.3), s0=(0.3, 0.3), c3=(0.04, 0.04), p_s=(2.0, 3.0), q1=(1.5, 0.5),
             epsilon=1e-6)
# With Jp = 2 kg m^2 the gyroscopic coupling leaves no consistent Omega (no rotor speeds
# that give the torques they need) beyond rates of about 0.1 rad/s: stay below it.
small = st.floats(-0.5, 0.5)
angle = st.floats(-0.3, 0.3)
rate = st.floats(-0.05, 0.05)


@st.composite
def state_and_ref(draw):
    s = State((draw(small), draw(small), 5.0 + draw(small)),
              (draw(small), draw(small), draw(small)),
              (draw(angle), draw(angle), draw(angle)), (draw(rate), draw(rate), draw(rate)))
    r = Reference((draw(small), draw(small), 5.0 + draw(small)),
                  (draw(small), draw(small), draw(small)), (draw(small), draw(small), draw(small)),
                  (draw(small), draw(small), draw(small)), (draw(small), draw(small), draw(small)),
                  draw(angle), draw(rate), draw(rate))
    return s, r


def _check_inner_loop(vehicle, gains, s, r, *, paper_jp):
    ctl = DynamicInversionController(vehicle, gains, Limits())
    out = ctl.update(0.0, s, r)
    assume(not (out.thrust_saturated or out.tilt_saturated))
    model = PaperQuadrotor(vehicle)
    model.set_command(out.thrust_n, out.tau_nm)
    if paper_jp:
        # Jp = 2 kg m^2: for some states no rotor speeds give the torques they need
        assume(abs(model.omega_rad_s - out.rotor_speed_sum_rad_s) < 1e-3)
    # Newton stops once its step is below 1e-3 rad/s: the root is then known to ~1e-8 rad/s
    assert model.omega_rad_s == pytest.approx(out.rotor_speed_sum_rad_s, abs=1e-6)
    d = model.derivative(0.0, (*s.pos_nwu_m, *s.vel_nwu_m_s, *s.eta_rad, *s.eta_dot_rad_s))
    assert d[9:12] == pytest.approx(out.eta_ddot_cmd_rad_s2, abs=1e-6)
    k1, k2 = gains.k1[0], gains.k2[0]  # first call: integral zero, observer off
    v_z = (r.acc_nwu_m_s2[2] + k1 * (r.vel_nwu_m_s[2] - s.vel_nwu_m_s[2])
           + k2 * (r.pos_nwu_m[2] - s.pos_nwu_m[2]))
    assert d[5] == pytest.approx(v_z, abs=1e-9)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(state_and_ref())
def test_inner_loop_with_matching_model_gives_commanded_accelerations_paper(sr):
    """Eq 23: y1'' = v_b for (z, phi, theta, psi), including the implicit Omega (Jp = 2)."""
    _check_inner_loop(PAPER, SOFT, *sr, paper_jp=True)


@settings(max_examples=200, deadline=None)
@given(state_and_ref())
def test_inner_loop_with_matching_model_gives_commanded_accelerations_sih(sr):
    """The same for a real vehicle: a consistent Omega always exists and is found."""
    gains = Gains(**{**SIH_GAINS.__dict__, "observer_bandwidth_rad_s": 0.0})
    _check_inner_loop(SIH, gains, *sr, paper_jp=False)


# Theorem 1's gains for the V_r tests: p_s and q1 of eq 55, a visible epsilon
VR_GAINS = Gains(**{**SIH_GAINS.__dict__, "p_s": (2.0, 3.0), "q1": (1.5, 0.5), "epsilon": 1e-6,
                    "observer_bandwidth_rad_s": 0.0})
# a wide band (epsilon 1e-2) keeps V_r inside it a few rad/s^2: within the rotors' torque
BAND_GAINS = Gains(**{**VR_GAINS.__dict__, "epsilon": 1e-2})


def _lyapunov_terms(out, s, gains, lim):
    """(r1' P1 V_r, r2' Q1 U_m A-tilde, r1' Ps Ps' r1) of eqs 55-56 from one step's output."""
    phi, th, _ = s.eta_rad
    u_m = out.thrust_n / SIH.mass_kg
    fz = u_m * max(math.cos(th) * math.cos(phi), math.cos(math.radians(lim.inversion_tilt_deg)))
    fy = fz * math.tan(out.eta_d_rad[0])
    fx = -math.tan(out.eta_d_rad[1]) * math.hypot(fy, fz)
    a_tilde = (fx / u_m + math.sin(th), fy / u_m - math.cos(th) * math.sin(phi))  # eq 41
    (p22, p33), (q11, q22) = gains.p_s, gains.q1
    _, r1phi, r1th, _ = out.r1
    r2x, r2y = out.r2
    cross = u_m * (q11 * r2x * a_tilde[0] + q22 * r2y * a_tilde[1])
    lhs = p22 * r1phi * out.v_r[0] + p33 * r1th * out.v_r[1]
    band = p22**2 * r1phi**2 + p33**2 * r1th**2
    return lhs, cross, band


@settings(max_examples=200, deadline=None)
@given(state_and_ref())
def test_v_r_cancels_the_cross_term_outside_the_epsilon_band(sr):
    """Theorem 1: r1' P1 V_r = r2' Q1 U_m A-tilde when r1' Ps Ps' r1 > epsilon (eq 55)."""
    s, r = sr
    lim = Limits()
    out = DynamicInversionController(SIH, VR_GAINS, lim).update(0.0, s, r)
    assume(not (out.thrust_saturated or out.tilt_saturated))
    lhs, cross, band = _lyapunov_terms(out, s, VR_GAINS, lim)
    assume(band > VR_GAINS.epsilon)
    assert lhs == pytest.approx(cross, rel=1e-6, abs=1e-12)


def _state_in_the_band(dr1phi, dr1th, tilt_off=0.1):
    """A state 0.5 m off in x and y (r2 = 0.75 m/s), its attitude ``tilt_off`` rad off the
    demand (A-tilde of eq 41 about 0.1) and its rates those that make r1 (phi, theta) =
    (e' + Lambda e) exactly (-dr1phi, -dr1th). The demand (phi_d, theta_d) depends on position
    and velocity only, its rates on the attitude only: two solves give it exactly."""
    ref = Reference((0.0, 0.0, 5.0))
    pos, zero = (0.5, -0.5, 5.0), (0.0, 0.0, 0.0)
    first = DynamicInversionController(SIH, BAND_GAINS, Limits()).update(
        0.0, State(pos, zero, zero, zero), ref)
    phid, thd = first.eta_d_rad[0], first.eta_d_rad[1]
    eta = (phid + tilt_off, thd - tilt_off, 0.0)
    second = DynamicInversionController(SIH, BAND_GAINS, Limits()).update(
        0.0, State(pos, zero, eta, zero), ref)
    lphi, lth = BAND_GAINS.lambda1[1], BAND_GAINS.lambda1[2]
    rates = (second.eta_d_dot_rad_s[0] + lphi * (phid - eta[0]) + dr1phi,
             second.eta_d_dot_rad_s[1] + lth * (thd - eta[1]) + dr1th, 0.0)
    return State(pos, zero, eta, rates), ref


@pytest.mark.parametrize(("dr1phi", "dr1th"), [(0.01, 0.0), (0.0, -0.02), (-0.01, 0.01),
                                               (0.03, 0.02)])
def test_v_r_is_scaled_down_by_the_band_inside_the_epsilon_band(dr1phi, dr1th):
    """Eq 56: inside the band (r1' Ps Ps' r1 <= epsilon) V_r divides by epsilon instead of the
    band, so r1' P1 V_r = cross term x band / epsilon: the paper's unswitched V_r would cancel
    the whole cross term and grow without bound as r1 -> 0."""
    lim = Limits()
    s, ref = _state_in_the_band(dr1phi, dr1th)
    out = DynamicInversionController(SIH, BAND_GAINS, lim).update(0.0, s, ref)
    assert not (out.thrust_saturated or out.tilt_saturated)
    assert out.r1[1] == pytest.approx(-dr1phi, abs=1e-9)
    assert out.r1[2] == pytest.approx(-dr1th, abs=1e-9)
    lhs, cross, band = _lyapunov_terms(out, s, BAND_GAINS, lim)
    assert 0.0 < band < BAND_GAINS.epsilon  # really inside the band
    assert abs(cross) > 0.5  # and a cross term (r2 x A-tilde) it could not cancel
    assert lhs == pytest.approx(cross * band / BAND_GAINS.epsilon, rel=1e-6)
    # V_r itself: P r1 (cross / epsilon), a few m/s^2 here, never cross / band
    p22, p33 = BAND_GAINS.p_s
    assert out.v_r[0] == pytest.approx(p22 * out.r1[1] * cross / BAND_GAINS.epsilon, rel=1e-6)
    assert out.v_r[1] == pytest.approx(p33 * out.r1[2] * cross / BAND_GAINS.epsilon, rel=1e-6)


def test_v_r_is_zero_where_r1_is_zero():
    """At r1 = 0 exactly the paper's V_r is 0/0; the switched one is exactly 0."""
    s, ref = _state_in_the_band(0.0, 0.0)
    out = DynamicInversionController(SIH, BAND_GAINS, Limits()).update(0.0, s, ref)
    assert abs(out.r1[1]) < 1e-12 and abs(out.r1[2]) < 1e-12
    assert all(math.isfinite(v) and abs(v) < 1e-3 for v in out.v_r)


def _hover(x=0.0):
    return State((x, 0.0, 5.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_xy_integrators_freeze_while_tilt_saturated_and_resume_after():
    ctl = DynamicInversionController(SIH, SIH_GAINS, Limits(max_tilt_deg=10.0))
    ref = Reference((0.0, 0.0, 5.0))
    for i in range(500):  # 100 m off: the demand is tilt-limited every step
        out = ctl.update(i * 0.002, _hover(100.0), ref)
    assert out.tilt_saturated and out.integrator_frozen
    assert ctl.integrals[4] == 0.0
    for i in range(500, 1000):  # 0.1 m off: unsaturated, the integral of r2 builds up
        out = ctl.update(i * 0.002, _hover(0.1), ref)
    assert not out.tilt_saturated
    assert ctl.integrals[4] < -0.05


def test_integral_terms_are_clamped():
    lim = Limits(max_integral_accel_m_s2=0.5)
    ctl = DynamicInversionController(SIH, SIH_GAINS, lim)
    ref = Reference((0.0, 0.0, 5.0))
    for i in range(20000):
        ctl.update(i * 0.01, _hover(0.05), ref)
    assert abs(SIH_GAINS.c3[0] * ctl.integrals[4]) == pytest.approx(0.5)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_refused_and_leaves_the_controller_intact(bad):
    ctl = DynamicInversionController(PAPER, GAINS, Limits())
    ref = Reference((0.0, 0.0, 5.0))
    good = ctl.update(0.0, _hover(0.2), ref)
    before = ctl._s
    with pytest.raises(ControlInputError, match="not finite"):
        ctl.update(0.01, State((bad, 0.0, 5.0), (0.0, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3), ref)
    with pytest.raises(ControlInputError):
        ctl.update(0.01, _hover(0.2), Reference((0.0, 0.0, 5.0), snap_nwu_m_s4=(0.0, bad, 0.0)))
    assert ctl._s == before
    again = ctl.update(0.0, _hover(0.2), ref)
    assert math.isfinite(again.thrust_n) and again.thrust_n == pytest.approx(good.thrust_n)


def test_theta_near_90_degrees_is_refused():
    ctl = DynamicInversionController(PAPER, GAINS, Limits())
    s = State((0.0, 0.0, 5.0), (0.0, 0.0, 0.0), (0.0, 1.56, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(ControlInputError, match="singular"):
        ctl.update(0.0, s, Reference((0.0, 0.0, 5.0)))


def test_attitude_demand_derivatives_come_from_the_reference_jerk_and_snap():
    ctl = DynamicInversionController(PAPER, GAINS, Limits())
    s = _hover()
    ref = Reference((0.0, 0.0, 5.0), jerk_nwu_m_s3=(0.3, 0.0, 0.0), snap_nwu_m_s4=(0.0, 0.2, 0.0))
    out = ctl.update(0.0, s, ref)
    g = PAPER.gravity_m_s2
    assert out.eta_d_dot_rad_s[1] == pytest.approx(-0.3 / g, rel=1e-9)  # theta_d' = -jerk_x / g
    assert out.eta_d_ddot_rad_s2[0] == pytest.approx(0.2 / g, rel=1e-9)  # phi_d'' = snap_y / g


def test_time_going_backwards_does_not_integrate():
    ctl = DynamicInversionController(PAPER, GAINS, Limits())
    ref = Reference((0.0, 0.0, 5.0))
    ctl.update(10.0, _hover(0.3), ref)
    ctl.update(5.0, _hover(0.3), ref)
    ctl.update(5.0, _hover(0.3), ref)
    assert ctl.integrals == (0.0,) * 6


big = st.floats(-1e4, 1e4)
any_angle = st.floats(-1.49, 1.49)
any_yaw = st.floats(-10.0, 10.0)


@settings(max_examples=300, deadline=None)
@given(st.tuples(big, big, big), st.tuples(big, big, big), any_angle, any_angle, any_yaw,
       st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-50, 50)),
       st.tuples(big, big, big), st.tuples(big, big, big), st.tuples(big, big, big),
       st.sampled_from(["paper", "sih_quadx"]))
def test_any_finite_input_gives_a_command_the_rotors_can_produce(p, v, phi, th, psi, rates, rp,
                                                                   rv, ra, name):
    vehicle = load_vehicle(vehicle_path(name))
    gp = gains_path(name)
    ctl = DynamicInversionController(vehicle, load_gains(gp), load_limits(gp))
    s = State(p, v, (phi, th, psi), rates)
    ref = Reference(rp, rv, ra, ra, rv, psi + 3.0, 1.0, -1.0)
    for k in range(3):
        out = ctl.update(0.01 * k, s, ref)
    values = (out.thrust_n, *out.tau_nm, *out.eta_d_rad, out.rotor_speed_sum_rad_s)
    assert all(math.isfinite(x) for x in values)
    a = ctl.allocation
    f = a.rotor_forces(out.thrust_n, *out.tau_nm)
    assert all(a.f_min_n - 1e-6 <= x <= a.f_max_n + 1e-6 for x in f)
    tilt_d = math.degrees(math.acos(math.cos(out.eta_d_rad[0]) * math.cos(out.eta_d_rad[1])))
    assert tilt_d <= ctl.limits.max_tilt_deg + 1e-6


def test_reset_makes_a_run_repeat_exactly():
    ctl = DynamicInversionController(SIH, SIH_GAINS, load_limits(gains_path("sih_quadx")))
    ref = Reference((1.0, -1.0, 3.0), (0.2, 0.0, 0.1))

    def run():
        return [ctl.update(i * 0.004, _hover(0.1 * math.sin(i)), ref) for i in range(200)]

    first = run()
    ctl.reset()
    assert run() == first
