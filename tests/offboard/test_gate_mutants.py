"""The telemetry gate's rules at their boundaries (quadinv_mav/offboard/gate.py): the exact
reasons and counts, the limits themselves (a sample at a limit passes), the measured rates on
each axis and each end of a jump, the mean velocity of a position jump and the re-anchoring at
its sample count. Each test kills mutants `tools/mutation gate` left (docs/TESTING.md)."""

from __future__ import annotations

import math

import pytest

from quadinv_mav.offboard.gate import GateLimits, TelemetryGate

NAN = math.nan
LEVEL = (1.0, 0.0, 0.0, 0.0)
STILL = (0.0, 0.0, 0.0)


def _about(axis: int, angle_rad: float) -> tuple[float, float, float, float]:
    """The quaternion of a rotation by ``angle_rad`` about body axis ``axis`` (0, 1, 2)."""
    v = [0.0, 0.0, 0.0]
    v[axis] = math.sin(0.5 * angle_rad)
    return (math.cos(0.5 * angle_rad), v[0], v[1], v[2])


@pytest.mark.parametrize(("call", "reason"), [
    (lambda g: g.position(0.0, (NAN, 0.0, 0.0), STILL), "position not finite"),
    (lambda g: g.position(0.0, (0.0, 0.0, 0.0), (61.0, 0.0, 0.0)), "speed beyond the vehicle's"),
    (lambda g: g.attitude(0.0, (NAN, 0.0, 0.0, 0.0), STILL), "attitude not finite"),
    (lambda g: g.attitude(0.0, (0.9, 0.3, 0.2, 0.1), STILL), "not a unit quaternion"),
    (lambda g: g.attitude(0.0, LEVEL, (0.0, 36.0, 0.0)), "body rate beyond the vehicle's"),
    (lambda g: g.rates((NAN, 0.0, 0.0)), "body rate not finite"),
    (lambda g: g.rates((0.0, 0.0, -36.0)), "body rate beyond the vehicle's"),
])
def test_each_rejection_returns_and_counts_its_exact_reason(call, reason: str) -> None:
    g = TelemetryGate()
    assert call(g) == reason
    assert call(g) == reason
    assert g.rejected == {reason: 2}


def test_jump_reasons_are_exact_and_counted_apart() -> None:
    g = TelemetryGate()
    assert g.position(0.0, (0.0, 0.0, -2.0), STILL) is None
    assert g.position(0.004, (0.0, 0.0, -2.0), (3.0, 0.0, 0.0)) == "velocity jump"
    assert g.position(0.004, (5.0, 0.0, -2.0), STILL) == "position jump"
    assert g.attitude(0.0, LEVEL, STILL) is None
    assert g.attitude(0.004, _about(0, 0.5), STILL) == "attitude jump"
    assert g.rejected == {"velocity jump": 1, "position jump": 1, "attitude jump": 1}


def test_a_sample_exactly_at_the_speed_and_rate_limits_is_taken() -> None:
    g = TelemetryGate()  # 60 m/s, 35 rad/s
    assert g.position(0.0, (0.0, 0.0, -2.0), (60.0, 0.0, 0.0)) is None
    assert g.attitude(0.0, LEVEL, (0.0, 0.0, 35.0)) is None
    assert g.rates((35.0, -35.0, 35.0)) is None
    assert g.rejected_total == 0


def test_an_exact_unit_quaternion_passes_a_zero_norm_tolerance() -> None:
    g = TelemetryGate(GateLimits(quat_norm_tolerance=0.0))
    assert g.attitude(0.0, LEVEL, STILL) is None


def test_a_velocity_or_position_step_of_exactly_the_slack_is_taken() -> None:
    # at the same instant (no time to accelerate) the slacks alone: 1.0 m/s, 0.5 m
    g = TelemetryGate()
    assert g.position(1.0, (0.0, 0.0, -2.0), STILL) is None
    assert g.position(1.0, (0.0, 0.0, -2.0), (1.0, 0.0, 0.0)) is None
    g = TelemetryGate()
    assert g.position(1.0, (0.0, 0.0, -2.0), STILL) is None
    assert g.position(1.0, (0.5, 0.0, -2.0), STILL) is None
    assert g.rejected_total == 0


@pytest.mark.parametrize(("offset_m", "taken"), [(0.55, True), (0.6, False)])
def test_the_position_tolerance_grows_with_half_a_t_squared(offset_m: float, taken: bool
                                                            ) -> None:
    # 50 ms apart: 0.5 x 60 m/s^2 x 0.05^2 + 0.5 m = 0.575 m
    g = TelemetryGate()
    assert g.position(0.0, (0.0, 0.0, -2.0), STILL) is None
    r = g.position(0.05, (offset_m, 0.0, -2.0), STILL)
    assert (r is None) is taken, r


def test_a_position_moves_with_the_mean_of_both_velocities() -> None:
    # 20 m/s for 50 ms is 1.0 m: predicted exactly from the mean velocity (0.575 m allowed)
    g = TelemetryGate()
    assert g.position(0.0, (0.0, 0.0, -2.0), (20.0, 0.0, 0.0)) is None
    assert g.position(0.05, (1.0, 0.0, -2.0), (20.0, 0.0, 0.0)) is None
    # accelerating from 20 to 22 m/s: the mean 21 m/s predicts 1.05 m
    assert g.position(0.10, (2.05, 0.0, -2.0), (22.0, 0.0, 0.0)) is None
    assert g.rejected_total == 0
    # standing still instead of moving on 1.1 m is a jump
    assert g.position(0.15, (2.05, 0.0, -2.0), (22.0, 0.0, 0.0)) == "position jump"


def test_the_attitude_tolerance_is_the_time_since_the_last_sample_not_the_clock() -> None:
    # 0.1 rad in 4 ms with no measured rate: (200 x 0.004) x 0.004 + 0.05 = 0.0532 rad allowed,
    # late in a flight (t = 10 s) as at its start
    g = TelemetryGate()
    assert g.attitude(10.0, LEVEL, STILL) is None
    assert g.attitude(10.004, _about(0, 0.1), STILL) == "attitude jump"


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("end", ["first", "second"])
def test_the_attitude_tolerance_follows_the_rate_measured_at_either_end(axis: int, end: str
                                                                         ) -> None:
    # 0.3 rad in 20 ms: (10 + 200 x 0.02) x 0.02 + 0.05 = 0.33 rad allowed at 10 rad/s,
    # 0.13 rad without the measured rate
    w = [0.0, 0.0, 0.0]
    w[axis] = 10.0
    w1, w2 = (tuple(w), STILL) if end == "first" else (STILL, tuple(w))
    g = TelemetryGate()
    assert g.attitude(0.0, LEVEL, w1) is None
    assert g.attitude(0.02, _about(axis, 0.3), w2) is None
    g = TelemetryGate()
    assert g.attitude(0.0, LEVEL, STILL) is None
    assert g.attitude(0.02, _about(axis, 0.3), STILL) == "attitude jump"


def test_a_repeated_sample_is_taken_with_no_slack_at_all() -> None:
    g = TelemetryGate(GateLimits(attitude_slack_rad=0.0))
    assert g.attitude(0.0, LEVEL, STILL) is None
    assert g.attitude(0.0, LEVEL, STILL) is None


def test_the_same_attitude_twice_is_no_jump_when_its_dot_product_rounds_above_one() -> None:
    q = (-0.572, -0.664, 0.473, -0.095)  # normalised, q.q = 1.0000000000000002 in floats
    g = TelemetryGate()
    assert g.attitude(0.0, q, STILL) is None
    assert g.attitude(0.004, q, STILL) is None


def test_a_sample_slightly_off_unit_norm_is_kept_normalised() -> None:
    # norm 1.01 (inside the 0.02 tolerance): kept as q / 1.01, so 0.1 rad from it in 4 ms is
    # still a jump (kept as q x 1.01, the dot product would round to 1 and pass anything close)
    g = TelemetryGate()
    assert g.attitude(0.0, (1.01, 0.0, 0.0, 0.0), STILL) is None
    assert g.attitude(0.004, _about(1, 0.1), STILL) == "attitude jump"


def test_attitude_time_going_back_is_rejected() -> None:
    g = TelemetryGate()
    assert g.attitude(0.0, LEVEL, STILL, boot_ms=1000) is None
    assert g.attitude(0.004, LEVEL, STILL, boot_ms=999) == "time went back"
    assert g.attitude(0.008, LEVEL, STILL, boot_ms=1008) is None


def test_a_consistent_run_is_taken_at_its_fifth_sample_and_each_reanchor_counts() -> None:
    # 5 samples 5 m away, 125 ms apart: the fifth lasts the 0.5 s and is taken
    g = TelemetryGate()
    assert g.position(0.0, (0.0, 0.0, -2.0), STILL) is None
    for k in range(4):
        assert g.position(0.125 * (k + 1), (5.0, 0.0, -2.0), STILL) == "position jump"
    assert g.position(0.625, (5.0, 0.0, -2.0), STILL) is None
    assert g.reanchored == 1
    for k in range(4):
        assert g.position(1.0 + 0.125 * k, (10.0, 0.0, -2.0), STILL) == "position jump"
    assert g.position(1.5, (10.0, 0.0, -2.0), STILL) is None
    assert g.reanchored == 2
