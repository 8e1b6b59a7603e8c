"""`sim --mismatch`: the flown vehicle differs from its file by the given factors."""

from __future__ import annotations

import dataclasses
import math

import pytest

from quadinv_mav.config.mixer import Mixer
from quadinv_mav.config.spec import ConfigError
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from sim_bridge.bridge import SimBridge, SimConfig
from sim_bridge.mismatch import boot_values, mismatch_params, parse_mismatch
from sim_bridge.physics import RigidBody


def test_mismatch_text_is_parsed_into_keys_and_values() -> None:
    assert parse_mismatch("mass=1.25, drag=0,quadratic_drag=0.03") == {
        "mass": 1.25, "drag": 0.0, "quadratic_drag": 0.03}
    assert parse_mismatch("") == {}


@pytest.mark.parametrize(("text", "why"), [
    ("mass", "expected KEY=VALUE"), ("weight=2", "expected KEY=VALUE"),
    ("mass=heavy", "is not a number"), ("mass=-1", ">= 0"), ("mass=nan", ">= 0"),
    ("mass=1,mass=2", "given twice"),
])
def test_a_bad_mismatch_is_refused_with_the_reason(text: str, why: str) -> None:
    with pytest.raises(ConfigError, match=why):
        parse_mismatch(text)


def test_factors_apply_to_the_vehicle_and_its_px4_params() -> None:
    veh = load_vehicle(vehicle_path("sih_quadx"))
    got = dict(mismatch_params(
        {"mass": 1.25, "inertia": 0.6, "drag": 2.0, "motor_tau": 0.5, "rate_gains": 2.0,
         "quadratic_drag": 0.03, "latency_ms": 20.0}, veh, {"MC_ROLLRATE_K": 1.5}))
    assert got["SIH_MASS"] == pytest.approx(1.25)
    assert (got["SIH_IXX"], got["SIH_IYY"], got["SIH_IZZ"]) == pytest.approx(
        (0.015, 0.015, 0.018))
    assert got["SIH_KDV"] == pytest.approx(2.0)
    assert got["SIH_T_TAU"] == pytest.approx(0.025)
    assert got["MC_ROLLRATE_K"] == pytest.approx(3.0)  # the file's own 1.5, doubled
    assert got["MC_PITCHRATE_K"] == pytest.approx(2.0)
    assert got["SIM_KDV2"] == 0.03 and got["SIM_FI_LAT_MS"] == 20.0


async def test_the_emulator_flies_the_perturbed_vehicle() -> None:
    cfg = SimConfig.from_vehicle_file("sih_quadx", api_port=0, gcs_link=False, lockstep=True)
    extra = mismatch_params({"mass": 0.75, "quadratic_drag": 0.03}, cfg.vehicle,
                            boot_values(cfg))
    cfg = dataclasses.replace(cfg, px4_params=cfg.px4_params + extra)
    async with SimBridge(cfg) as sim:
        v = sim.autopilot.vehicle
        assert v.mass_kg == pytest.approx(0.75)
        assert v.quadratic_drag_n_s2_m2 == pytest.approx(0.03)
        assert sim.autopilot.body.kdq == pytest.approx(0.03)


def test_quadratic_drag_decelerates_by_k_v_squared_over_m() -> None:
    veh = dataclasses.replace(load_vehicle(vehicle_path("sih_quadx")), linear_drag_n_s_m=0.0,
                              quadratic_drag_n_s2_m2=0.03)
    body = RigidBody(veh, Mixer(veh))
    body.reset((0.0, 0.0, -10.0))
    body.vx, body.vy = 3.0, 4.0  # |v| = 5 m/s, level, motors off: only gravity and drag
    v0x = body.vx
    dt = 1e-4
    body.step(dt, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    ax = (body.vx - v0x) / dt
    assert ax == pytest.approx(-0.03 * 5.0 * 3.0 / veh.mass_kg, rel=1e-3)
    assert math.isclose(body.vy, 4.0 - 0.03 * 5.0 * 4.0 / veh.mass_kg * dt, rel_tol=1e-6)
