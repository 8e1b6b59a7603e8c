"""The hover-thrust Kalman filter (PX4's zero-order hover thrust EKF) on synthetic flights."""

from __future__ import annotations

import numpy as np
import pytest

from quadinv_mav.estimation.hover_thrust import G, initial_state, update

DT = 0.02  # HIGHRES_IMU at 50 Hz


def _fly(h_true: float, prior: float, seconds: float, seed: int = 1,
         noise: float = 0.5) -> list[float]:
    rng = np.random.default_rng(seed)
    s = initial_state(prior)
    out = []
    for k in range(int(seconds / DT)):
        thrust = h_true * (1.0 + 0.05 * np.sin(0.8 * k * DT))  # a hovering loop's wander
        f = G * thrust / h_true + rng.normal(0.0, noise)
        s = update(s, DT, thrust, f)
        out.append(s.hover_thrust)
    return out


@pytest.mark.parametrize("prior", [0.39, 0.59])  # 20 % off either way
def test_a_wrong_prior_converges_to_the_true_hover_thrust_in_seconds(prior: float) -> None:
    est = _fly(0.49, prior, 20.0)
    # measured (2026-12-18): within 1 % (and staying) after 0.74 s from 0.39, 0.60 s from 0.59
    assert abs(est[int(5.0 / DT)] - 0.49) < 0.01 * 0.49
    assert abs(np.mean(est[-100:]) - 0.49) < 0.003


def test_outliers_are_gated_out() -> None:
    s = initial_state(0.49)
    for _ in range(500):
        s = update(s, DT, 0.49, G)
    before = s.hover_thrust
    s = update(s, DT, 0.49, G + 60.0)  # one wild sample (an impact, a corrupt frame)
    assert not s.accepted and s.hover_thrust == before


def _converged() -> object:
    s = initial_state(0.49)
    for _ in range(1000):  # 20 s: converged, small variance
        s = update(s, DT, 0.49, G)
    return s


def test_a_moderate_change_is_followed_at_the_process_noise_rate() -> None:
    s = _converged()
    for _ in range(3000):  # 60 s after a payload: hover thrust 0.6 (f = g 0.49 / 0.6)
        s = update(s, DT, 0.49, G * 0.49 / 0.6)  # type: ignore[arg-type]
    # inside the gate: fused, at HTE_HT_NOISE's pace (measured 2026-12-18: 0.592 after 60 s)
    assert s.hover_thrust == pytest.approx(0.6, abs=0.015)  # type: ignore[attr-defined]


def test_a_large_change_outside_the_gate_bumps_the_variance_and_is_followed_fast() -> None:
    s = _converged()
    est = []
    for _ in range(1500):  # 30 s after a large change: hover thrust 0.8
        s = update(s, DT, 0.49, G * 0.49 / 0.8)  # type: ignore[arg-type]
        est.append(s.hover_thrust)  # type: ignore[attr-defined]
    # measured (2026-12-18): 0.671 after 4 s (bumped), 0.785 after 30 s
    assert est[int(4.0 / DT)] > 0.645  # more than half way in 4 s
    assert est[-1] == pytest.approx(0.8, abs=0.02)


def test_bad_samples_change_nothing() -> None:
    s = initial_state(0.49)
    for bad in ((DT, float("nan"), G), (DT, 0.5, float("inf")), (0.0, 0.5, G), (DT, 0.0, G)):
        assert update(s, *bad) == s
