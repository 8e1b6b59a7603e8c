"""The normalized thrust that holds the vehicle in hover, estimated in flight.

PX4's ``mc_hover_thrust_estimator`` (``src/modules/mc_hover_thrust_estimator/
zero_order_hover_thrust_ekf.cpp``, ``ZeroOrderHoverThrustEkf``): a one-state Kalman filter whose
state h is constant (process noise only), measured through the vertical acceleration
``a = g T / h - g`` for the commanded normalized thrust T. The innovation is gated
(``HTE_ACC_GATE``); a persistent one-sided rejection (a low-passed signed test ratio above
0.2) bumps the state variance so that a sudden change (a payload dropped) is followed; the
measurement noise is learnt from the residuals. Differences from PX4: the measurement here is
the specific force along body -z (HIGHRES_IMU), ``f = g T / h``, which needs no attitude (PX4
uses the EKF's vertical acceleration divided by the tilt); and the caller freezes it (no
``fuse``) on the ground and in fast vertical flight, as PX4 does with ``HTE_VZ_THR``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

G = 9.80665


@dataclass(frozen=True)
class HoverThrustParams:
    """PX4's HTE_* defaults (module parameters of mc_hover_thrust_estimator)."""

    process_noise: float = 0.0036
    """HTE_HT_NOISE: hover thrust process noise (1/s)."""
    acc_gate: float = 3.0
    """HTE_ACC_GATE: innovation gate (standard deviations)."""
    initial_std: float = 0.1
    """HTE_HT_ERR_INIT: initial hover thrust uncertainty."""
    vz_threshold_m_s: float = 2.0
    """HTE_VZ_THR: no fusion faster than this vertically."""
    lpf_tau_s: float = 1.0
    noise_learning_tau_s: float = 2.0
    min_hover: float = 0.1
    max_hover: float = 0.9


@dataclass(frozen=True)
class HoverThrustState:
    hover_thrust: float
    variance: float
    acc_var: float
    residual_lpf: float
    test_ratio_lpf: float
    accepted: bool = True
    """Whether the last sample was fused (not gated out)."""

    @property
    def std(self) -> float:
        return math.sqrt(self.variance)


def initial_state(prior_hover_thrust: float, p: HoverThrustParams = HoverThrustParams()
                  ) -> HoverThrustState:
    h = min(max(prior_hover_thrust, p.min_hover), p.max_hover)
    return HoverThrustState(h, p.initial_std ** 2, 5.0, 0.0, 0.0)


def update(s: HoverThrustState, dt_s: float, thrust_norm: float, specific_force_up_m_s2: float,
           p: HoverThrustParams = HoverThrustParams()) -> HoverThrustState:
    """One predict + fuse step: ``thrust_norm`` commanded (0..1), the measured specific force
    along body -z (m/s^2, about g in hover)."""
    if not (dt_s > 0.0 and math.isfinite(thrust_norm) and math.isfinite(specific_force_up_m_s2)
            and thrust_norm > 0.0):
        return s
    var = s.variance + p.process_noise ** 2 * dt_s * dt_s
    h = s.hover_thrust
    predicted = G * thrust_norm / h
    innov = specific_force_up_m_s2 - predicted
    H = -G * thrust_norm / (h * h)
    innov_var = max(H * var * H + s.acc_var, s.acc_var)
    ratio = innov * innov / (p.acc_gate * p.acc_gate * innov_var)
    accepted = ratio < 1.0
    residual = innov
    if accepted:
        k = var * H / innov_var
        h = min(max(h + k * innov, p.min_hover), p.max_hover)
        var = min(max((1.0 - k * H) * var, 1e-10), 1.0)
        residual = specific_force_up_m_s2 - G * thrust_norm / h
    elif abs(s.test_ratio_lpf) > 0.2:
        var += 1e3 * p.process_noise ** 2 * dt_s  # a large offset: follow it again
    a = dt_s / (p.lpf_tau_s + dt_s)
    res_lpf = (1.0 - a) * s.residual_lpf + a * residual
    signed = math.copysign(min(ratio, 1.0), innov)
    ratio_lpf = (1.0 - a) * s.test_ratio_lpf + a * signed
    b = dt_s / (p.noise_learning_tau_s + dt_s)
    r = residual - res_lpf
    acc_var = min(max((1.0 - b) * s.acc_var + b * (r * r + H * var * H), 1.0), 400.0)
    return HoverThrustState(h, var, acc_var, res_lpf, ratio_lpf, accepted)
