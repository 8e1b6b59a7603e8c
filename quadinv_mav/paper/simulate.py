"""Closed-loop simulation of the controller on the paper's model (fixed-step RK4, ZOH command)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadinv_mav.config.spec import ConfigError
from quadinv_mav.control.controller import DynamicInversionController
from quadinv_mav.control.trajectory import Trajectory
from quadinv_mav.control.types import State
from quadinv_mav.model.quadrotor import PaperQuadrotor, State12


@dataclass(frozen=True)
class SimResult:
    """Time series, one row per control step (NWU, the paper's angles, SI units)."""

    t_s: np.ndarray
    pos_nwu_m: np.ndarray  # (n, 3)
    ref_pos_nwu_m: np.ndarray
    vel_nwu_m_s: np.ndarray
    ref_vel_nwu_m_s: np.ndarray
    eta_rad: np.ndarray  # (n, 3)
    eta_d_rad: np.ndarray
    eta_dot_rad_s: np.ndarray
    thrust_n: np.ndarray  # (n,)
    tau_nm: np.ndarray  # (n, 3)
    omega_rad_s: np.ndarray
    states: tuple[State, ...] = ()


def state_of(s: State12) -> State:
    return State((s[0], s[1], s[2]), (s[3], s[4], s[5]), (s[6], s[7], s[8]), (s[9], s[10], s[11]))


def simulate(controller: DynamicInversionController, model: PaperQuadrotor,
             trajectory: Trajectory, s0: State12, *, rate_hz: float = 1000.0,
             duration_s: float = 25.0, keep_states: bool = False) -> SimResult:
    """Fly ``trajectory`` from ``s0``: controller at ``rate_hz``, one RK4 step per control step."""
    if not 1.0 <= rate_hz <= 1e5:
        raise ConfigError(f"rate_hz: {rate_hz!r} must be in [1, 100000] Hz")
    if not 0.0 < duration_s <= 3600.0:
        raise ConfigError(f"duration_s: {duration_s!r} must be in (0, 3600] s")
    n = round(duration_s * rate_hz) + 1
    if n > 10_000_000:
        raise ConfigError(f"duration_s: {duration_s} s at {rate_hz} Hz is more than 1e7 steps")
    h = 1.0 / rate_hz
    rows = np.empty((n, 28))
    states = []
    s = tuple(float(v) for v in s0)
    controller.reset()
    for i in range(n):
        t = i * h
        st = state_of(s)
        ref = trajectory.reference_at(t)
        out = controller.update(t, st, ref)
        if keep_states:
            states.append(st)
        rows[i, 0] = t
        rows[i, 1:7] = s[0:6]
        rows[i, 7:10] = ref.pos_nwu_m
        rows[i, 10:13] = ref.vel_nwu_m_s
        rows[i, 13:19] = s[6:12]
        rows[i, 19:22] = out.eta_d_rad
        rows[i, 22] = out.thrust_n
        rows[i, 23:26] = out.tau_nm
        rows[i, 26] = out.rotor_speed_sum_rad_s
        model.set_command(out.thrust_n, out.tau_nm, h)
        if i < n - 1:
            s = model.rk4_step(t, s, h)
    return SimResult(
        t_s=rows[:, 0], pos_nwu_m=rows[:, 1:4], vel_nwu_m_s=rows[:, 4:7],
        ref_pos_nwu_m=rows[:, 7:10], ref_vel_nwu_m_s=rows[:, 10:13], eta_rad=rows[:, 13:16],
        eta_dot_rad_s=rows[:, 16:19], eta_d_rad=rows[:, 19:22], thrust_n=rows[:, 22],
        tau_nm=rows[:, 23:26], omega_rad_s=rows[:, 26], states=tuple(states),
    )
