"""Actuator and envelope limits of the controller (table ``[limits]`` of a gains TOML file).

The paper has none (PITFALLS 8). Design (docs/CONTROLLER.md): the desired thrust vector is
tilt-limited and magnitude-limited with vertical priority; the collective thrust of eq 22 has its
``1 / (cos theta cos phi)`` bounded; rotor forces are projected into [rotor_min, rotor_max]
keeping roll/pitch torque first, yaw second and moving the collective last; integrators are
frozen while the channel they drive is saturated and are clamped always.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from quadinv_mav.config.spec import ConfigError, load_dataclass, param, read_toml


@dataclass(frozen=True)
class Limits:
    max_tilt_deg: float = param("Largest tilt of the thrust demand from vertical", unit="deg",
                                min=5.0, max=80.0, default=45.0)
    inversion_tilt_deg: float = param(
        "Tilt at which eq 22's 1/(cos theta cos phi) stops growing", unit="deg", min=5.0,
        max=85.0, default=60.0)
    thrust_max_fraction: float = param("Largest collective thrust, fraction of 4 x rotor max",
                                       min=0.1, max=1.0, default=0.9)
    rotor_min_fraction: float = param("Smallest rotor thrust, fraction of one rotor's max",
                                      min=0.0, max=0.5, default=0.02)
    max_integral_accel_m_s2: float = param(
        "Clamp of each translational integral term (K3 or C3 times its integral)",
        unit="m/s^2", min=0.0, max=100.0, default=3.0)
    max_integral_ang_accel_rad_s2: float = param(
        "Clamp of each attitude integral term (K3 times its integral)", unit="rad/s^2",
        min=0.0, max=1e4, default=20.0)
    max_disturbance_accel_m_s2: float = param(
        "Clamp of the observer's disturbance estimate per axis", unit="m/s^2", min=0.0,
        max=100.0, default=5.0)
    max_dt_s: float = param("A larger step between updates skips integration (time jump)",
                            unit="s", min=0.0, min_exclusive=True, max=10.0, default=0.1)
    attitude_priority: bool = param(
        "Project rotor forces keeping attitude torque (true) or clip each rotor (false, the "
        "straightforward mixer, for comparisons only)", default=True)

    def __post_init__(self) -> None:
        if self.inversion_tilt_deg < self.max_tilt_deg:
            raise ConfigError(
                f"inversion_tilt_deg: {self.inversion_tilt_deg} deg must be >= max_tilt_deg "
                f"({self.max_tilt_deg} deg)")


def load_limits(path: str | Path) -> Limits:
    """Load ``[limits]`` of a gains TOML file (all defaults when the table is absent)."""
    data = read_toml(path)
    table = data.get("limits", {})
    try:
        return load_dataclass(Limits, table, path="limits")
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None

