"""The autopilot's rate-loop bandwidth identified in flight (offboard/rate_id.py,
``[offboard] rate_loop_identification``)."""

from __future__ import annotations

import math
import random

import pytest
from offboard_sim import fly_lockstep, mission

from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.rate_id import MIN_SAMPLES, RateLoopIdentifier

DT = 0.004


def _fly_first_order(rid: RateLoopIdentifier, b: tuple[float, float, float], delay: int,
                     n: int, amplitude: float) -> None:
    """A first-order rate loop of bandwidth ``b`` and ``delay`` samples of dead time under
    random-step commands of ``amplitude`` rad/s."""
    rng = random.Random(3)
    w = [0.0, 0.0, 0.0]
    sent: list[tuple[float, float, float]] = []
    c = (0.0, 0.0, 0.0)
    for k in range(n):
        rid.step((w[0], w[1], w[2]), True, c)
        sent.append(c)
        if k % 25 == 0:
            c = tuple(rng.uniform(-amplitude, amplitude) for _ in range(3))  # type: ignore[assignment]
        acting = sent[-1 - delay] if len(sent) > delay else (0.0, 0.0, 0.0)
        for a in range(3):
            w[a] += (1.0 - math.exp(-b[a] * DT)) * (acting[a] - w[a])


def test_a_first_order_loop_is_identified_with_its_dead_time() -> None:
    rid = RateLoopIdentifier((5.0, 5.0, 5.0), DT)
    _fly_first_order(rid, (15.0, 30.0, 3.0), delay=1, n=3000, amplitude=1.0)
    for a, b in enumerate((15.0, 30.0, 3.0)):
        got = rid.axis(a)
        assert got is not None
        assert got[0] == pytest.approx(b, rel=0.02)
        assert got[1] == 1


def test_without_excitation_the_prior_stands() -> None:
    rid = RateLoopIdentifier((9.0, 9.0, 4.0), DT)
    _fly_first_order(rid, (15.0, 15.0, 3.0), delay=0, n=MIN_SAMPLES * 5, amplitude=0.01)
    assert rid.bandwidth() == (9.0, 9.0, 4.0)
    assert rid.axis(0) is None


@pytest.mark.io
@pytest.mark.slow
async def test_a_mapping_told_a_10x_too_fast_rate_loop_flies_the_circle_once_it_identifies_it(
        ) -> None:
    told = OffboardParams(rate_loop_bandwidth_rad_s=100.0)  # the emulator's: about 13 rad/s
    blind = await fly_lockstep("sih_quadx", mission("circle"), params=told)
    learnt = await fly_lockstep("sih_quadx", mission("circle"), params=OffboardParams(
        rate_loop_bandwidth_rad_s=100.0, rate_loop_identification=True))
    # measured (2026-12-18): without identification the tilt failsafe ends the circle; with
    # it, 14.8 mm RMS (1.4 mm with the bandwidth computed from MC_*RATE_*), roll and pitch
    # identified at 12.8 and 12.7 rad/s (PX4_EMULATION.md: the real SITL's loop 13-17 rad/s)
    assert not blind.result.mission_completed and "tilt" in blind.result.failsafe
    r = learnt.result
    assert r.mission_completed and not r.failsafe
    assert math.sqrt(sum(e * e for e in r.rms_pos_err_m)) <= 3 * 14.8e-3
    rid = learnt.flight.seq.rate_id
    assert rid is not None
    for a in (0, 1):
        got = rid.axis(a)
        assert got is not None and 10.0 <= got[0] <= 17.0, got
