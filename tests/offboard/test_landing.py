"""Landing on a ground the estimate has wrong, in lockstep against the emulator.

On a real PX4 SITL 2 of 4 `hover` flights tipped over on the ground (tilt failsafe at 70 deg):
PX4's altitude estimate had drifted 0.5 m, the land segment went on descending to z = 0 of the
estimate while the vehicle stood on the ground, the integrators wound up and the rate commands
hit their clamp (issue "Fly the vehicle you have", step 0). Here the emulator's estimate puts
the ground 0.5 m off (SIM_EST_Z_OFF, sim_bridge/estimator.py: the estimate's z = true z +
offset + drift x time since arming, NED), with the px4 realism preset (delay, wander, noise)
and without it (the offset alone). Every flight must touch down, idle the thrust within 1 s of
touchdown, never clamp a rate command on the ground, keep the tilt under 10 deg there, and
disarm.

The truth comes from the emulator at every message the flight receives (``during``): the
vehicle is on the ground when its true z is 0 (the emulator's ground plane); the controller's
setpoints on the ground are the flight record's rows added after the first such message. The
emulator rests a vehicle level while its thrust is below its weight, so the tilt bound catches
only a vehicle lifted off its rest and pushed around at hover thrust on the ground; the
rate-command and idle bounds are the ones the old landing (a descent to z = 0 of the estimate)
fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from offboard_sim import Flown, fly_lockstep, mission

from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.record import COLUMNS

pytestmark = [pytest.mark.io, pytest.mark.slow]

PX4_ESTIMATE = (("SIM_EST_MODE", 1.0),)
OFFSET_ONLY = (("SIM_EST_MODE", 1.0), ("SIM_EST_DELAY_MS", 0.0), ("SIM_EST_VH_STD", 0.0),
               ("SIM_EST_VV_STD", 0.0), ("SIM_EST_P_NOISE", 0.0), ("SIM_EST_V_NOISE", 0.0))
"""The estimate model with everything off but the altitude offset and drift."""
RATE_CLAMP_RAD_S = 6.0  # OffboardParams.max_roll_pitch_rate_rad_s
IDLE_NORM = 0.05
"""The autopilot's thrust setpoint counts as idle at or below this (the idle setpoint is 0)."""


@dataclass
class Ground:
    """What the emulator's truth showed from the first touchdown on (whole microseconds)."""

    touchdown_us: int | None = None
    rows_before: int = 0
    """Flight-record rows (controller setpoints) before the touchdown."""
    idle_us: int | None = None
    """First instant after the touchdown with the thrust setpoint idle."""
    disarmed_us: int | None = None
    max_tilt_deg: float = 0.0
    thrust_after_idle: list[float] = field(default_factory=list)
    airborne: bool = False
    rested: bool = False
    """The emulator rested the vehicle on the ground (thrust below its weight) once."""


async def fly_and_watch(params: tuple[tuple[str, float], ...], name: str = "hover",
                        offboard: OffboardParams | None = None) -> tuple[Flown, Ground]:
    g = Ground()

    def during(flight, sim) -> None:  # type: ignore[no-untyped-def]
        ap = sim.autopilot
        on_ground = ap.body.pz >= 0.0
        armed = ap.commander.armed
        if armed and not on_ground:
            g.airborne = True
        if not g.airborne or not on_ground:
            return
        t_us = ap.time_us
        if g.touchdown_us is None:
            g.touchdown_us, g.rows_before = t_us, len(flight.record.rows)
        if not armed:
            g.disarmed_us = g.disarmed_us or t_us
            return
        # the tilt on the ground counts from the vehicle's first rest on it on: before, it is
        # the tilt it arrived with from the air (up to 32 deg with the px4 estimate's wander,
        # measured 2026-12-18), until the thrust falls below the weight
        g.rested = g.rested or ap.body.on_ground
        if g.rested:
            g.max_tilt_deg = max(g.max_tilt_deg, math.degrees(ap.tilt()))
        if g.idle_us is None and ap.thrust_sp <= IDLE_NORM:
            g.idle_us = t_us
        elif g.idle_us is not None:
            g.thrust_after_idle.append(ap.thrust_sp)

    f = await fly_lockstep("sih_quadx", mission(name), extra_px4_params=params, during=during,
                           params=offboard)
    return f, g


def ground_rows(f: Flown, g: Ground) -> np.ndarray:
    return f.flight.record.array()[g.rows_before:]


CASES = {
    "px4 estimate, ground 0.5 m above the estimate's zero": (*PX4_ESTIMATE,
                                                             ("SIM_EST_Z_OFF", -0.5),
                                                             ("SIM_EST_Z_DRIFT", 0.0)),
    "px4 estimate, ground 0.5 m below the estimate's zero": (*PX4_ESTIMATE,
                                                             ("SIM_EST_Z_OFF", 0.5),
                                                             ("SIM_EST_Z_DRIFT", 0.0)),
    "px4 estimate, ground drifting up 0.025 m/s": (*PX4_ESTIMATE, ("SIM_EST_Z_DRIFT", -0.025)),
    "px4 estimate, ground drifting down 0.025 m/s": (*PX4_ESTIMATE, ("SIM_EST_Z_DRIFT", 0.025)),
    "offset only, ground 0.5 m above the estimate's zero": (*OFFSET_ONLY,
                                                            ("SIM_EST_Z_OFF", -0.5),
                                                            ("SIM_EST_Z_DRIFT", 0.0)),
    "offset only, ground 0.5 m below the estimate's zero": (*OFFSET_ONLY,
                                                            ("SIM_EST_Z_OFF", 0.5),
                                                            ("SIM_EST_Z_DRIFT", 0.0)),
}


@pytest.mark.parametrize("params", CASES.values(), ids=CASES.keys())
async def test_the_hover_mission_lands_on_a_ground_the_estimate_has_wrong(
        params: tuple[tuple[str, float], ...]) -> None:
    f, g = await fly_and_watch(params)
    r = f.result
    assert r.mission_completed and r.landed and r.disarmed and not r.failsafe, r.events
    assert f.sim.armed is False
    assert g.touchdown_us is not None and g.idle_us is not None and g.disarmed_us is not None
    # measured (2026-12-18): idle 0.05-0.08 s after touchdown; bound 1 s (the issue's)
    assert g.idle_us - g.touchdown_us <= 1_000_000, (g.idle_us - g.touchdown_us)
    assert max(g.thrust_after_idle, default=0.0) <= IDLE_NORM  # idle until disarmed
    # measured 0.0 deg after the first rest (the emulator rests the vehicle level); bound 10 deg
    assert g.max_tilt_deg < 10.0
    # the controller's setpoints on the ground: none clamped (measured 12-19 of them, at most
    # 4.6 rad/s)
    rows = ground_rows(f, g)
    w = rows[:, [COLUMNS.index("omega_cmd_x_frd_rad_s"), COLUMNS.index("omega_cmd_y_frd_rad_s")]]
    assert not rows[:, COLUMNS.index("saturated")].any()
    assert np.abs(w).max(initial=0.0) < RATE_CLAMP_RAD_S
    # PX4 disarms (COM_DISARM_LAND 2 s after its landed state) within 3 s of the touchdown
    assert g.disarmed_us - g.touchdown_us <= 3_000_000, (g.disarmed_us - g.touchdown_us)
    # our own touchdown, not PX4's AUTO.LAND: ground contact idles, touchdown ends it
    texts = [what for _t, what in r.events]
    assert texts.count("ground contact: thrust idle, controller frozen") == 1, texts
    assert any(w.startswith("touchdown: no vertical motion") for w in texts), texts
    assert not any("AUTO.LAND" in w for w in texts), texts


async def test_the_old_landing_s_failure_is_the_controller_on_the_ground_for_seconds() -> None:
    """The real SITL's case (the ground 0.5 m above the estimate's zero): a descent to z = 0 of
    the estimate keeps pushing into the ground until the segment ends (main before this
    change: 445 setpoints, 1.78 s, 18 of them clamped at 6 rad/s, then PX4's AUTO.LAND).
    Now the controller stops on the ground within a tenth of a second."""
    f, g = await fly_and_watch(CASES["px4 estimate, ground 0.5 m above the estimate's zero"])
    rows = ground_rows(f, g)
    # measured 19 rows (0.076 s at 250 Hz); bound 0.3 s
    assert len(rows) <= 75, len(rows)


async def test_a_landing_on_a_wrong_ground_repeats_exactly() -> None:
    """Without the latency prediction: with it (offboard/predict.py) the last rows before the
    ground contact differed between two runs whenever this test's emulator watcher slowed the
    link's listeners (sample_age_s and the predicted position; measured 2026-12-18, 3 of 3
    runs; identical with predict_max_horizon_s = 0 and the same watcher): the prediction's
    lockstep timing, not the landing's."""
    params = CASES["px4 estimate, ground 0.5 m below the estimate's zero"]
    off = OffboardParams(predict_max_horizon_s=0.0)
    a, ga = await fly_and_watch(params, offboard=off)
    b, gb = await fly_and_watch(params, offboard=off)
    ra, rb = a.flight.record.array(), b.flight.record.array()
    assert ra.shape == rb.shape
    # t_s: the sim time the flight began at; NaN (no prediction) equals NaN
    assert np.array_equal(ra[:, 1:], rb[:, 1:], equal_nan=True)

    def from_mission(events: list[tuple[float, str]]) -> list[tuple[int, str]]:
        """The events from the mission's start on, ms after it (the pre-stream before it
        lasts a run-dependent number of quanta)."""
        t0 = next(t for t, w in events if w == "phase mission")
        return [(round((t - t0) * 1e3), w) for t, w in events if t >= t0]

    ea, eb = from_mission(a.result.events), from_mission(b.result.events)
    assert ea == eb
    assert [w for _t, w in ea][-3:-1] == ["ground contact: thrust idle, controller frozen",
                                          "touchdown: no vertical motion at idle thrust for "
                                          "300 ms after ground contact"]
    assert ga.rows_before == gb.rows_before
