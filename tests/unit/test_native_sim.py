"""The emulator's compiled twins (physics, autopilot) fly bit-identically to the pure modules.

One process runs everything pure (``QUADINV_NATIVE=0``), one runs the twins; both fly the same
scenario (rates, saturating rates, clipped thrust, attitude, landing, the Case 3 disturbance,
wind and gusts, disarm) and print every state; the transcripts must be equal.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from sim_bridge import autopilot, physics

SCENARIO = r"""
import hashlib, math, sys
from quadinv_mav.config.spec import read_toml
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from sim_bridge import autopilot, physics
from sim_bridge.autopilot import Autopilot, Setpoint
from sim_bridge.modes import Mode
from sim_bridge.params import ParamStore

path = vehicle_path(sys.argv[1])
vehicle = load_vehicle(path)
params = ParamStore(dict(read_toml(path).get("px4_params", {})))
params.set("MPC_THR_HOVER", round(vehicle.hover_thrust_norm, 4))
ap = Autopilot(vehicle, params)
ap.body.reset((0.0, 0.0, -1.0))
ap.commander.landed = False
ap.commander.armed = True
ap.commander.mode = Mode.OFFBOARD
h = hashlib.sha256()
for k in range(4000):
    t = k * 0.001
    phase = (k // 500) % 4
    if phase == 0:
        sp = Setpoint("rates", rates_frd=(0.8 * math.sin(3 * t), 0.5 * math.cos(2 * t), 0.3),
                      thrust=0.55)
    elif phase == 1:
        sp = Setpoint("rates", rates_frd=(6.0 * math.sin(9 * t), -4.0, 2.0), thrust=0.97)
    elif phase == 2:
        sp = Setpoint("rates", rates_frd=(0.0, 0.2, -0.1), thrust=1.2)
    else:
        sp = Setpoint("attitude", q_ned_frd=(math.cos(0.2), math.sin(0.2), 0.0, 0.0),
                      thrust=0.2, yaw_rate_rad_s=0.2)
    if k == 2000:
        for name, value in (("SIM_DIST_CASE", 3), ("SIM_WIND_N", 2.0), ("SIM_GUST_STD", 1.0)):
            params.set(name, value)
    if k == 3600:
        ap.commander.armed = False
    ap.setpoint = sp
    ap.step()
    h.update(repr((ap.truth(), ap.motor_cmd, ap.torque_sp, ap.rate_sp)).encode())
print(physics.NATIVE, autopilot.NATIVE, h.hexdigest())
"""

needs_twins = pytest.mark.skipif(
    not (physics.NATIVE and autopilot.NATIVE) and os.environ.get("QUADINV_REQUIRE_NATIVE") != "1",
    reason="the emulator's compiled twins are not built here")


def _fly(vehicle: str, native_on: bool) -> list[str]:
    env = {**os.environ, "QUADINV_NATIVE": "1" if native_on else "0"}
    out = subprocess.run([sys.executable, "-c", SCENARIO, vehicle], env=env, check=True,
                         capture_output=True, text=True, timeout=120).stdout.split()
    return out


@needs_twins
@pytest.mark.parametrize("vehicle", ["sih_quadx", "paper"])
def test_compiled_and_pure_emulator_fly_bit_identically(vehicle: str) -> None:
    pure = _fly(vehicle, native_on=False)
    compiled = _fly(vehicle, native_on=True)
    assert pure[:2] == ["False", "False"]
    assert compiled[:2] == ["True", "True"]
    assert compiled[2] == pure[2]
