"""Log channels on one uniform time grid, restricted to the airborne part of the flight."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadinv_mav.logs.telemetry import Channel, Telemetry


@dataclass(frozen=True)
class Estimate:
    """One identified value with its standard error and the samples it rests on."""

    value: float
    std: float
    samples: int
    note: str = ""

    def ok(self, max_rel_std: float = 0.2) -> bool:
        return bool(np.isfinite(self.value) and np.isfinite(self.std) and self.samples > 0
                    and self.std <= max_rel_std * abs(self.value))


def resample(ch: Channel, t: np.ndarray, hold: bool = False) -> np.ndarray:
    """``ch`` at times ``t`` (N,) -> (N, k): linear interpolation, or the last sample before
    (``hold``: commands, which are steps)."""
    ts, v = ch
    if hold:
        # a sample stamped at (within rounding of) a grid time counts as before it
        idx = np.clip(np.searchsorted(ts, t + 1e-9, side="right") - 1, 0, len(ts) - 1)
        return v[idx]
    return np.column_stack([np.interp(t, ts, v[:, i]) for i in range(v.shape[1])])


def grid(chs: list[Channel], dt_s: float) -> np.ndarray:
    """A uniform grid over the span all of ``chs`` cover."""
    t0 = max(float(c[0][0]) for c in chs)
    t1 = min(float(c[0][-1]) for c in chs)
    if t1 - t0 < 10 * dt_s:
        return np.zeros(0)
    return np.arange(t0, t1, dt_s)


def airborne(tel: Telemetry, t: np.ndarray, min_height_m: float = 0.3) -> np.ndarray:
    """Mask of the grid times at which the vehicle is armed and at least ``min_height_m``
    above the lowest altitude of the log (a landed vehicle's thrust says nothing of hover)."""
    mask = np.ones(len(t), dtype=bool)
    if tel.armed is not None:
        mask &= resample(tel.armed, t, hold=True)[:, 0] > 0.5
    if tel.pos_ned_m is not None:
        z = tel.pos_ned_m[1][:, 2]
        ground = float(np.nanmax(z))
        mask &= resample(tel.pos_ned_m, t)[:, 2] < ground - min_height_m
    return mask


def least_squares(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Solve ``a x = b``: (x, standard errors of x, residual RMS)."""
    x, *_ = np.linalg.lstsq(a, b, rcond=None)
    r = b - a @ x
    n, k = a.shape
    dof = max(n - k, 1)
    s2 = float(r @ r) / dof
    try:
        cov = s2 * np.linalg.inv(a.T @ a)
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        se = np.full(k, np.inf)
    return x, se, float(np.sqrt(s2))
