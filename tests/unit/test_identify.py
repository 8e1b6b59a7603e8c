"""Identification on synthetic data with known answers (no log files, no emulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadinv_mav.identify.drag import identify_drag
from quadinv_mav.identify.rate_loop import identify_rate_loop
from quadinv_mav.identify.thrust import identify_thrust
from quadinv_mav.logs.telemetry import Telemetry

DT = 0.004


def _telemetry(n: int, **channels: np.ndarray) -> Telemetry:
    t = np.arange(n) * DT
    tel = Telemetry(source="synthetic", vehicle="synthetic",
                    armed=(t, np.ones((n, 1))),
                    pos_ned_m=(t, np.column_stack([np.zeros(n), np.zeros(n),
                                                   np.where(t > 0.1, -5.0, 0.0)])))
    for name, v in channels.items():
        setattr(tel, name, (t, v if v.ndim == 2 else v[:, None]))
    return tel


def test_rate_loop_bandwidth_and_dead_time_of_a_first_order_loop_are_recovered() -> None:
    rng = np.random.default_rng(1)
    n = 7500  # 30 s at 250 Hz
    # a command that steps every 0.3-1 s, as a controller's would wander
    u = np.zeros((n, 3))
    k = 0
    while k < n:
        m = int(rng.integers(75, 250))
        u[k:k + m] = rng.normal(0.0, 0.5, 3)
        k += m
    b_true, d_true = np.array([12.0, 20.0, 4.0]), np.array([5, 3, 0])  # rad/s, steps
    w = np.zeros((n, 3))
    g = 1.0 - np.exp(-b_true * DT)
    for i in range(1, n):
        j = np.maximum(i - 1 - d_true, 0)
        w[i] = w[i - 1] + g * (u[j, [0, 1, 2]] - w[i - 1])
    tel = _telemetry(n, sent_rates_frd_rad_s=u, omega_frd_rad_s=w)
    got = identify_rate_loop(tel)
    assert got is not None
    for i, axis in enumerate(("roll", "pitch", "yaw")):
        assert got[axis].bandwidth_rad_s.value == pytest.approx(b_true[i], rel=0.03)
        assert got[axis].delay_s.value == pytest.approx(d_true[i] * DT, abs=DT / 2)


def test_hover_thrust_and_thrust_curve_are_recovered_from_the_specific_force() -> None:
    rng = np.random.default_rng(2)
    n = 20000
    cmd = 0.5 + 0.15 * np.sin(np.arange(n) * DT * 0.7) + rng.normal(0.0, 0.005, n)
    k1, k2 = 12.0, 16.0  # thrust per unit mass: 12 T + 16 T^2
    f = k1 * cmd + k2 * cmd * cmd + rng.normal(0.0, 0.3, n)
    tel = _telemetry(n, sent_thrust=cmd,
                     accel_frd_m_s2=np.column_stack([np.zeros(n), np.zeros(n), -f]))
    tel.sent_thrust = (tel.sent_thrust[0] - 0.05, tel.sent_thrust[1])  # the motor lag assumed
    got = identify_thrust(tel)
    assert got is not None
    hover, fac, full = got
    h_true = (-k1 + math.sqrt(k1 * k1 + 4.0 * k2 * 9.80665)) / (2.0 * k2)
    assert hover.value == pytest.approx(h_true, abs=0.003)
    assert fac.value == pytest.approx(k2 / (k1 + k2), abs=0.02)
    assert full.value == pytest.approx(k1 + k2, rel=0.01)


def test_linear_drag_is_recovered_from_the_body_specific_force() -> None:
    rng = np.random.default_rng(3)
    n = 10000
    t = np.arange(n) * DT
    v = np.column_stack([3.0 * np.sin(0.5 * t), 2.0 * np.cos(0.3 * t), np.zeros(n)])
    c = 0.8  # drag per unit mass, 1/s
    acc = np.column_stack([-c * v[:, 0] + 0.05, -c * v[:, 1] - 0.02, -9.81 * np.ones(n)])
    acc[:, :2] += rng.normal(0.0, 0.2, (n, 2))
    tel = _telemetry(n, vel_ned_m_s=v, accel_frd_m_s2=acc, euler_rad=np.zeros((n, 3)))
    got = identify_drag(tel)
    assert got is not None and got.value == pytest.approx(c, rel=0.01)


def test_nothing_is_identified_from_a_vehicle_on_the_ground() -> None:
    n = 5000
    tel = _telemetry(n, sent_thrust=np.full(n, 0.05),
                     accel_frd_m_s2=np.tile([0.0, 0.0, -9.81], (n, 1)))
    tel.pos_ned_m = (tel.pos_ned_m[0], np.zeros((n, 3)))  # never left the ground
    assert identify_thrust(tel) is None
