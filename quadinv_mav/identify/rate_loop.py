"""The autopilot's body-rate loop per axis as a first-order lag with dead time: from the
commanded body rates (SET_ATTITUDE_TARGET a client sent, ATTITUDE_TARGET, or the ulog's
``vehicle_rates_setpoint``) and the measured ones (ATTITUDE / ``vehicle_angular_velocity``).

On a uniform grid of step dt the model is ``w[k+1] = w[k] + g (u[k - d] - w[k])`` with
``g = 1 - exp(-b dt)``: bandwidth b (rad/s, time constant 1 / b) and dead time d. It is fitted
by its simulation error, not its one-step prediction: over windows of ``WINDOW_S`` each started
at the measured rate, the model driven by the command must reproduce the measured rate (a
one-step fit weights the fast part of the response and overstates b for a loop that is not
quite first order, as PX4's PID with motor lag is). Grid search over d, then b on a log grid
refined around the best.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadinv_mav.identify.series import Estimate, airborne, grid, resample
from quadinv_mav.logs.telemetry import Telemetry

AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class RateLoopAxis:
    bandwidth_rad_s: Estimate
    delay_s: Estimate


def _command(tel: Telemetry) -> tuple[np.ndarray, np.ndarray] | None:
    return tel.sent_rates_frd_rad_s or tel.att_target_rates_frd_rad_s


WINDOW_S = 0.5
"""Length of the simulated windows (s)."""


def _window_sse(u: np.ndarray, w: np.ndarray, starts: np.ndarray, n: int, g: float, d: int
                ) -> float:
    """Sum of squared simulation errors of the model over windows of ``n`` steps."""
    sim = w[starts].copy()
    sse = 0.0
    for j in range(n):
        sim = sim + g * (u[starts + j - d] - sim)
        e = sim - w[starts + j + 1]
        sse += float(e @ e)
    return sse


def _fit_axis(u: np.ndarray, w: np.ndarray, starts: np.ndarray, n: int, dt: float, max_d: int
              ) -> tuple[float, float, int]:
    """(bandwidth rad/s, its uncertainty, dead time in steps) of one axis: per dead time a
    coarse log grid of b then a golden-section search, the best of all; the uncertainty is
    the spread of the bandwidths whose error is within 5 % of the best."""

    def sse_of(b: float, d: int) -> float:
        return _window_sse(u, w, starts, n, 1.0 - math.exp(-b * dt), d)

    best: tuple[float, float, int] | None = None
    coarse = np.geomspace(0.3, 300.0, 24)
    for d in range(max_d + 1):
        errs = [sse_of(float(b), d) for b in coarse]
        j = int(np.argmin(errs))
        lo, hi = math.log(coarse[max(j - 1, 0)]), math.log(coarse[min(j + 1, len(coarse) - 1)])
        for _ in range(16):  # golden section on log b inside the coarse bracket
            m1, m2 = hi - 0.618 * (hi - lo), lo + 0.618 * (hi - lo)
            if sse_of(math.exp(m1), d) < sse_of(math.exp(m2), d):
                hi = m2
            else:
                lo = m1
        b_d = math.exp(0.5 * (lo + hi))
        e_d = sse_of(b_d, d)
        if best is None or e_d < best[0]:
            best = (e_d, b_d, d)
    assert best is not None
    _, b, d = best
    fine = np.geomspace(b / 1.2, b * 1.2, 25)
    sses = np.array([sse_of(float(x), d) for x in fine])
    near = fine[sses <= sses.min() * 1.05]
    b_se = float(max(near.max() - b, b - near.min(), fine[1] - fine[0]))
    return b, b_se, d


def identify_rate_loop(tel: Telemetry, max_delay_s: float = 0.1, min_excitation_rad_s: float = 0.05
                       ) -> dict[str, RateLoopAxis] | None:
    """Per axis (roll, pitch, yaw) bandwidth and dead time, or None without the channels;
    an axis whose command hardly moves (std below ``min_excitation_rad_s``) is left out."""
    cmd, meas = _command(tel), tel.omega_frd_rad_s
    if cmd is None or meas is None or len(meas[0]) < 20:
        return None
    dt = max(float(np.median(np.diff(meas[0]))), 0.004)
    t = grid([cmd, meas], dt)
    if len(t) < 50:
        return None
    mask = airborne(tel, t)
    u_all = resample(cmd, t, hold=True)
    w_all = resample(meas, t)
    max_d = max(round(max_delay_s / dt), 0)
    n = max(round(WINDOW_S / dt), 5)
    # windows lying wholly in the air, after the longest dead time
    cand = np.arange(max_d, len(t) - n - 1, n)
    ok = np.array([bool(mask[s:s + n + 1].all()) for s in cand], dtype=bool)
    starts = cand[ok] if len(cand) else cand
    out: dict[str, RateLoopAxis] = {}
    if len(starts) < 5:
        return out
    samples = int(len(starts) * n)
    for i, axis in enumerate(AXES):
        u, w = u_all[:, i], w_all[:, i]
        idx = (starts[:, None] + np.arange(n)[None, :]).ravel()
        if float(np.std(u[idx])) < min_excitation_rad_s:
            continue
        b, b_se, d = _fit_axis(u, w, starts, n, dt, max_d)
        note = f"{samples} samples at {1 / dt:.0f} Hz in {len(starts)} windows"
        out[axis] = RateLoopAxis(Estimate(b, b_se, samples, note),
                                 Estimate(d * dt, dt / 2, samples, note))
    return out
