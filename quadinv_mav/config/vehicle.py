"""Vehicle physical parameters (`configs/vehicles/*.toml`), shared by controller and emulator.

Body axes: the rotor geometry below is given in the body FRD frame (x forward, y right,
z down), as PX4 does. Inertia is principal, about the body axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from quadinv_mav.config.spec import ConfigError, load_toml_dataclass, param


@dataclass(frozen=True, kw_only=True)
class VehicleParams:
    """A multicopter's rigid-body, rotor and drag parameters (SI units)."""

    name: str = param("Human-readable vehicle name")
    mass_kg: float = param("Total mass", unit="kg", min=0.0, min_exclusive=True, max=1000.0)
    inertia_kg_m2: tuple[float, float, float] = param(
        "Principal moments of inertia (Ixx, Iyy, Izz) about body axes",
        unit="kg m^2", min=0.0, min_exclusive=True, max=1e4,
    )
    rotor_inertia_kg_m2: float = param(
        "Rotor (propeller + motor bell) inertia about the spin axis (the paper's Jp)",
        unit="kg m^2", min=0.0, max=100.0,
    )
    gravity_m_s2: float = param("Gravitational acceleration", unit="m/s^2", default=9.81,
                                min=0.0, min_exclusive=True, max=30.0)
    layout: str = param("Rotor layout: 'plus' (paper eq 10) or 'x' (PX4 quadx)",
                        choices=("plus", "x"))
    arm_length_m: float = param("Distance from the centre of mass to each rotor (the paper's l)",
                                unit="m", min=0.0, min_exclusive=True, max=10.0)
    yaw_moment_coeff_m: float = param(
        "Rotor drag torque per unit thrust (the paper's c): tau_yaw_i = c f_i",
        unit="m", min=0.0, min_exclusive=True, max=1.0,
    )
    thrust_coeff_n_s2: float = param(
        "Thrust coefficient k in f = k w^2 (w: rotor speed)",
        unit="N/(rad/s)^2", min=0.0, min_exclusive=True, max=1.0,
    )
    motor_max_thrust_n: float = param("Maximum thrust of one rotor", unit="N",
                                      min=0.0, min_exclusive=True, max=1e4)
    motor_time_constant_s: float = param("First-order motor thrust lag", unit="s",
                                         default=0.0, min=0.0, max=1.0)
    thrust_model_factor: float = param(
        "PX4 THR_MDL_FAC: 0 = thrust linear in the normalized command, 1 = quadratic",
        default=0.0, min=0.0, max=1.0,
    )
    linear_drag_n_s_m: float = param("Linear translational drag coefficient (SIH_KDV)",
                                     unit="N s/m", default=0.0, min=0.0, max=100.0)
    angular_damping_nm_s_rad: float = param("Angular damping (SIH_KDW)", unit="N m s/rad",
                                            default=0.0, min=0.0, max=100.0)
    quadratic_drag_n_s2_m2: float = param(
        "Quadratic translational drag coefficient: F = -k |v| v (SIH has none: 0)",
        unit="N s^2/m^2", default=0.0, min=0.0, max=10.0)

    def __post_init__(self) -> None:
        if 4.0 * self.motor_max_thrust_n <= self.mass_kg * self.gravity_m_s2:
            raise ConfigError(
                f"motor_max_thrust_n: 4 x {self.motor_max_thrust_n} N cannot lift "
                f"{self.mass_kg} kg x {self.gravity_m_s2} m/s^2 (needs > "
                f"{self.mass_kg * self.gravity_m_s2 / 4:.3f} N per rotor)"
            )

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.gravity_m_s2

    @property
    def max_total_thrust_n(self) -> float:
        return 4.0 * self.motor_max_thrust_n

    def thrust_from_normalized(self, thrust_norm: float) -> float:
        """Collective thrust in N for a normalized collective command in [0, 1] (PX4 curve)."""
        t = min(max(thrust_norm, 0.0), 1.0)
        f = self.thrust_model_factor
        return self.max_total_thrust_n * ((1.0 - f) * t + f * t * t)

    def normalized_from_thrust(self, thrust_n: float) -> float:
        """Inverse of :meth:`thrust_from_normalized`, clamped to [0, 1]."""
        r = min(max(thrust_n / self.max_total_thrust_n, 0.0), 1.0)
        f = self.thrust_model_factor
        if f < 1e-9:
            return r
        # f t^2 + (1 - f) t - r = 0, positive root
        return (-(1.0 - f) + math.sqrt((1.0 - f) ** 2 + 4.0 * f * r)) / (2.0 * f)

    @property
    def hover_thrust_norm(self) -> float:
        """Normalized collective thrust that balances gravity (PX4's MPC_THR_HOVER)."""
        return self.normalized_from_thrust(self.weight_n)

    def rotor_positions_frd_m(self) -> tuple[tuple[float, float], ...]:
        """(x, y) of rotors 1..4 in body FRD, in PX4's motor order for the layout.

        plus: paper eq 10 order (1 left, 2 front, 3 right, 4 rear), so that
        tau_phi = l (f3 - f1) and tau_theta = l (f2 - f4); x: PX4 quadx order
        (1 front-right, 2 rear-left, 3 front-left, 4 rear-right).
        """
        l = self.arm_length_m
        if self.layout == "x":
            d = l / math.sqrt(2.0)
            return ((d, d), (-d, -d), (d, -d), (-d, d))
        # plus, paper eq 10: tau_roll about paper x from f3 - f1, tau_pitch from f2 - f4
        return ((0.0, -l), (l, 0.0), (0.0, l), (-l, 0.0))


def load_vehicle(path: str | Path) -> VehicleParams:
    """Load and validate a vehicle TOML file (top-level table ``[vehicle]``)."""
    return load_toml_dataclass(VehicleParams, path, table="vehicle")


CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs"


def vehicle_path(name_or_path: str | Path) -> Path:
    """Resolve ``paper`` / ``sih_quadx`` to ``configs/vehicles/<name>.toml``; paths pass through."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    return CONFIG_DIR / "vehicles" / f"{name_or_path}.toml"
