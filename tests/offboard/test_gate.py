"""The telemetry gate on sample sequences (no link): what it rejects, what it lets through."""

from __future__ import annotations

import math

import pytest

from quadinv_mav.offboard.gate import TelemetryGate

DT = 0.004
NAN = math.nan


def _hover(g: TelemetryGate, n: int, t0: float = 0.0) -> float:
    t = t0
    for _ in range(n):
        assert g.position(t, (0.0, 0.0, -2.0), (0.0, 0.0, 0.0)) is None
        assert g.attitude(t, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) is None
        t += DT
    return t


@pytest.mark.parametrize(("pos", "vel", "why"), [
    ((NAN, 0.0, -2.0), (0.0, 0.0, 0.0), "position not finite"),
    ((0.0, 0.0, -2.0), (0.0, math.inf, 0.0), "position not finite"),
    ((0.0, 0.0, -2.0), (70.0, 0.0, 0.0), "speed beyond"),
    ((5.0, 0.0, -2.0), (0.0, 0.0, 0.0), "position jump"),
    ((0.0, 0.0, -2.0), (3.0, 0.0, 0.0), "velocity jump"),
])
def test_a_wild_position_sample_is_rejected_with_its_reason(pos: tuple, vel: tuple, why: str
                                                            ) -> None:
    g = TelemetryGate()
    t = _hover(g, 10)
    assert why in (g.position(t, pos, vel) or "")
    assert g.rejected_total == 1


@pytest.mark.parametrize(("q", "w", "why"), [
    ((NAN, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "attitude not finite"),
    ((0.9, 0.3, 0.2, 0.1), (0.0, 0.0, 0.0), "not a unit quaternion"),
    ((math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0), (0.0, 0.0, 0.0),
     "attitude jump"),  # 90 deg of roll in 4 ms
    ((1.0, 0.0, 0.0, 0.0), (0.0, 50.0, 0.0), "body rate beyond"),
    ((1.0, 0.0, 0.0, 0.0), (NAN, 0.0, 0.0), "attitude not finite"),
])
def test_a_wild_attitude_sample_is_rejected_with_its_reason(q: tuple, w: tuple, why: str
                                                            ) -> None:
    g = TelemetryGate()
    t = _hover(g, 10)
    assert why in (g.attitude(t, q, w) or "")


def test_real_motion_passes_the_gate() -> None:
    g = TelemetryGate()
    t, x, v = 0.0, 0.0, 0.0
    for _ in range(2500):  # 10 s accelerating at 5 m/s^2 then braking
        a = 5.0 if t < 5.0 else -5.0
        v += a * DT
        x += v * DT
        t += DT
        assert g.position(t, (x, 0.0, -2.0), (v, 0.0, 0.0)) is None
    roll = 0.0
    for _ in range(250):  # a 1 s roll at 6 rad/s
        roll += 6.0 * DT
        t += DT
        q = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
        assert g.attitude(t, q, (6.0, 0.0, 0.0)) is None
    assert g.rejected_total == 0


def test_a_consistent_jump_is_taken_after_a_few_samples_an_inconsistent_burst_never() -> None:
    g = TelemetryGate()
    t = _hover(g, 10)
    # an estimator reset: the position jumps 3 m and stays; taken once it lasted reanchor_s
    # (the tolerance grows with the gap only up to max_gap_s, so it is not taken before)
    n = int(g.lim.reanchor_s / DT) + 1
    for k in range(n):
        r = g.position(t + k * DT, (3.0, 0.0, -2.0), (0.0, 0.0, 0.0))
        assert (r is None) == (k == n - 1), k
    assert g.reanchored == 1
    # random corruption: 100 wild samples that do not agree with each other (a long gap would
    # make any jump possible: the bound grows with the time since the last good sample)
    t += n * DT
    for k in range(100):
        assert g.position(t + k * DT, (3.0 + 10.0 * (-1) ** k, 0.0, -2.0), (0.0, 0.0, 0.0))
    assert g.reanchored == 1


def test_a_short_consistent_burst_is_not_followed() -> None:
    g = TelemetryGate()
    t = _hover(g, 10)
    for k in range(20):  # 80 ms of a forged, self-consistent 50 m offset
        assert g.position(t + k * DT, (50.0, 0.0, -2.0), (0.0, 0.0, 0.0)) == "position jump"
    assert g.reanchored == 0
    assert g.position(t + 20 * DT, (0.0, 0.0, -2.0), (0.0, 0.0, 0.0)) is None


def test_time_going_back_is_rejected() -> None:
    g = TelemetryGate()
    assert g.position(0.0, (0.0, 0.0, -2.0), (0.0, 0.0, 0.0), boot_ms=1000) is None
    assert g.position(DT, (0.0, 0.0, -2.0), (0.0, 0.0, 0.0), boot_ms=900) == "time went back"


def test_the_output_mappings_never_pass_a_nan_to_the_autopilot() -> None:
    from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
    from quadinv_mav.control.types import ControlOutput
    from quadinv_mav.offboard.output import ActuatorsMapper, RatesMapper
    from quadinv_mav.offboard.params import OffboardParams

    veh = load_vehicle(vehicle_path("sih_quadx"))
    z3 = (0.0, 0.0, 0.0)
    out = ControlOutput(thrust_n=NAN, tau_nm=(NAN, 0.0, 0.0), eta_d_rad=z3, eta_d_dot_rad_s=z3,
                        eta_d_ddot_rad_s2=z3, eta_ddot_cmd_rad_s2=z3, r1=(0.0,) * 4,
                        r2=(0.0, 0.0), v_r=(0.0, 0.0), rotor_speed_sum_rad_s=0.0)
    for mapper in (RatesMapper(veh, OffboardParams()), ActuatorsMapper(veh, OffboardParams())):
        sp = mapper.map(out, z3, (NAN, 0.0, 0.0))
        sent = (*sp.omega_cmd_frd_rad_s, *sp.controls, sp.thrust_norm)
        assert all(math.isfinite(v) for v in sent), (mapper.mode, sent)
        assert sp.thrust_norm == pytest.approx(veh.hover_thrust_norm, rel=1e-6)
        assert sp.saturated
