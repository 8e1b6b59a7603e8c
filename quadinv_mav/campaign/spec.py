"""The campaign file (``configs/campaigns/*.toml``): what to fly, against what, how often.

```toml
[campaign]
name = "case3_mass_inertia"
seed = 1
flights_per_cell = 20
missions = ["paper_case3"]
vehicle = "paper"           # the controller's vehicle file (and its gains, unless `gains`)
sim_vehicle = "paper"       # the flown vehicle before the perturbations (default: vehicle)

[perturb.mass]              # a factor on the flown vehicle's mass, drawn per flight
uniform = [0.9, 1.1]
[perturb.inertia]
normal = [1.0, 0.05]        # mean, std
[perturb.latency_ms]
grid = [0, 20, 50]          # one cell per value (cells = missions x every grid)
```
Perturbation keys: the factors and values of ``sim --mismatch`` (mass, inertia, drag,
motor_tau, rate_gains factors; quadratic_drag N s^2/m^2, latency_ms) and loss (outgoing packet
loss 0..1), wind_n_m_s, gust_std_m_s, estimator (0 ideal, 1 px4), disturbance (0 none, 3 the
paper's Case 3). Each takes exactly one of ``grid``, ``uniform``, ``normal``, ``value``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quadinv_mav.config.spec import ConfigError, load_dataclass, param, read_toml

KEYS: dict[str, tuple[float, float]] = {
    "mass": (0.1, 10.0), "inertia": (0.1, 10.0), "drag": (0.0, 20.0), "motor_tau": (0.0, 20.0),
    "rate_gains": (0.01, 100.0), "quadratic_drag": (0.0, 10.0), "latency_ms": (0.0, 5000.0),
    "loss": (0.0, 1.0), "wind_n_m_s": (-50.0, 50.0), "gust_std_m_s": (0.0, 20.0),
    "estimator": (0.0, 1.0), "disturbance": (0.0, 3.0),
}
"""Perturbation key -> the range its values must lie in."""
MAX_FLIGHTS = 1_000_000


@dataclass(frozen=True)
class CampaignHeader:
    name: str = param("Campaign name (used for the output folder)")
    seed: int = param("Campaign seed: flight i's seed derives from (seed, i)", min=0,
                      max=2**63 - 1)
    flights_per_cell: int = param("Flights per cell", min=1, max=100_000)
    missions: tuple[str, ...] = param("Mission names or files, one cell axis")
    vehicle: str = param("The controller's vehicle file or name")
    gains: str | None = param("Gains file or name (default: the vehicle's)", default=None)
    sim_vehicle: str | None = param("The flown vehicle before perturbation (default: vehicle)",
                                    default=None)
    output: str = param("Offboard output", default="rates", choices=("rates", "actuators"))
    transport: str = param(
        "How a flight reaches the emulator: inprocess (one synchronous loop, no sockets; the "
        "same record bit for bit) or udp (two event loops over loopback, strict lockstep)",
        default="inprocess", choices=("inprocess", "udp"))
    description: str = param("What the campaign asks", default="")
    pass_rms_m: float = param("A flight passes when its 3D RMS error is at most this", unit="m",
                              default=0.05, min=0.0, max=1e3)


@dataclass(frozen=True)
class Perturbation:
    grid: tuple[float, ...] | None = param("Values, one cell each", default=None)
    uniform: tuple[float, float] | None = param("[low, high], drawn per flight", default=None)
    normal: tuple[float, float] | None = param("[mean, std], drawn per flight", default=None)
    value: float | None = param("A fixed value", default=None)

    def __post_init__(self) -> None:
        given = [k for k in ("grid", "uniform", "normal", "value") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ConfigError(f"give exactly one of grid, uniform, normal, value (got "
                              f"{', '.join(given) or 'none'})")
        if self.grid is not None and not 1 <= len(self.grid) <= 1000:
            raise ConfigError("grid: 1 to 1000 values")
        if self.uniform is not None and not self.uniform[0] <= self.uniform[1]:
            raise ConfigError("uniform: [low, high] with low <= high")
        if self.normal is not None and not self.normal[1] >= 0.0:
            raise ConfigError("normal: [mean, std] with std >= 0")


@dataclass(frozen=True)
class Campaign:
    header: CampaignHeader
    perturb: tuple[tuple[str, Perturbation], ...]
    source: str = ""

    @property
    def grid_axes(self) -> tuple[tuple[str, tuple[float, ...]], ...]:
        return tuple((k, p.grid) for k, p in self.perturb if p.grid is not None)

    @property
    def n_cells(self) -> int:
        return len(self.header.missions) * math.prod(len(g) for _, g in self.grid_axes)

    @property
    def n_flights(self) -> int:
        return self.n_cells * self.header.flights_per_cell


def _check_range(key: str, p: Perturbation) -> None:
    lo, hi = KEYS[key]
    vals: list[float] = []
    if p.grid is not None:
        vals += list(p.grid)
    if p.uniform is not None:
        vals += list(p.uniform)
    if p.value is not None:
        vals.append(p.value)
    if p.normal is not None:
        vals.append(p.normal[0])
    for v in vals:
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ConfigError(f"perturb.{key}: {v!r} outside [{lo:g}, {hi:g}]")


def campaign_from_mapping(data: Mapping[str, Any], source: str = "") -> Campaign:
    """Validate a campaign mapping (the TOML layout); ConfigError names the field."""
    unknown = set(data) - {"campaign", "perturb"}
    if unknown:
        raise ConfigError(f"{', '.join(sorted(unknown))}: unknown table (campaign, perturb)")
    if not isinstance(data.get("campaign"), Mapping):
        raise ConfigError("campaign: missing table [campaign]")
    header = load_dataclass(CampaignHeader, data["campaign"], path="campaign")
    if not header.missions:
        raise ConfigError("campaign.missions: at least one mission")
    raw = data.get("perturb", {})
    if not isinstance(raw, Mapping):
        raise ConfigError("perturb: expected tables [perturb.<key>]")
    perturb = []
    for key, table in raw.items():
        if key not in KEYS:
            raise ConfigError(f"perturb.{key}: unknown (one of {', '.join(KEYS)})")
        if not isinstance(table, Mapping):
            raise ConfigError(f"perturb.{key}: expected a table")
        try:
            p = load_dataclass(Perturbation, table, path=f"perturb.{key}")
        except ConfigError as exc:
            msg = str(exc)
            raise ConfigError(msg if msg.startswith("perturb.") else f"perturb.{key}: {msg}"
                              ) from None
        _check_range(key, p)
        perturb.append((key, p))
    c = Campaign(header, tuple(perturb), source)
    if c.n_flights > MAX_FLIGHTS:
        raise ConfigError(f"campaign: {c.n_flights} flights (at most {MAX_FLIGHTS})")
    return c


def load_campaign(path: str | Path) -> Campaign:
    return campaign_from_mapping(read_toml(path), str(path))
