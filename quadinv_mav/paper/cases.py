"""The paper's cases (section 6): trajectories, initial states, disturbance, metrics.

Positions in the paper's frame are z-up = NWU here (paper (20, 5, 10) = NED (20, -5, -10)).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from quadinv_mav.config.spec import ConfigError
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.controller import DynamicInversionController
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.control.trajectory import Piece, Trajectory
from quadinv_mav.model.disturbance import disturbance
from quadinv_mav.model.quadrotor import PaperQuadrotor
from quadinv_mav.paper.simulate import SimResult, simulate


@dataclass(frozen=True)
class Case:
    number: int
    title: str
    start_nwu_m: tuple[float, float, float]
    goal_nwu_m: tuple[float, float, float]
    move_s: float
    disturbance: str | None


CASES: Mapping[int, Case] = MappingProxyType({
    1: Case(1, "Case 1: (0,0,0) -> (20,5,10) in 20 s", (0.0, 0.0, 0.0), (20.0, 5.0, 10.0),
            20.0, None),
    2: Case(2, "Case 2: (0,5,10) -> (20,5,10) in 20 s (x only: decoupling)", (0.0, 5.0, 10.0),
            (20.0, 5.0, 10.0), 20.0, None),
    3: Case(3, "Case 3: Case 1 + input disturbances sin(5t) N, 0.01 sin(5t) N m",
            (0.0, 0.0, 0.0), (20.0, 5.0, 10.0), 20.0, "paper_case3"),
})


def case_trajectory(case: Case, duration_s: float) -> Trajectory:
    pieces = [Piece("move", 0.0, case.move_s, case.start_nwu_m, case.goal_nwu_m, 0.0, 0.0)]
    if duration_s > case.move_s:
        pieces.append(Piece("hover", case.move_s, duration_s - case.move_s, case.goal_nwu_m,
                            case.goal_nwu_m, 0.0, 0.0))
    return Trajectory(pieces)


def run_case(number: int, *, rate_hz: float = 1000.0, duration_s: float = 25.0,
             gains: str | Path = "paper", vehicle: str | Path = "paper",
             keep_states: bool = False) -> SimResult:
    """Simulate one of the paper's cases with the paper vehicle and gains."""
    if number not in CASES:
        raise ConfigError(f"case: {number!r} is not one of 1, 2, 3")
    if not rate_hz >= 1000.0:
        raise ConfigError(f"rate_hz: {rate_hz} Hz; the paper's cases run at >= 1000 Hz")
    case = CASES[number]
    v = load_vehicle(vehicle_path(vehicle))
    gp = gains_path(gains)
    ctl = DynamicInversionController(v, load_gains(gp), load_limits(gp))
    model = PaperQuadrotor(v, disturbance(case.disturbance))
    s0 = (*case.start_nwu_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return simulate(ctl, model, case_trajectory(case, duration_s), s0, rate_hz=rate_hz,
                    duration_s=duration_s, keep_states=keep_states)


def metrics(number: int, r: SimResult) -> dict[str, Any]:
    """The error table of a run (the keys of `quadinv-mav paper --json`)."""
    err = r.pos_nwu_m - r.ref_pos_nwu_m
    att_err = r.eta_rad[:, :2] - r.eta_d_rad[:, :2]

    def lst(a: np.ndarray) -> list[float]:
        return [float(v) for v in a]

    return {
        "case": number,
        "rms_pos_err_m": lst(np.sqrt(np.mean(err**2, axis=0))),
        "max_pos_err_m": lst(np.max(np.abs(err), axis=0)),
        "max_att_err_rad": lst(np.max(np.abs(att_err), axis=0)),
        "max_abs_u_n": float(np.max(np.abs(r.thrust_n))),
        "max_abs_tau_nm": lst(np.max(np.abs(r.tau_nm), axis=0)),
        "max_abs_phi_rad": float(np.max(np.abs(r.eta_rad[:, 0]))),
        "max_abs_tau_phi_nm": float(np.max(np.abs(r.tau_nm[:, 0]))),
        "max_abs_theta_rad": float(np.max(np.abs(r.eta_rad[:, 1]))),
        "final_pos_err_m": lst(np.abs(err[-1])),
        "max_abs_omega_rad_s": float(np.max(np.abs(r.omega_rad_s))),
        "duration_s": float(r.t_s[-1]),
        "rate_hz": float(round(1.0 / (r.t_s[1] - r.t_s[0]))) if len(r.t_s) > 1 else math.nan,
    }
