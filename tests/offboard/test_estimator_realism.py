"""The emulator's px4 estimate (sim --estimator px4) makes a flight look like one on a real PX4
SITL: the same paths give RMS errors within a factor of 2 of the real figures.

Real PX4 1.16-dev SITL, SIH quadx, `fly` at 250 Hz with sih_quadx.toml (shared/docs
PX4_EMULATION.md): the min-jerk move (0,0,-5) -> (20,5,-15) NED in 20 s at 0.20 m RMS (3D,
against PX4's own estimate) and the 2.5 m, 3 m/s circle at 0.25 m RMS, a slow wander with the
body-rate commands jittering by about +-1 rad/s in hover. With the ideal estimate the same
flights track to about 1 mm, 300x better than the real vehicle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from offboard_sim import fly_lockstep, mission

from quadinv_mav.offboard.record import COLUMNS

pytestmark = [pytest.mark.io, pytest.mark.slow]

PX4_ESTIMATE = (("SIM_EST_MODE", 1),)


def _rms3d(rms: tuple[float, float, float]) -> float:
    return math.sqrt(sum(v * v for v in rms))


@pytest.mark.parametrize(("name", "real_rms_m"), [("px4_sitl_line", 0.20), ("circle", 0.25)])
async def test_px4_estimate_gives_the_real_sitl_tracking_error_within_a_factor_of_2(
        name: str, real_rms_m: float) -> None:
    f = await fly_lockstep("sih_quadx", mission(name), extra_px4_params=PX4_ESTIMATE)
    r = f.result
    # landed and disarmed; on the line the estimate's ground has drifted 0.5 m by the landing
    # (SIM_EST_Z_DRIFT) and the autopilot's landing detector disarms the vehicle during the land
    # segment, as on the real SITL (issue "Fly the vehicle you have", step 0)
    assert r.landed and r.disarmed
    # measured (merged tree, SIM_EST_VH_STD 0.30, 2026-12-18, SIM_FI_SEED 1..3): line
    # 0.158-0.223 m, circle 0.134-0.241 m
    assert real_rms_m / 2 <= _rms3d(r.rms_pos_err_m) <= real_rms_m * 2, r.rms_pos_err_m


async def test_px4_estimate_makes_the_rate_commands_jitter_in_hover() -> None:
    ideal = await fly_lockstep("sih_quadx", mission("hover"))
    px4 = await fly_lockstep("sih_quadx", mission("hover"), extra_px4_params=PX4_ESTIMATE)

    def hover_rate_std(rec: np.ndarray) -> float:
        t = rec[:, COLUMNS.index("t_s")]
        m = rec[rec[:, COLUMNS.index("in_mission")] > 0.5]
        t = m[:, COLUMNS.index("t_s")]
        mid = (t > t[0] + 7.0) & (t < t[0] + 14.0)  # the 10 s hover after the 5 s climb
        w = m[mid][:, [COLUMNS.index("omega_cmd_x_frd_rad_s"),
                       COLUMNS.index("omega_cmd_y_frd_rad_s")]]
        return float(w.std())

    # measured (2026-12-18): ideal < 0.001 rad/s; px4 estimate 0.6-1.3 rad/s (real: about +-1)
    assert hover_rate_std(ideal.flight.record.array()) < 0.01
    assert 0.3 <= hover_rate_std(px4.flight.record.array()) <= 2.0


async def test_a_lockstep_flight_with_the_px4_estimate_repeats_exactly() -> None:
    a = await fly_lockstep("sih_quadx", mission("hover"), extra_px4_params=PX4_ESTIMATE)
    b = await fly_lockstep("sih_quadx", mission("hover"), extra_px4_params=PX4_ESTIMATE)
    ra, rb = a.flight.record.array(), b.flight.record.array()
    assert ra.shape == rb.shape
    assert np.array_equal(ra[:, 1:], rb[:, 1:])  # t_s: the sim time the flight began at
    c = await fly_lockstep("sih_quadx", mission("hover"),
                           extra_px4_params=(*PX4_ESTIMATE, ("SIM_FI_SEED", 2)))
    assert not np.array_equal(ra[:, 5:8], c.flight.record.array()[:, 5:8])
