"""Rotor allocation (paper eq 10 and PX4 quadx), Omega, and the attitude-first projection."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from quadinv_mav.config.mixer import Mixer
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.allocation import Allocation

PAPER = load_vehicle(vehicle_path("paper"))
SIH = load_vehicle(vehicle_path("sih_quadx"))
f_any = st.floats(0.0, 5.0)


def test_plus_layout_is_the_papers_eq10():
    a = Allocation(PAPER)
    l, c = PAPER.arm_length_m, PAPER.yaw_moment_coeff_m
    f = (1.0, 2.0, 3.0, 4.0)
    u, tphi, tth, tpsi = a.wrench(f)
    assert u == 10.0
    assert tphi == pytest.approx(l * (f[2] - f[0]))
    assert tth == pytest.approx(l * (f[1] - f[3]))
    assert tpsi == pytest.approx(c * (f[0] - f[1] + f[2] - f[3]))
    assert a.omega(f) == pytest.approx(sum((v / PAPER.thrust_coeff_n_s2) ** 0.5 * s
                                           for v, s in zip(f, (-1, 1, -1, 1), strict=True)))


@pytest.mark.parametrize("vehicle", [PAPER, SIH], ids=["plus", "x"])
@given(f=st.tuples(f_any, f_any, f_any, f_any))
def test_wrench_agrees_with_the_mixer_in_frd(vehicle, f):
    """paper torques at level = (-tau_x, tau_y, tau_z) in FRD."""
    tx, ty, tz, thrust = Mixer(vehicle).wrench_from_rotor_thrusts(f)
    u, tphi, tth, tpsi = Allocation(vehicle).wrench(f)
    assert (u, tphi, tth, tpsi) == pytest.approx((thrust, -tx, ty, tz), abs=1e-12)


@pytest.mark.parametrize("vehicle", [PAPER, SIH], ids=["plus", "x"])
@given(w=st.tuples(st.floats(0, 40), st.floats(-2, 2), st.floats(-2, 2), st.floats(-0.5, 0.5)))
def test_inverse_round_trips(vehicle, w):
    a = Allocation(vehicle)
    assert a.wrench(a.rotor_forces(*w)) == pytest.approx(w, abs=1e-9)


@given(u=st.floats(0.0, 40.0), tphi=st.floats(-1, 1), tth=st.floats(-1, 1),
       tpsi=st.floats(-0.3, 0.3))
def test_projection_stays_in_bounds_and_keeps_roll_pitch_when_possible(u, tphi, tth, tpsi):
    a = Allocation(SIH, 0.02)
    f, _, torque_changed = a.project(u, tphi, tth, tpsi)
    assert all(a.f_min_n - 1e-9 <= v <= a.f_max_n + 1e-9 for v in f)
    _, p, q, _ = a.wrench(f)
    rp = [r[1] * tphi + r[2] * tth for r in a.inverse]
    if max(rp) - min(rp) <= a.f_max_n - a.f_min_n:
        assert (p, q) == pytest.approx((tphi, tth), abs=1e-9)
    else:
        assert torque_changed


def test_projection_gives_up_collective_not_attitude_at_full_thrust():
    a = Allocation(SIH, 0.02)
    f, thrust_changed, torque_changed = a.project(20.0, 0.3, 0.0, 0.0)
    u, tphi, tth, _ = a.wrench(f)
    assert thrust_changed and not torque_changed
    assert tphi == pytest.approx(0.3) and tth == pytest.approx(0.0, abs=1e-12)
    assert u < 20.0
    clipped = a.wrench(a.clip(a.rotor_forces(20.0, 0.3, 0.0, 0.0)))
    assert clipped[1] <= 0.5 * 0.3 + 1e-9  # a plain per-rotor clip loses half the roll torque
