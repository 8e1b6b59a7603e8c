"""The recorded state rebuilt on a fixed-rate grid, in the controller's frames.

``state_timeline(tel, rate_hz) -> StateTimeline``: chooses a window (the longest armed span if
the vehicle was armed, else the whole overlap of position and attitude data; split at data gaps
over ``max_gap_s``, the longest piece kept), interpolates position/velocity (NED) and attitude
(roll/pitch/yaw unwrapped) and body rates linearly onto ``t_s = t0 + k / rate_hz``, then converts
through quadinv_mav/frames.py to NWU positions/velocities and the paper's angles and rates.

``recorded_reference(tl, smooth_s)``: the recorded trajectory as a flat-output reference:
Savitzky-Golay smoothing (polynomial order 5) of NWU position giving derivatives 0-4, and of the
paper's psi giving psi, psi_dot, psi_ddot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadinv_mav import frames
from quadinv_mav.errors import QuadinvError
from quadinv_mav.logs.telemetry import Channel, Telemetry


class TimelineError(QuadinvError):
    """The log has no usable position + attitude data for a state timeline."""


@dataclass(frozen=True)
class StateTimeline:
    """Arrays of shape (N,) / (N, 3) on a uniform grid."""

    t_s: np.ndarray
    pos_nwu_m: np.ndarray
    vel_nwu_m_s: np.ndarray
    eta_rad: np.ndarray
    """The paper's angles (phi, theta, psi), psi unwrapped."""
    eta_dot_rad_s: np.ndarray
    euler_rad: np.ndarray
    """PX4 roll, pitch, yaw (yaw unwrapped), for comparison with autopilot targets."""
    omega_frd_rad_s: np.ndarray
    rate_hz: float
    window: str


def _spans(t: np.ndarray, max_gap_s: float) -> list[tuple[float, float]]:
    if len(t) < 2:
        return []
    cut = np.nonzero(np.diff(t) > max_gap_s)[0]
    starts = np.concatenate(([0], cut + 1))
    ends = np.concatenate((cut, [len(t) - 1]))
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends, strict=True) if b > a]


def _intersect(a: list[tuple[float, float]], b: list[tuple[float, float]]
               ) -> list[tuple[float, float]]:
    out = []
    for a0, a1 in a:
        for b0, b1 in b:
            lo, hi = max(a0, b0), min(a1, b1)
            if hi > lo:
                out.append((lo, hi))
    return out


def armed_spans(tel: Telemetry) -> list[tuple[float, float]]:
    if tel.armed is None:
        return []
    t, v = tel.armed[0], tel.armed[1][:, 0] > 0.5
    spans, start = [], None
    for ti, on in zip(t, v, strict=True):
        if on and start is None:
            start = ti
        elif not on and start is not None:
            spans.append((float(start), float(ti)))
            start = None
    if start is not None:
        spans.append((float(start), float(t[-1])))
    return spans


def interp(ch: Channel, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of every column of ``ch`` at ``t`` (held at the ends)."""
    ts, v = ch
    return np.column_stack([np.interp(t, ts, v[:, i]) for i in range(v.shape[1])])


def state_timeline(tel: Telemetry, rate_hz: float = 50.0, *, max_gap_s: float = 3.0,
                   window: tuple[float, float] | None = None) -> StateTimeline:
    if not tel.has_state():
        raise TimelineError(f"{tel.source}: needs position, velocity, attitude and body rates "
                            "(LOCAL_POSITION_NED or GLOBAL_POSITION_INT, and ATTITUDE or "
                            "ATTITUDE_QUATERNION); this log lacks some")
    assert tel.pos_ned_m and tel.vel_ned_m_s and tel.euler_rad and tel.omega_frd_rad_s
    data = _intersect(_spans(tel.pos_ned_m[0], max_gap_s), _spans(tel.euler_rad[0], max_gap_s))
    data = _intersect(data, _spans(tel.omega_frd_rad_s[0], max_gap_s))
    label = "position+attitude data"
    if window is not None:
        data, label = _intersect(data, [window]), f"window {window[0]:.1f}-{window[1]:.1f} s"
    else:
        armed = _intersect(data, armed_spans(tel))
        if armed and max(b - a for a, b in armed) > 5.0:
            data, label = armed, "longest armed span"
    if not data:
        raise TimelineError(f"{tel.source}: position and attitude never overlap without gaps "
                            f"over {max_gap_s} s")
    t0, t1 = max(data, key=lambda s: s[1] - s[0])
    n = math.floor((t1 - t0) * rate_hz) + 1
    if n < 10:
        raise TimelineError(f"{tel.source}: only {t1 - t0:.2f} s of usable state data")
    t = t0 + np.arange(n) / rate_hz
    pos = interp(tel.pos_ned_m, t)
    vel = interp(tel.vel_ned_m_s, t)
    e_t, e_v = tel.euler_rad
    eul = interp((e_t, np.unwrap(e_v, axis=0)), t)
    om = interp(tel.omega_frd_rad_s, t)
    pos_nwu = np.array([frames.ned_to_nwu(tuple(p)) for p in pos])
    vel_nwu = np.array([frames.ned_to_nwu(tuple(v)) for v in vel])
    eta = np.empty((n, 3))
    eta_dot = np.empty((n, 3))
    for k in range(n):
        q = frames.euler_zyx_to_q_ned_frd(eul[k, 0], eul[k, 1], eul[k, 2])
        phi, th, psi = frames.q_ned_frd_to_paper_angles(q)
        eta[k] = (phi, th, psi)
        eta_dot[k] = frames.omega_frd_to_paper_rates(phi, th, psi, tuple(om[k]))
    eta[:, 2] = np.unwrap(eta[:, 2])
    return StateTimeline(t, pos_nwu, vel_nwu, eta, eta_dot, eul, om, rate_hz,
                         f"{label}: {t0:.1f}-{t1:.1f} s")


@dataclass(frozen=True)
class RecordedReference:
    """Smoothed recorded trajectory; arrays (N, 3) except psi (N,)."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    jerk: np.ndarray
    snap: np.ndarray
    psi: np.ndarray
    psi_dot: np.ndarray
    psi_ddot: np.ndarray


def recorded_reference(tl: StateTimeline, smooth_s: float = 2.0) -> RecordedReference:
    from scipy.signal import savgol_filter

    n = len(tl.t_s)
    w = max(7, round(smooth_s * tl.rate_hz) | 1)
    if w > n:
        w = n if n % 2 else n - 1
    order = min(5, w - 1)
    dt = 1.0 / tl.rate_hz

    def d(x: np.ndarray, k: int) -> np.ndarray:
        if k > order:
            return np.zeros_like(x)
        return savgol_filter(x, w, order, deriv=k, delta=dt, axis=0, mode="interp")

    p = tl.pos_nwu_m
    psi = tl.eta_rad[:, 2]
    return RecordedReference(d(p, 0), d(p, 1), d(p, 2), d(p, 3), d(p, 4),
                             d(psi, 0), d(psi, 1), d(psi, 2))
