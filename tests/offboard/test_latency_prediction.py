"""Latency compensation (offboard/predict.py): the state predicted over the telemetry's age.

The paper's vehicle has gains that leave no phase margin for a delay: with 20 ms of telemetry
latency it diverged, with 50 ms it climbed to the 120 m altitude limit (issue "Fly the vehicle
you have"). Predicted over the age the autopilot's timestamps give, it flies Case 1 as it does
without latency.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from offboard_sim import fly_lockstep, mission

from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.offboard.estimate import StateEstimate, state_from_ned
from quadinv_mav.offboard.output import Setpoint, ThrustModel
from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.predict import CommandHistory, model_for, predict
from quadinv_mav.offboard.record import COLUMNS

VEH = load_vehicle(vehicle_path("sih_quadx"))
THRUST = ThrustModel(VEH)
MODEL = model_for(VEH, THRUST, 0.25)
LEVEL = (1.0, 0.0, 0.0, 0.0)
B = (20.0, 20.0, 10.0)


def _estimate(pos: tuple[float, float, float], vel: tuple[float, float, float],
              omega: tuple[float, float, float] = (0.0, 0.0, 0.0), t: float = 1.0
              ) -> StateEstimate:
    return StateEstimate(t, 0.0, pos, omega, 0.0, state_from_ned(pos, vel, LEVEL, omega))


def _history(t0: float, n: int, thrust_n: float, omega_cmd=(0.0, 0.0, 0.0)) -> CommandHistory:
    h = CommandHistory()
    sp = Setpoint(thrust_n, THRUST.normalized(thrust_n), (0.0, 0.0, 0.0), omega_cmd,
                  (0.0, 0.0, 0.0, THRUST.normalized(thrust_n)))
    for k in range(n):
        h.add(t0 + 0.004 * k, sp)
    return h


def test_a_hover_command_predicts_no_motion() -> None:
    est = _estimate((1.0, 2.0, -5.0), (0.0, 0.0, 0.0))
    out = predict(est, (0.0, 0.0, 0.0), LEVEL, 0.95, 0.05, _history(0.95, 13, VEH.weight_n),
                  MODEL, B)
    assert out.horizon_s == pytest.approx(0.05)
    assert out.pos_ned_m == pytest.approx((1.0, 2.0, -5.0), abs=1e-3 * 0.05**2)
    assert out.omega_frd_rad_s == (0.0, 0.0, 0.0)


def test_a_thrust_above_weight_accelerates_up_by_the_excess_less_drag() -> None:
    est = _estimate((0.0, 0.0, -5.0), (0.0, 0.0, 0.0))
    out = predict(est, (0.0, 0.0, 0.0), LEVEL, 0.95, 0.05,
                  _history(0.95, 13, 1.2 * VEH.weight_n), MODEL, B)
    a = 0.2 * VEH.gravity_m_s2  # up (NED -z), against the linear drag k (SIH_KDV):
    k = VEH.linear_drag_n_s_m / VEH.mass_kg  # v(t) = a / k (1 - exp(-k t))
    assert out.state is not None
    assert out.state.vel_nwu_m_s[2] == pytest.approx(a / k * (1 - math.exp(-k * 0.05)),
                                                     rel=0.005)
    assert out.pos_ned_m is not None
    assert -5.0 - out.pos_ned_m[2] == pytest.approx(0.5 * a * 0.05**2, rel=0.1)


def test_body_rates_follow_their_command_at_the_rate_loop_bandwidth() -> None:
    est = _estimate((0.0, 0.0, -5.0), (0.0, 0.0, 0.0))
    out = predict(est, (0.0, 0.0, 0.0), LEVEL, 0.95, 0.05,
                  _history(0.95, 13, VEH.weight_n, (1.0, 0.0, 0.0)), MODEL, B)
    # omega' = b (omega_cmd - omega), exact per step: 1 - exp(-b t) after t = 50 ms
    assert out.omega_frd_rad_s[0] == pytest.approx(1.0 - math.exp(-20.0 * 0.05), rel=1e-9)
    assert out.tilt_rad > 0.0


def test_on_the_ground_below_weight_the_prediction_does_not_sink() -> None:
    est = _estimate((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    idle = _history(0.95, 13, 0.3 * VEH.weight_n)
    free = predict(est, (0.0, 0.0, 0.0), LEVEL, 0.95, 0.05, idle, MODEL, B)
    held = predict(est, (0.0, 0.0, 0.0), LEVEL, 0.95, 0.05, idle, MODEL, B, ground_z_ned_m=0.0)
    assert free.pos_ned_m is not None and free.pos_ned_m[2] > 0.008  # falls: 0.7 g over 50 ms
    assert held.pos_ned_m == (0.0, 0.0, 0.0)
    assert held.omega_frd_rad_s == (0.0, 0.0, 0.0)


def test_a_zero_age_leaves_the_estimate_as_it_is() -> None:
    est = _estimate((0.0, 0.0, -5.0), (1.0, 0.0, 0.0))
    assert predict(est, (1.0, 0.0, 0.0), LEVEL, 1.0, 0.0, _history(0.9, 20, 30.0), MODEL, B) \
        is est




def _true_rms_m(flown) -> float:
    """3-D RMS of reference - true position over the mission samples (the emulator's truth
    at each tick, not the predicted state the controller used)."""
    truth = flown.truth
    rec = flown.flight.record.array()
    t0 = flown.flight._t_start
    m = rec[rec[:, COLUMNS.index("in_mission")] > 0.5]
    errs = []
    for row in m:
        p = truth[round((row[0] + t0) * 1000)]
        errs.append([row[2] - p[0], row[3] - p[1], row[4] - p[2]])
    e = np.asarray(errs)
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


async def _fly_case1(latency_ms: float, horizon_s: float | None = None):
    truth: dict[int, tuple[float, float, float]] = {}

    def during(flight: object, sim: Any) -> None:
        b = sim.autopilot.body
        truth[sim.autopilot.time_us // 1000] = (b.px, b.py, b.pz)

    params = None if horizon_s is None else OffboardParams(predict_max_horizon_s=horizon_s)
    f = await fly_lockstep("paper", mission("paper_case1"), params=params, during=during,
                           extra_px4_params=(("SIM_FI_LAT_MS", latency_ms),))
    f.truth = truth  # type: ignore[attr-defined]
    return f


@pytest.mark.io
@pytest.mark.slow
async def test_the_paper_vehicle_flies_case1_with_50_ms_of_latency_within_5_cm() -> None:
    f = await _fly_case1(50.0)
    assert f.result.mission_completed and not f.result.failsafe
    rec = f.flight.record.array()
    flying = rec[rec[:, COLUMNS.index("horizon_s")] > 0]
    # the age measured from the autopilot's timestamps: 50 ms of link + the 4 ms quantum
    assert np.median(flying[:, COLUMNS.index("sample_age_s")]) == pytest.approx(0.052, abs=0.003)
    # measured (2026-12-18): 0.041 mm true RMS (0.057 mm without latency, 0.051 mm at 20 ms,
    # 0.029 mm at 100 ms; without the prediction 20 ms already diverged); the issue: 5 cm
    assert _true_rms_m(f) <= 0.05


@pytest.mark.io
@pytest.mark.slow
async def test_without_the_prediction_50_ms_of_latency_is_a_flyaway_the_supervisor_stops() -> None:
    f = await _fly_case1(50.0, horizon_s=0.0)
    assert not f.result.mission_completed
    assert f.result.failsafe  # altitude limit or tilt: what the prediction prevents


@pytest.mark.io
@pytest.mark.slow
async def test_without_latency_the_prediction_changes_nothing_bit_for_bit() -> None:
    on = await fly_lockstep("sih_quadx", mission("hover"))
    off = await fly_lockstep("sih_quadx", mission("hover"),
                             params=OffboardParams(predict_max_horizon_s=0.0))
    a, b = on.flight.record.array(), off.flight.record.array()
    assert a.shape == b.shape
    cols = [i for i, c in enumerate(COLUMNS) if c not in ("t_s", "sample_age_s")]
    assert np.array_equal(a[:, cols], b[:, cols])
    assert np.all(a[:, COLUMNS.index("horizon_s")] == 0.0)
