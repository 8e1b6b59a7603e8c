"""`quadinv-mav identify` on emulator flights whose vehicle is known: the values are recovered,
and the identified vehicle file flies the mismatched vehicle better than the prior."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from offboard_sim import fly_lockstep, mission

from quadinv_mav.cli.main import main
from quadinv_mav.config.vehicle import load_vehicle
from quadinv_mav.identify.vehicle_file import identify
from quadinv_mav.logs.telemetry import load_telemetry
from sim_bridge.bridge import SimConfig
from sim_bridge.mismatch import boot_values, mismatch_params

pytestmark = [pytest.mark.io, pytest.mark.slow]


async def _fly(tmp_path: Path, name: str, mismatch: dict[str, float]) -> Path:
    veh = SimConfig.from_vehicle_file("sih_quadx")
    extra = mismatch_params(mismatch, veh.vehicle, boot_values(veh))
    tlog = tmp_path / f"{name}.tlog"
    f = await fly_lockstep("sih_quadx", mission("figure_eight"), extra_px4_params=extra,
                           tlog_path=tlog)
    assert f.result.landed and f.result.disarmed
    return tlog


async def test_an_emulated_vehicles_mass_and_drag_are_recovered_and_fly_better(
        tmp_path: Path) -> None:
    # the emulator flies 1.25 kg and 2 N s/m of drag; the controller's file says 1 kg, 1 N s/m
    tlog = await _fly(tmp_path, "heavy", {"mass": 1.25, "drag": 2.0})
    ident = identify(load_telemetry(tlog))
    assert ident.hover_thrust is not None and ident.drag_per_mass_1_s is not None
    # truth: hover 1.25 x 9.81 / 20 = 0.6131; drag per unit mass 2 / 1.25 = 1.6 /s
    # (measured 2026-12-18: 0.6129, 1.5987)
    assert ident.hover_thrust.value == pytest.approx(1.25 * 9.81 / 20.0, rel=0.01)
    assert ident.drag_per_mass_1_s.value == pytest.approx(1.6, rel=0.02)
    out = tmp_path / "identified.toml"
    assert main(["identify", str(tlog), "--mass-kg", "1.25", "--out", str(out)]) == 0
    veh = load_vehicle(out)
    assert veh.name == "sih_quadx"  # fly finds the base's gains
    assert veh.mass_kg == 1.25
    assert veh.motor_max_thrust_n == pytest.approx(5.0, rel=0.01)
    assert veh.linear_drag_n_s_m == pytest.approx(2.0, rel=0.02)
    assert SimConfig.from_vehicle_file(out).airframe_params == (
        ("MPC_THR_HOVER", pytest.approx(0.6131, abs=0.001)),)
    # the identified file flies the heavy, draggy vehicle far better than the prior did
    # (measured 2026-12-18, figure-eight 3D RMS: prior 0.092 m, identified 0.003 m)
    veh_cfg = SimConfig.from_vehicle_file("sih_quadx")
    extra = mismatch_params({"mass": 1.25, "drag": 2.0}, veh_cfg.vehicle, boot_values(veh_cfg))
    prior = await fly_lockstep("sih_quadx", mission("figure_eight"), extra_px4_params=extra)
    tuned = await fly_lockstep(str(out), mission("figure_eight"), extra_px4_params=extra,
                               gains="sih_quadx", sim_vehicle="sih_quadx")

    def rms3d(r: tuple[float, float, float]) -> float:
        return math.sqrt(sum(v * v for v in r))

    assert rms3d(tuned.result.rms_pos_err_m) <= rms3d(prior.result.rms_pos_err_m) / 10
    assert rms3d(tuned.result.rms_pos_err_m) <= 0.01


async def test_halving_the_emulators_rate_gains_doubles_the_identified_rate_loop_lag(
        tmp_path: Path) -> None:
    def lag_s(tlog: Path) -> tuple[float, float]:
        rl = identify(load_telemetry(tlog)).rate_loop
        return tuple(r.delay_s.value + 1.0 / r.bandwidth_rad_s.value  # type: ignore[return-value]
                     for r in (rl["roll"], rl["pitch"]))

    nominal = lag_s(await _fly(tmp_path, "nominal", {}))
    slow = lag_s(await _fly(tmp_path, "slow", {"rate_gains": 0.5}))
    # the SIH quadx's rate loop: 63 % of a step in 0.094 s in the emulator
    # (sim_bridge/rate_step.py), 0.06-0.08 s on a real PX4 SITL; measured (2026-12-18):
    # dead time + 1 / bandwidth 0.061 / 0.063 s nominal, 0.117 / 0.118 s at half the gains
    assert all(0.04 <= v <= 0.12 for v in nominal), nominal
    assert all(1.5 <= s / n <= 2.5 for s, n in zip(slow, nominal, strict=True)), (slow, nominal)
    assert not any(math.isnan(v) for v in (*nominal, *slow))
