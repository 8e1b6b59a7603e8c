"""Corrupt telemetry in flight (the emulator's SIM_FI_BAD_N): the gate rejects every bad
sample; a few never end the mission, a long run holds and lands the vehicle, never a flyaway."""

from __future__ import annotations

import math
from typing import Any

import pytest
from offboard_sim import fly_lockstep, mission

pytestmark = [pytest.mark.io, pytest.mark.slow]


def _corrupt_at(mission_s: float, n: int, kind: int) -> tuple[Any, list[float]]:
    """Corrupt ``n`` samples from ``mission_s`` into the mission (whole ms since its first
    tick: the emulator's own time also counts its wall-paced idling before the flight)."""
    tilt = [0.0]
    done = [False]
    at_ms = round(mission_s * 1e3)

    def during(flight: Any, sim: Any) -> None:
        tilt[0] = max(tilt[0], sim.autopilot.tilt())
        run = flight.seq.run
        if not done[0] and run is not None \
                and round((flight.clock.now() - run.t0_s) * 1e3) >= at_ms:
            done[0] = True
            sim.params.set("SIM_FI_BAD_KIND", kind)
            sim.params.set("SIM_FI_BAD_N", n)
    return during, tilt


@pytest.mark.parametrize("kind", [0, 1], ids=["nan", "wild"])
@pytest.mark.parametrize("n", [1, 10])
async def test_a_few_bad_samples_are_rejected_and_the_mission_completes(n: int, kind: int
                                                                        ) -> None:
    during, tilt = _corrupt_at(7.0, n, kind)  # mid-hover (5 s up, 10 s of hover)
    f = await fly_lockstep("sih_quadx", mission("hover"), during=during)
    r = f.result
    assert r.mission_completed and r.landed and r.disarmed and not r.failsafe
    # every corrupted sample the tracker used was rejected (a corrupted ODOMETRY is not used
    # while the primary streams are fresh)
    assert 1 <= f.flight.tracker.gate.rejected_total <= n
    # the same tracking as a clean flight (measured 2026-12-18: 0.7 mm 3D RMS clean)
    assert math.sqrt(sum(v * v for v in r.rms_pos_err_m)) < 0.005
    assert math.degrees(tilt[0]) < 15.0


@pytest.mark.parametrize("kind", [0, 1], ids=["nan", "wild"])
async def test_a_long_run_of_bad_samples_holds_and_lands_the_vehicle(kind: int) -> None:
    during, tilt = _corrupt_at(7.0, 3000, kind)  # about 5 s of every position/attitude stream
    f = await fly_lockstep("sih_quadx", mission("hover"), during=during)
    r = f.result
    assert r.landed and r.disarmed
    # no good sample for telemetry_timeout_s: hold, then land after stale_land_after_s
    assert "stale" in r.failsafe, r.failsafe
    assert f.flight.tracker.gate.rejected_total >= 1000
    assert math.degrees(tilt[0]) < 30.0  # held level, landed: no flyaway
