"""The hover thrust learnt in flight (offboard/hover.py, ``[offboard] hover_thrust_estimation``):
a vehicle heavier than its config is mapped through its own hover thrust."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
from offboard_sim import fly_lockstep, mission

from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.estimation.hover_thrust import G
from quadinv_mav.offboard.hover import HoverThrustStage
from quadinv_mav.offboard.params import OffboardParams
from sim_bridge.mismatch import mismatch_params

VEH = load_vehicle(vehicle_path("sih_quadx"))
LEVEL = (1.0, 0.0, 0.0, 0.0)


def _imu(t: float, f_up: float, vz: float = 0.0) -> SimpleNamespace:
    return SimpleNamespace(t_imu_s=t, accel_frd_m_s2=(0.0, 0.0, -f_up),
                           vel_ned_m_s=(0.0, 0.0, vz), q_ned_frd=LEVEL)


def test_a_heavier_vehicle_raises_the_estimate_towards_its_own_hover_thrust() -> None:
    s = HoverThrustStage(0.5)
    for k in range(1, 500):  # 10 s at 50 Hz: thrust 0.5 gives only 0.8 g (hover needs 0.625)
        s.step(_imu(0.02 * k, 0.8 * G), 0.5, airborne=True)
    assert s.hover_norm == pytest.approx(0.625, rel=0.01)
    assert s.fused == 498


def test_nothing_is_fused_on_the_ground_in_fast_climbs_or_twice_per_sample() -> None:
    s = HoverThrustStage(0.5)
    s.step(_imu(0.02, 0.8 * G), 0.5, airborne=False)
    s.step(_imu(0.04, 0.8 * G), 0.5, airborne=False)
    s.step(_imu(0.06, 0.8 * G, vz=-2.5), 0.5, airborne=True)  # HTE_VZ_THR 2 m/s
    s.step(_imu(0.08, 0.8 * G), 0.5, airborne=True)
    s.step(_imu(0.08, 0.8 * G), 0.5, airborne=True)  # the same sample again
    assert s.fused == 1


def test_an_implausible_estimate_falls_back_to_the_prior() -> None:
    s = HoverThrustStage(0.2)
    for k in range(1, 2000):  # a specific force that says the vehicle needs 0.9: > 2x prior
        s.step(_imu(0.02 * k, 0.2 * G / 0.9), 0.2, airborne=True)
    assert s.fallbacks >= 1
    assert 0.1 <= s.hover_norm <= 0.4


async def _hover(mass_factor: float, on: bool):
    extra = mismatch_params({"mass": mass_factor}, VEH, {})
    return await fly_lockstep("sih_quadx", mission("hover"), extra_px4_params=extra,
                              params=OffboardParams(hover_thrust_estimation=on))


@pytest.mark.io
@pytest.mark.slow
async def test_flown_25_percent_heavier_the_estimate_is_the_vehicles_and_hover_is_tighter() -> None:
    on, off = await _hover(1.25, True), await _hover(1.25, False)
    stage = on.flight.seq.hover_thrust
    assert stage is not None and off.flight.seq.hover_thrust is None
    true_hover = 1.25 * VEH.hover_thrust_norm
    # measured (2026-12-18): 0.6139 against 0.6131 (0.13 %), std 0.0024, 958 samples fused
    assert stage.hover_norm == pytest.approx(true_hover, rel=0.01)
    assert stage.fallbacks == 0
    z_on, z_off = on.result.rms_pos_err_m[2], off.result.rms_pos_err_m[2]
    # measured: 7.3 mm with the estimate, 11.4 mm with the config's hover thrust
    assert z_on < 0.8 * z_off, (z_on, z_off)
    assert on.result.mission_completed and on.result.disarmed


@pytest.mark.io
@pytest.mark.slow
async def test_with_the_right_mass_the_estimate_stays_at_the_prior() -> None:
    f = await _hover(1.0, True)
    stage = f.flight.seq.hover_thrust
    assert stage is not None
    # measured: 0.4903 against 0.4905 (the drag along body z is taken out of the measurement;
    # without that, 0.4963 on the 3 m/s circle)
    assert stage.hover_norm == pytest.approx(VEH.hover_thrust_norm, rel=0.005)
    assert math.sqrt(sum(e * e for e in f.result.rms_pos_err_m)) <= 3 * 0.8e-3
