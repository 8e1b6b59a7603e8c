"""The shared PX4-style mixer (quadinv_mav/config/mixer.py): allocation, desaturation."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from quadinv_mav.config.mixer import Mixer
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path

SIH = load_vehicle(vehicle_path("sih_quadx"))
PAPER = load_vehicle(vehicle_path("paper"))


def test_sih_quadx_normalisation_matches_px4_quadx_geometry() -> None:
    m = Mixer(SIH)
    e = m.effectiveness
    # roll/pitch 1.0 = 2 l T_max, yaw 1.0 = 4 c T_max, thrust 1.0 = 4 T_max
    l = SIH.arm_length_m
    assert e.roll_nm == pytest.approx(2 * l * 5.0)
    assert e.pitch_nm == pytest.approx(2 * l * 5.0)
    assert e.yaw_nm == pytest.approx(4 * 0.02 * 5.0)
    assert e.thrust_n == pytest.approx(20.0)
    # PX4 quadx mix: roll column -0.707, +0.707, +0.707, -0.707; yaw +1 +1 -1 -1
    r, p, y, t = m.mix_matrix
    s = 1 / math.sqrt(2)
    assert r == pytest.approx((-s, s, s, -s))
    assert p == pytest.approx((s, -s, s, -s))
    assert y == pytest.approx((1, 1, -1, -1))
    assert t == pytest.approx((1, 1, 1, 1))


def test_plus_layout_follows_paper_eq10() -> None:
    m = Mixer(PAPER)
    # paper: tau_phi = l (f3 - f1) = -roll_frd, tau_theta = l (f2 - f4), tau_psi = c(f1-f2+f3-f4)
    f = (1.0, 2.0, 4.0, 7.0)
    tx, ty, tz, thr = m.wrench_from_rotor_thrusts(f)
    assert -tx == pytest.approx(1.0 * (4.0 - 1.0))
    assert ty == pytest.approx(1.0 * (2.0 - 7.0))
    assert tz == pytest.approx(0.05 * (1.0 - 2.0 + 4.0 - 7.0))
    assert thr == pytest.approx(14.0)
    assert m.effectiveness.roll_nm == pytest.approx(20.0)
    assert m.effectiveness.thrust_n == pytest.approx(40.0)


def test_positive_roll_lifts_the_left_rotors_on_quadx() -> None:
    u = Mixer(SIH).mix(0.1, 0.0, 0.0, 0.5)
    # 2 rear-left and 3 front-left go up
    assert u[1] > 0.5 and u[2] > 0.5 and u[0] < 0.5 and u[3] < 0.5


@pytest.mark.parametrize("vehicle", [SIH, PAPER], ids=["sih_quadx", "paper"])
@given(roll=st.floats(-0.2, 0.2), pitch=st.floats(-0.2, 0.2), yaw=st.floats(-0.1, 0.1),
       thrust=st.floats(0.45, 0.55))
def test_unsaturated_mix_produces_exactly_the_effectiveness(vehicle, roll, pitch, yaw,
                                                            thrust) -> None:
    m = Mixer(vehicle)
    u = m.mix(roll, pitch, yaw, thrust)
    assert all(0.0 < ui < 1.0 for ui in u)
    wrench = m.wrench_from_rotor_thrusts(tuple(m.rotor_thrust_n(ui) for ui in u))
    want = m.physical_from_normalized(roll, pitch, yaw, thrust)
    assert wrench == pytest.approx(want, abs=1e-9)


@pytest.mark.parametrize("vehicle", [SIH, PAPER], ids=["sih_quadx", "paper"])
@given(tx=st.floats(-5, 5), ty=st.floats(-5, 5), tz=st.floats(-1, 1), thr=st.floats(0, 40))
def test_normalized_from_physical_inverts_the_effectiveness(vehicle, tx, ty, tz, thr) -> None:
    m = Mixer(vehicle)
    n = m.normalized_from_physical((tx, ty, tz), thr)
    assert m.physical_from_normalized(*n) == pytest.approx((tx, ty, tz, thr), abs=1e-9)


@given(roll=st.floats(-1, 1), pitch=st.floats(-1, 1), yaw=st.floats(-1, 1), thrust=st.floats(0, 1))
def test_outputs_always_stay_in_range(roll, pitch, yaw, thrust) -> None:
    for v in (SIH, PAPER):
        u = Mixer(v).mix(roll, pitch, yaw, thrust)
        assert all(0.0 <= ui <= 1.0 for ui in u)


def test_saturation_at_high_thrust_keeps_roll_and_lowers_thrust() -> None:
    m = Mixer(SIH)
    u = m.mix(0.5, 0.0, 0.0, 0.95)
    f = tuple(m.rotor_thrust_n(x) for x in u)
    tx, ty, _, thr = m.wrench_from_rotor_thrusts(f)
    assert tx == pytest.approx(0.5 * m.effectiveness.roll_nm)  # full roll torque kept
    assert ty == pytest.approx(0.0, abs=1e-9)
    assert thr < 0.95 * 20.0  # thrust gave way


def test_yaw_is_reduced_before_roll_and_pitch() -> None:
    m = Mixer(SIH)
    u = m.mix(0.3, 0.0, 1.0, 0.5)
    f = tuple(m.rotor_thrust_n(x) for x in u)
    tx, _, tz, _ = m.wrench_from_rotor_thrusts(f)
    assert tx == pytest.approx(0.3 * m.effectiveness.roll_nm)
    assert 0.0 < tz < 1.0 * m.effectiveness.yaw_nm


def test_low_thrust_never_raises_collective_to_make_room_for_roll() -> None:
    m = Mixer(SIH)
    u = m.mix(0.5, 0.0, 0.0, 0.05)
    f = tuple(m.rotor_thrust_n(x) for x in u)
    _, _, _, thr = m.wrench_from_rotor_thrusts(f)
    assert thr <= 0.05 * 20.0 + 1e-9


def test_nan_controls_mix_to_a_finite_safe_output() -> None:
    u = Mixer(SIH).mix(float("nan"), 0.0, 0.0, 0.5)
    assert u == pytest.approx((0.5, 0.5, 0.5, 0.5))


def test_thrust_model_factor_linearises_the_motor_curve() -> None:
    quad = dataclasses.replace(SIH, thrust_model_factor=0.7)
    m = Mixer(quad)
    u = m.mix(0.0, 0.0, 0.0, 0.3)
    assert u[0] != pytest.approx(0.3)
    assert 4 * m.rotor_thrust_n(u[0]) == pytest.approx(0.3 * 20.0)
