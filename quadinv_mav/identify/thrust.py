"""Hover thrust and thrust curve from the commanded normalized thrust and the measured
specific force (or, without an IMU, the vertical acceleration and the tilt).

Model (PX4's THR_MDL_FAC convention): the collective thrust per unit mass is
``k1 T + k2 T^2`` for a normalized command T; then the hover thrust h solves
``k1 h + k2 h^2 = g`` and THR_MDL_FAC = k2 / (k1 + k2). The measurement is the specific force
along body -z (the accelerometer reads thrust and drag, not gravity), which needs no attitude;
without it, ``(g - dvz/dt) / (cos roll cos pitch)``. The motor lag is the reason the command is
taken ``lag_s`` earlier than the measurement.
"""

from __future__ import annotations

import math

import numpy as np

from quadinv_mav.identify.drag import CORR_S, DT_S, body_velocity
from quadinv_mav.identify.series import Estimate, airborne, grid, least_squares, resample
from quadinv_mav.logs.telemetry import Telemetry

G = 9.80665



def _thrust_channel(tel: Telemetry) -> tuple[np.ndarray, np.ndarray] | None:
    return tel.sent_thrust or tel.att_target_thrust


def thrust_samples(tel: Telemetry, lag_s: float = 0.05, drag_per_mass_1_s: float = 0.0
                   ) -> tuple[np.ndarray, np.ndarray, str] | None:
    """(commanded thrust T, thrust per unit mass m/s^2, source) on the airborne grid. With the
    drag per unit mass (identify_drag) the IMU's body-z drag, ``c v_z`` in body axes, is taken
    out: in fast, tilted flight it is a good part of the specific force."""
    th = _thrust_channel(tel)
    if th is None:
        return None
    if tel.accel_frd_m_s2 is not None:
        t = grid([th, tel.accel_frd_m_s2], DT_S)
        if not len(t):
            return None
        mask = airborne(tel, t)
        cmd = resample(th, t - lag_s, hold=True)[:, 0]
        f = -resample(tel.accel_frd_m_s2, t)[:, 2]
        src = "specific force (IMU)"
        if drag_per_mass_1_s > 0.0 and tel.vel_ned_m_s is not None and tel.euler_rad is not None:
            vb = body_velocity(resample(tel.euler_rad, t), resample(tel.vel_ned_m_s, t))
            f = f - drag_per_mass_1_s * vb[:, 2]
            src += f", less body-z drag {drag_per_mass_1_s:.3g}/s x v"
    elif tel.vel_ned_m_s is not None and tel.euler_rad is not None:
        t = grid([th, tel.vel_ned_m_s, tel.euler_rad], DT_S)
        if len(t) < 3:
            return None
        mask = airborne(tel, t)
        cmd = resample(th, t - lag_s, hold=True)[:, 0]
        vz = resample(tel.vel_ned_m_s, t)[:, 2]
        az = np.gradient(vz, t)
        eul = resample(tel.euler_rad, t)
        c = np.cos(eul[:, 0]) * np.cos(eul[:, 1])
        mask &= c > 0.8
        f = (G - az) / np.where(c > 0.5, c, 1.0)
        src = "vertical acceleration and tilt"
    else:
        return None
    keep = mask & np.isfinite(cmd) & np.isfinite(f) & (cmd > 0.05) & (cmd < 0.98)
    # no spool-up or hard manoeuvres: the motors' lag makes those samples disagree
    dcmd = np.abs(np.gradient(cmd, DT_S)) if len(cmd) > 2 else np.zeros(len(cmd))
    keep &= dcmd < 2.0
    return cmd[keep], f[keep], src


def identify_thrust(tel: Telemetry, drag_per_mass_1_s: float = 0.0
                    ) -> tuple[Estimate, Estimate, Estimate] | None:
    """(hover thrust, THR_MDL_FAC, thrust per unit mass at full command m/s^2) or None."""
    got = thrust_samples(tel, drag_per_mass_1_s=drag_per_mass_1_s)
    if got is None:
        return None
    cmd, f, src = got
    n = len(cmd)
    if n < 50:
        return None
    # the linear model first (PX4's own estimator's: a = g T / h - g); the curve only where the
    # commands spread enough and it fits clearly better
    (k_lin,), (s_lin,), res_lin = least_squares(cmd[:, None], f)
    k1, s1, k2, s2 = k_lin, s_lin, 0.0, math.inf
    if float(np.std(cmd)) > 0.05:
        (q1, q2), (e1, e2), res_q = least_squares(np.column_stack([cmd, cmd * cmd]), f)
        if res_q < 0.9 * res_lin and q1 > 0.0 and q2 > -q1 and q1 * q1 + 4.0 * q2 * G >= 0.0:
            k1, s1, k2, s2 = q1, e1, q2, e2
    if abs(k2) > 1e-9:
        h = (-k1 + math.sqrt(k1 * k1 + 4.0 * k2 * G)) / (2.0 * k2)
    else:
        h = G / k1 if k1 > 0 else math.nan
    # error of h by the spread of the hover samples' own ratio (robust to correlated k1, k2)
    near = np.abs(cmd - h) < 0.05
    ratio = G * cmd[near] / np.maximum(f[near], 1e-3)
    # the samples are correlated over about CORR_S: that many fewer independent ones
    n_eff = max(len(ratio) * DT_S / CORR_S, 1.0)
    h_se = float(np.std(ratio) / math.sqrt(n_eff)) if len(ratio) > 5 else math.inf
    fac = k2 / (k1 + k2) if k1 + k2 > 0 else math.nan
    fac_se = s2 / (k1 + k2) if math.isfinite(s2) and k1 + k2 > 0 else math.inf
    note = f"{n} airborne samples, {src}"
    return (Estimate(h, h_se, n, note), Estimate(fac, fac_se, n, note),
            Estimate(k1 + k2, math.hypot(s1, s2) if math.isfinite(s2) else s1, n, note))
