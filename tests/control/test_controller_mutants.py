"""The disturbance observer at its clamp, step by step (quadinv_mav/control/controller.py): the
estimate is the documented third-order ESO recursion with, on a clamped axis, the estimate set
to +-max_disturbance_accel_m_s2 and its rate set to zero. Kills the mutants of the partial
`tools/mutation controller` run that leave a rate at the clamp (docs/TESTING.md)."""

from __future__ import annotations

import pytest

from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.controller import DynamicInversionController
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.control.types import Reference, State

SIH = load_vehicle(vehicle_path("sih_quadx"))
GAINS = load_gains(gains_path("sih_quadx"))
LIMITS = load_limits(gains_path("sih_quadx"))
DMAX = LIMITS.max_disturbance_accel_m_s2  # 5 m/s^2
DT = 0.004
LEVEL = (0.0, 0.0, 0.0)


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_at_the_clamp_the_estimate_stops_and_its_rate_restarts_at_zero(axis: int,
                                                                     sign: float) -> None:
    # 3 x the clamp on one axis for 1 s, then none for 1 s: every step's estimate equals the
    # ESO recursion (gains 3w, 3w^2, w^3, forward Euler) clamped with a zero rate
    w = GAINS.observer_bandwidth_rad_s
    l1, l2, l3 = 3 * w, 3 * w * w, w**3
    m, g, kdv = SIH.mass_kg, SIH.gravity_m_s2, SIH.linear_drag_n_s_m / SIH.mass_kg
    ctl = DynamicInversionController(SIH, GAINS, LIMITS)
    ref = Reference((0.0, 0.0, 5.0))
    v = [0.0, 0.0, 0.0]
    vh, dh, ddh, inn, am = [0.0] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3
    clamped = 0
    for k in range(500):
        out = ctl.update(k * DT, State((0.0, 0.0, 5.0), tuple(v), LEVEL, LEVEL), ref)
        for i in range(3):
            if k == 0:
                vh[i] = v[i]
            else:
                vh[i] += DT * (am[i] + dh[i] + l1 * inn[i])
                dh[i] += DT * (ddh[i] + l2 * inn[i])
                ddh[i] += DT * l3 * inn[i]
                if not -DMAX < dh[i] < DMAX:
                    dh[i], ddh[i] = (DMAX if dh[i] > 0.0 else -DMAX), 0.0
                    clamped += 1
            inn[i] = v[i] - vh[i]
        assert ctl.disturbance_estimate_nwu_m_s2 == pytest.approx(dh, rel=1e-9, abs=1e-12), k
        am = [-kdv * v[0], -kdv * v[1], out.thrust_n / m - g - kdv * v[2]]
        d = sign * 3.0 * DMAX if k < 250 else 0.0
        v = [v[i] + DT * (am[i] + (d if i == axis else 0.0)) for i in range(3)]
    assert clamped > 100  # the clamp held for most of the first second
    assert abs(dh[axis]) < 0.5 * DMAX  # and the estimate came back once the disturbance went
