"""The touchdown detector alone (offboard/ground.py): PX4's land-detector rules on ticks of
whole milliseconds, no flight, no emulator."""

from __future__ import annotations

import math

import pytest

from quadinv_mav.offboard.ground import (
    CONTACT_HOLD_MS,
    LAND_VZ_MAX_M_S,
    PX4_LANDED_GRACE_MS,
    STOP_VZ_M_S,
    TOUCHDOWN_HOLD_MS,
    TouchdownDetector,
    Verdict,
)

WEIGHT_N = 9.81
TICK_MS = 4  # 250 Hz


def run(det: TouchdownDetector, t0_ms: int, t1_ms: int, **kw: object) -> list[tuple[int, Verdict]]:
    """Ticks from t0 to t1 (exclusive) with the same inputs: the verdicts that were not NONE."""
    args = {"descending": True, "vz_m_s": 0.0, "thrust_n": 1.0, "px4_landed": False} | kw
    out = []
    for t in range(t0_ms, t1_ms, TICK_MS):
        v = det.update(t, **args)  # type: ignore[arg-type]
        if v is not Verdict.NONE:
            out.append((t, v))
    return out


def descending(t1_ms: int = 1000) -> TouchdownDetector:
    """A detector that saw the vehicle descend at 0.5 m/s until ``t1_ms``."""
    det = TouchdownDetector(WEIGHT_N)
    assert run(det, 0, t1_ms, vz_m_s=-0.5, thrust_n=0.9 * WEIGHT_N) == []
    return det


def test_no_vertical_motion_at_low_thrust_is_contact_then_landed_after_the_holds() -> None:
    det = descending()
    assert run(det, 1000, 3000) == [(1000 + CONTACT_HOLD_MS, Verdict.CONTACT),
                                     (1000 + CONTACT_HOLD_MS + TOUCHDOWN_HOLD_MS, Verdict.LANDED)]
    assert det.landed and "no vertical motion" in det.reason
    assert run(det, 3000, 4000) == []  # landed once


@pytest.mark.parametrize("kw", [
    {"vz_m_s": 0.5},  # descending at the land speed: flying
    {"vz_m_s": -0.3},  # either sign
    {"vz_m_s": math.nan},  # unknown is motion
    {"vz_m_s": -0.2, "thrust_n": 0.8 * WEIGHT_N},  # slow, behind its reference, in the air
    {"descending": False},  # no descent commanded (a hover, a move)
])
def test_what_is_not_ground_contact(kw: dict[str, object]) -> None:
    assert run(descending(), 1000, 5000, **kw) == []


def test_a_vehicle_that_never_descended_at_speed_is_catching_up_not_on_the_ground() -> None:
    # at the start of the cruise a vehicle may lag its reference, slow, braking for a turn
    # (measured in the emulator with the px4 estimate: 0.15 m behind at 0.22 m/s)
    det = TouchdownDetector(WEIGHT_N)
    assert run(det, 0, 2000, vz_m_s=-0.1, thrust_n=1.4 * WEIGHT_N) == []
    assert run(det, 2000, 2100, vz_m_s=-0.3) == []  # now it descends at speed
    assert run(det, 2100, 2200, vz_m_s=-0.1) == [(2100 + CONTACT_HOLD_MS, Verdict.CONTACT)]


def test_the_end_of_the_descent_forgets_that_the_vehicle_was_moving_down() -> None:
    det = descending()
    assert run(det, 1000, 1100, descending=False) == []
    assert run(det, 1100, 2000) == []


def test_a_full_stop_is_contact_even_at_hover_thrust() -> None:
    # our allocation keeps the collective near hover while the attitude loop asks for torque
    det = descending()
    got = run(det, 1000, 1200, vz_m_s=0.9 * STOP_VZ_M_S, thrust_n=1.04 * WEIGHT_N)
    assert got == [(1000 + CONTACT_HOLD_MS, Verdict.CONTACT)]
    # at PX4's threshold, not below ours, hover thrust is not enough: a slow descent
    assert run(descending(), 1000, 1500, vz_m_s=0.5 * (STOP_VZ_M_S + LAND_VZ_MAX_M_S),
               thrust_n=1.04 * WEIGHT_N) == []
    # and at low thrust it is
    got = run(descending(), 1000, 1200, vz_m_s=0.5 * (STOP_VZ_M_S + LAND_VZ_MAX_M_S),
              thrust_n=0.4 * WEIGHT_N)
    assert got == [(1000 + CONTACT_HOLD_MS, Verdict.CONTACT)]


def test_the_evidence_must_hold_without_a_break() -> None:
    det = descending()
    t = 1000
    assert run(det, t, t + CONTACT_HOLD_MS) == []
    t += CONTACT_HOLD_MS
    assert run(det, t, t + 4, vz_m_s=0.4) == []  # a break
    t += 4
    assert run(det, t, t + CONTACT_HOLD_MS + 4) == [(t + CONTACT_HOLD_MS, Verdict.CONTACT)]


def test_vertical_motion_ends_the_contact_with_the_threshold_widened() -> None:
    det = descending()
    assert run(det, 1000, 1000 + CONTACT_HOLD_MS + 4) == [(1000 + CONTACT_HOLD_MS,
                                                            Verdict.CONTACT)]
    t = 1000 + CONTACT_HOLD_MS + 4
    # in contact the threshold is 2.5x wider (the estimate's v_z is noisy on the ground)
    assert run(det, t, t + 40, vz_m_s=2.0 * LAND_VZ_MAX_M_S) == []
    assert run(det, t + 40, t + 44, vz_m_s=3.0 * LAND_VZ_MAX_M_S) == [
        (t + 40, Verdict.CONTACT_LOST)]
    assert not det.in_contact and not det.landed


def test_px4_s_landed_state_counts_after_its_grace_and_only_after_it_was_seen_in_the_air() -> None:
    # on the ground from the start (never seen in the air): PX4's state is stale evidence
    det = TouchdownDetector(WEIGHT_N)
    assert run(det, 0, 2000, vz_m_s=0.5, px4_landed=True) == []
    det = TouchdownDetector(WEIGHT_N)
    assert run(det, 0, 100, vz_m_s=0.5) == []  # in the air
    got = run(det, 100, 2000, vz_m_s=0.5, px4_landed=True)
    assert got == [(100 + PX4_LANDED_GRACE_MS, Verdict.LANDED)]
    assert det.reason == f"PX4's landed state for {PX4_LANDED_GRACE_MS} ms"


def test_our_own_evidence_comes_before_px4_s_landed_state_when_both_hold() -> None:
    det = descending()
    got = run(det, 1000, 3000, px4_landed=True)
    assert got == [(1000 + CONTACT_HOLD_MS, Verdict.CONTACT),
                   (1000 + CONTACT_HOLD_MS + TOUCHDOWN_HOLD_MS, Verdict.LANDED)]
    assert "no vertical motion" in det.reason


def test_a_weight_that_is_not_positive_is_refused() -> None:
    with pytest.raises(ValueError, match="weight_n"):
        TouchdownDetector(0.0)
