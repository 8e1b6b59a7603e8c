"""The simulated plant: unrolled RK4 equals textbook RK4; rotors, drag and lag behave."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadinv_mav.config.spec import ConfigError
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.model.disturbance import disturbance, paper_case3
from quadinv_mav.model.quadrotor import PaperQuadrotor

PAPER = load_vehicle(vehicle_path("paper"))
SIH = load_vehicle(vehicle_path("sih_quadx"))
v = st.floats(-3, 3)


@settings(max_examples=100, deadline=None)
@given(st.tuples(*[v] * 6, st.floats(-1, 1), st.floats(-1, 1), v, v, v, v),
       st.floats(0, 30), st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3),
                                   st.floats(-0.05, 0.05)),
       st.sampled_from([PAPER, SIH]), st.floats(0, 10))
def test_unrolled_rk4_equals_textbook_rk4(s, u, tau, vehicle, t):
    m = PaperQuadrotor(vehicle, paper_case3)
    m.set_command(u, tau)
    a, b = m.rk4_step(t, s, 1e-3), m.rk4_step_reference(t, s, 1e-3)
    assert a == pytest.approx(b, rel=1e-12, abs=1e-12)


def test_hover_command_holds_still_and_free_fall_falls_at_g():
    m = PaperQuadrotor(PAPER)
    s = (0.0, 0.0, 5.0) + (0.0,) * 9
    m.set_command(PAPER.weight_n, (0.0, 0.0, 0.0))
    assert m.rk4_step(0.0, s, 0.01) == pytest.approx(s, abs=1e-12)
    m.set_command(0.0, (0.0, 0.0, 0.0))
    s1 = s
    for i in range(100):
        s1 = m.rk4_step(i * 0.01, s1, 0.01)
    assert s1[2] == pytest.approx(5.0 - 0.5 * 9.81 * 1.0**2, abs=1e-9)


def test_rotors_cannot_pull_or_exceed_their_maximum():
    m = PaperQuadrotor(SIH)
    m.set_command(100.0, (0.0, 0.0, 0.0))
    assert m.rotor_forces_n == (5.0, 5.0, 5.0, 5.0)
    m.set_command(-10.0, (0.0, 0.0, 0.0))
    assert m.rotor_forces_n == (0.0, 0.0, 0.0, 0.0) and m.omega_rad_s == 0.0


def test_rotor_lag_is_first_order_with_the_vehicle_time_constant():
    m = PaperQuadrotor(SIH)  # starts at hover thrust, tau_m = 0.05 s
    f0 = m.rotor_forces_n[0]
    m.set_command(16.0, (0.0, 0.0, 0.0), hold_s=0.05)
    assert m.rotor_forces_n[0] == pytest.approx(4.0 + (f0 - 4.0) * math.exp(-1.0))


def test_linear_drag_decelerates():
    m = PaperQuadrotor(SIH)
    d = m.derivative(0.0, (0.0, 0.0, 0.0, 2.0, 0.0, 0.0) + (0.0,) * 6)
    assert d[3] == pytest.approx(-SIH.linear_drag_n_s_m / SIH.mass_kg * 2.0)


def test_unknown_disturbance_is_a_config_error():
    assert disturbance(None)(1.0) == (0.0, 0.0, 0.0, 0.0)
    assert disturbance("paper_case3")(math.pi / 10) == pytest.approx((1.0, 0.01, 0.01, 0.01))
    with pytest.raises(ConfigError, match="wind"):
        disturbance("wind")
