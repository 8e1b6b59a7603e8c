"""Linear drag from the accelerometer: with the rotors' thrust along body z, the specific force
along body x and y is the aerodynamic force alone, ``f_xy = -(k / m) v_xy`` in body axes (plus
a constant accelerometer bias, fitted with it). Needs HIGHRES_IMU (tlog) or sensor_combined
(ulog), the velocity and the attitude. Wind adds to the air velocity: the fit gives the drag
against the ground velocity, which equals the true drag in still air only.
"""

from __future__ import annotations

import math

import numpy as np

from quadinv_mav.identify.series import Estimate, airborne, grid, least_squares, resample
from quadinv_mav.logs.telemetry import Telemetry

DT_S = 0.02
"""Grid step (s): HIGHRES_IMU streams at 50 Hz by default."""
CORR_S = 0.5
"""Correlation time (s) assumed for the standard errors (vibration, gusts, the loop's wander)."""


def body_velocity(eul: np.ndarray, v_ned: np.ndarray) -> np.ndarray:
    """NED velocity -> body FRD (ZYX roll, pitch, yaw in ``eul``), (N, 3): R^T v."""
    r, p, y = eul[:, 0], eul[:, 1], eul[:, 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    vn, ve, vd = v_ned[:, 0], v_ned[:, 1], v_ned[:, 2]
    vx = cp * cy * vn + cp * sy * ve - sp * vd
    vy = (sr * sp * cy - cr * sy) * vn + (sr * sp * sy + cr * cy) * ve + sr * cp * vd
    vz = (cr * sp * cy + sr * sy) * vn + (cr * sp * sy - sr * cy) * ve + cr * cp * vd
    return np.column_stack([vx, vy, vz])


def identify_drag(tel: Telemetry, min_speed_m_s: float = 1.0) -> Estimate | None:
    """Drag per unit mass k / m (1/s) over x and y together, or None without the channels or
    without flight faster than ``min_speed_m_s``."""
    if tel.accel_frd_m_s2 is None or tel.vel_ned_m_s is None or tel.euler_rad is None:
        return None
    t = grid([tel.accel_frd_m_s2, tel.vel_ned_m_s, tel.euler_rad], DT_S)
    if not len(t):
        return None
    mask = airborne(tel, t)
    vb = body_velocity(resample(tel.euler_rad, t), resample(tel.vel_ned_m_s, t))[:, :2]
    f = resample(tel.accel_frd_m_s2, t)[:, :2]
    mask &= np.all(np.isfinite(vb), axis=1) & np.all(np.isfinite(f), axis=1)
    vb, f = vb[mask], f[mask]
    n = len(vb)
    if n < 50 or float(np.max(np.hypot(vb[:, 0], vb[:, 1]))) < min_speed_m_s:
        return None
    # one drag, two biases: [v_x 1 0; v_y 0 1] (c, b_x, b_y) = f
    a = np.zeros((2 * n, 3))
    a[:n, 0], a[n:, 0] = -vb[:, 0], -vb[:, 1]
    a[:n, 1], a[n:, 2] = 1.0, 1.0
    x, se, _ = least_squares(a, np.concatenate([f[:, 0], f[:, 1]]))
    n_eff = max(n * DT_S / CORR_S, 1.0)
    return Estimate(float(x[0]), float(se[0]) * math.sqrt(n / n_eff), n,
                    f"{n} airborne samples, peak speed "
                    f"{float(np.max(np.hypot(vb[:, 0], vb[:, 1]))):.1f} m/s")
