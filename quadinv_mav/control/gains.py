"""Controller gains (`configs/gains/*.toml`, table ``[gains]``), designed from closed-loop poles.

Each loop of the paper has the error dynamics (eqs 30 and 45)

    e'' + K1 e' + K2 e + K3 * integral(e' + Lambda e) = 0,  K1 = Lambda + R,  K2 = Lambda R

whose characteristic polynomial factors exactly as ``(s + Lambda) (s^2 + R s + K3)``: the
paper's parameters *are* a pole placement. ``Lambda`` is the real pole of the sliding surface
(eq 25 / 43) and ``s^2 + R s + K3`` gives the other two (complex when R^2 < 4 K3). Any positive
(Lambda, R) and K3 >= 0 is stable; :meth:`Gains.poles` lists them. The outer loop uses the same
form with (Lambda2, S0, C3) (eqs 47-48).
"""

from __future__ import annotations

import cmath
from dataclasses import dataclass
from pathlib import Path

from quadinv_mav.config.spec import ConfigError, load_toml_dataclass, param

Vec4 = tuple[float, float, float, float]
Vec2 = tuple[float, float]
Poles = tuple[complex, complex, complex]


def channel_poles(lam: float, r: float, k3: float) -> Poles:
    """Closed-loop poles (rad/s, left half plane) of ``(s + lam)(s^2 + r s + k3)``."""
    disc = cmath.sqrt(r * r - 4.0 * k3)
    return (complex(-lam, 0.0), (-r + disc) / 2.0, (-r - disc) / 2.0)


def _slowest(p: Poles) -> float:
    return min(-z.real for z in p)


def _fastest(p: Poles) -> float:
    return max(abs(z) for z in p)


@dataclass(frozen=True)
class Gains:
    """Gains of the inner loop (z, phi, theta, psi), the outer loop (x, y) and V_r."""

    lambda1: tuple[float, float, float, float] = param(
        "Lambda1: sliding-surface pole of (z, phi, theta, psi), eq 25",
        unit="1/s", min=0.0, min_exclusive=True, max=1000.0)
    r: tuple[float, float, float, float] = param(
        "R of (z, phi, theta, psi): K1 = Lambda1 + R, K2 = Lambda1 R (eqs 31-32)",
        unit="1/s", min=0.0, min_exclusive=True, max=1000.0)
    k3: tuple[float, float, float, float] = param(
        "K3 of (z, phi, theta, psi): integral of r1 (eq 29)", unit="1/s^2", min=0.0, max=1e6)
    lambda2: tuple[float, float] = param(
        "Lambda2: sliding-surface pole of (x, y), eq 43", unit="1/s",
        min=0.0, min_exclusive=True, max=1000.0)
    s0: tuple[float, float] = param(
        "S0 of (x, y): C1 = Lambda2 + S0, C2 = Lambda2 S0 (eqs 47-48)",
        unit="1/s", min=0.0, min_exclusive=True, max=1000.0)
    c3: tuple[float, float] = param(
        "C3 of (x, y): integral of r2 (eq 45)", unit="1/s^2", min=0.0, max=1e6)
    p_s: tuple[float, float] = param(
        "p22, p33 of P1 (Theorem 1's P_s) for V_r", min=0.0, min_exclusive=True, max=1e6,
        default=(1.0, 1.0))
    q1: tuple[float, float] = param(
        "q11, q22 of Q1 (Theorem 1) for V_r; 0 disables V_r", min=0.0, max=1e6,
        default=(1.0, 1.0))
    epsilon: float = param("Theorem 1's epsilon band on r1' Ps Ps' r1 (eqs 55-56)",
                           unit="rad^2/s^2", min=0.0, min_exclusive=True, max=1e6,
                           default=1e-4)
    observer_bandwidth_rad_s: float = param(
        "Triple pole of the translational disturbance observer (0 = off); keep it below a "
        "tenth of the control rate in rad/s", unit="rad/s", min=0.0, max=1000.0, default=0.0)
    min_time_scale_ratio: float = param(
        "Required ratio of the slowest attitude pole to the fastest x/y pole", min=1.0,
        max=100.0, default=1.5)

    def __post_init__(self) -> None:
        inner = min(_slowest(self.channel(1)), _slowest(self.channel(2)))
        outer = max(_fastest(self.channel(4)), _fastest(self.channel(5)))
        if inner < self.min_time_scale_ratio * outer:
            raise ConfigError(
                f"lambda2: the x/y loop (fastest pole {outer:.3g} rad/s) must be at least "
                f"{self.min_time_scale_ratio:g}x slower than the attitude loop (slowest pole "
                f"{inner:.3g} rad/s): raise lambda1/r/k3 of phi, theta or lower lambda2/s0/c3"
            )

    def channel(self, i: int) -> Poles:
        """Poles of channel i: 0 z, 1 phi, 2 theta, 3 psi, 4 x, 5 y."""
        if i < 4:
            return channel_poles(self.lambda1[i], self.r[i], self.k3[i])
        j = i - 4
        return channel_poles(self.lambda2[j], self.s0[j], self.c3[j])

    def poles(self) -> dict[str, Poles]:
        """Closed-loop poles of every channel (rad/s), by channel name."""
        names = ("z", "phi", "theta", "psi", "x", "y")
        return {name: self.channel(i) for i, name in enumerate(names)}

    @property
    def k1(self) -> Vec4:
        a, b = self.lambda1, self.r
        return (a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3])

    @property
    def k2(self) -> Vec4:
        a, b = self.lambda1, self.r
        return (a[0] * b[0], a[1] * b[1], a[2] * b[2], a[3] * b[3])

    @property
    def c1(self) -> Vec2:
        return (self.lambda2[0] + self.s0[0], self.lambda2[1] + self.s0[1])

    @property
    def c2(self) -> Vec2:
        return (self.lambda2[0] * self.s0[0], self.lambda2[1] * self.s0[1])


def load_gains(path: str | Path) -> Gains:
    """Load and validate ``[gains]`` of a gains TOML file (ConfigError names the field)."""
    return load_toml_dataclass(Gains, path, table="gains")


def gains_path(name_or_path: str | Path) -> Path:
    """Resolve ``paper`` / ``sih_quadx`` to ``configs/gains/<name>.toml``; paths pass through."""
    from quadinv_mav.config.vehicle import CONFIG_DIR

    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    return CONFIG_DIR / "gains" / f"{name_or_path}.toml"
