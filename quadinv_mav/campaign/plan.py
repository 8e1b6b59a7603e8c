"""A campaign's flights: cells (missions x grid values) x flights per cell, each flight with
its own seed and drawn perturbations, all a pure function of the campaign file. A flight's
result therefore never depends on which worker flew it, or when."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from quadinv_mav.campaign.spec import KEYS, Campaign


@dataclass(frozen=True)
class FlightTask:
    index: int
    cell: int
    mission: str
    seed: int
    """The flight's own seed (the emulator's SIM_FI_SEED, 31 bits)."""
    params: tuple[tuple[str, float], ...]
    """Perturbation key -> value, in the file's order."""
    vehicle: str
    gains: str | None
    sim_vehicle: str
    output: str
    transport: str = "inprocess"
    """"inprocess" or "udp" (CampaignHeader.transport)."""


def flight_seed(campaign_seed: int, index: int) -> int:
    """Flight ``index``'s seed: SeedSequence([campaign seed, index]), 31 bits."""
    return int(np.random.SeedSequence([campaign_seed, index]).generate_state(1)[0] & 0x7FFFFFFF)


def plan(c: Campaign) -> list[FlightTask]:
    """Every flight of the campaign, in index order (cell-major)."""
    h = c.header
    axes = c.grid_axes
    values = list(itertools.product(*(g for _, g in axes)))
    cells = [(m, v) for m in h.missions for v in values]
    tasks = []
    for cell, (mission, combo) in enumerate(cells):
        grid_vals = dict(zip((k for k, _ in axes), combo, strict=True))
        for j in range(h.flights_per_cell):
            index = cell * h.flights_per_cell + j
            rng = np.random.default_rng(np.random.SeedSequence([h.seed, index, 1]))
            params: list[tuple[str, float]] = []
            for key, p in c.perturb:
                lo, hi = KEYS[key]
                if p.grid is not None:
                    v = float(grid_vals[key])
                elif p.uniform is not None:
                    v = float(rng.uniform(p.uniform[0], p.uniform[1]))
                elif p.normal is not None:
                    v = float(np.clip(rng.normal(p.normal[0], p.normal[1]), lo, hi))
                else:
                    assert p.value is not None
                    v = float(p.value)
                params.append((key, v))
            tasks.append(FlightTask(index, cell, mission, flight_seed(h.seed, index),
                                    tuple(params), h.vehicle, h.gains,
                                    h.sim_vehicle or h.vehicle, h.output, h.transport))
    return tasks
