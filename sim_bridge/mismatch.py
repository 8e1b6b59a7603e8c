"""``sim --mismatch``: fly a vehicle that differs from its file by given factors.

The controller flies the model in its own vehicle file (``fly --vehicle``); the emulator flies
``sim --vehicle`` perturbed by ``--mismatch KEY=VALUE,...``, so that a flight shows what a
wrong prior costs. Each key becomes PX4 (SIH) parameters at boot, applied on top of the vehicle
file's own [px4_params]:

| key | meaning | parameters |
|---|---|---|
| mass | factor on the mass | SIH_MASS |
| inertia | factor on Ixx, Iyy, Izz | SIH_IXX, SIH_IYY, SIH_IZZ |
| drag | factor on the linear drag | SIH_KDV |
| quadratic_drag | quadratic drag k, N s^2/m^2 (absolute: SIH has none) | SIM_KDV2 |
| motor_tau | factor on the motor time constant | SIH_T_TAU |
| rate_gains | factor on the rate loops' gains | MC_ROLLRATE_K, MC_PITCHRATE_K, MC_YAWRATE_K |
| latency_ms | telemetry latency, ms (absolute) | SIM_FI_LAT_MS |
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from quadinv_mav.config.spec import ConfigError
from quadinv_mav.config.vehicle import VehicleParams
from sim_bridge.autopilot import sih_params

_FACTORS: dict[str, tuple[str, ...]] = {
    "mass": ("SIH_MASS",),
    "inertia": ("SIH_IXX", "SIH_IYY", "SIH_IZZ"),
    "drag": ("SIH_KDV",),
    "motor_tau": ("SIH_T_TAU",),
    "rate_gains": ("MC_ROLLRATE_K", "MC_PITCHRATE_K", "MC_YAWRATE_K"),
}
_ABSOLUTE: dict[str, str] = {"quadratic_drag": "SIM_KDV2", "latency_ms": "SIM_FI_LAT_MS"}
KEYS = tuple(_FACTORS) + tuple(_ABSOLUTE)


def parse_mismatch(text: str) -> dict[str, float]:
    """``"mass=1.25,drag=0"`` -> {"mass": 1.25, "drag": 0.0}; ConfigError names a bad item."""
    out: dict[str, float] = {}
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        key, sep, value = item.partition("=")
        key = key.strip().lower()
        if not sep or key not in KEYS:
            raise ConfigError(f"--mismatch {item!r}: expected KEY=VALUE with KEY one of "
                              f"{', '.join(KEYS)}")
        try:
            v = float(value)
        except ValueError:
            raise ConfigError(f"--mismatch {item!r}: {value!r} is not a number") from None
        if not math.isfinite(v) or v < 0.0:
            raise ConfigError(f"--mismatch {item!r}: expected a finite value >= 0")
        if key in out:
            raise ConfigError(f"--mismatch: {key} given twice")
        out[key] = v
    return out


def boot_values(config: Any) -> dict[str, float]:
    """The boot parameters a SimConfig sets on top of the defaults: the vehicle file's
    ``[px4_params]`` (``airframe_params``), then ``px4_params``."""
    return {**dict(getattr(config, "airframe_params", ())), **dict(config.px4_params)}


def mismatch_params(mismatch: Mapping[str, float], vehicle: VehicleParams,
                    px4_params: Mapping[str, float]) -> tuple[tuple[str, float], ...]:
    """The boot parameters of ``mismatch`` applied to ``vehicle`` and its [px4_params]
    (``px4_params`` wins over the vehicle's own SIH values, as at boot)."""
    base = {**sih_params(vehicle), "MC_ROLLRATE_K": 1.0, "MC_PITCHRATE_K": 1.0,
            "MC_YAWRATE_K": 1.0, **dict(px4_params)}
    out: list[tuple[str, float]] = []
    for key, value in mismatch.items():
        if key in _ABSOLUTE:
            out.append((_ABSOLUTE[key], value))
            continue
        for name in _FACTORS[key]:
            out.append((name, float(base[name]) * value))
    return tuple(out)
