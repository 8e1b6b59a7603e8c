"""PX4's multicopter body-rate controller (``RateControl`` of mc_rate_control), scalar.

``torque = P e + I_int - D alpha_filt + FF rate_sp`` per FRD axis, with ``e = rate_sp - rate``,
``alpha_filt`` the low-passed angular acceleration (D on measurement, IMU_DGYRO_CUTOFF) and
P, I, D = MC_*RATE_K x MC_*RATE_P/I/D (FF is not scaled by K, as in PX4). Output: normalized
torque (see quadinv_mav/config/mixer.py for what 1.0 means). Anti-windup as in PX4: the
integrator does not grow towards a saturated side (flags from the mixer), its gain fades with
large errors (``1 - (e / 400 deg/s)^2``) and it is clipped to MC_*_INT_LIM.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]

_I_FADE_RAD_S = math.radians(400.0)


@dataclass(frozen=True)
class RateGains:
    p: Vec3
    i: Vec3
    d: Vec3
    ff: Vec3
    int_lim: Vec3
    dgyro_cutoff_hz: float

    @classmethod
    def from_params(cls, prm: object) -> RateGains:
        g = prm.__getitem__  # type: ignore[attr-defined]
        k = (g("MC_ROLLRATE_K"), g("MC_PITCHRATE_K"), g("MC_YAWRATE_K"))
        ax = ("ROLLRATE", "PITCHRATE", "YAWRATE")
        return cls(
            p=tuple(k[i] * g(f"MC_{a}_P") for i, a in enumerate(ax)),  # type: ignore[arg-type]
            i=tuple(k[i] * g(f"MC_{a}_I") for i, a in enumerate(ax)),  # type: ignore[arg-type]
            d=tuple(k[i] * g(f"MC_{a}_D") for i, a in enumerate(ax)),  # type: ignore[arg-type]
            ff=(g("MC_ROLLRATE_FF"), g("MC_PITCHRATE_FF"), g("MC_YAWRATE_FF")),
            int_lim=(g("MC_RR_INT_LIM"), g("MC_PR_INT_LIM"), g("MC_YR_INT_LIM")),
            dgyro_cutoff_hz=g("IMU_DGYRO_CUTOFF"),
        )


class RateController:
    """Stateful (integrator, D filter); ``update`` runs at the physics rate."""

    def __init__(self, gains: RateGains) -> None:
        self.gains = gains
        self.integral = [0.0, 0.0, 0.0]
        self._prev_rate: Vec3 | None = None
        self._alpha = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        self.integral = [0.0, 0.0, 0.0]
        self._prev_rate = None
        self._alpha = [0.0, 0.0, 0.0]

    def update(self, dt: float, rate_frd: Vec3, rate_sp_frd: Vec3,
               sat_pos: tuple[bool, bool, bool], sat_neg: tuple[bool, bool, bool],
               landed: bool) -> Vec3:
        """Normalized torque (roll, pitch, yaw) for body rates and setpoints in rad/s (FRD)."""
        g = self.gains
        prev = self._prev_rate
        fc = g.dgyro_cutoff_hz
        a = self._alpha
        if prev is not None and dt > 0.0:
            k = 1.0 if fc <= 0.0 else 1.0 - math.exp(-2.0 * math.pi * fc * dt)
            for i in range(3):
                a[i] += ((rate_frd[i] - prev[i]) / dt - a[i]) * k
        self._prev_rate = rate_frd
        out = [0.0, 0.0, 0.0]
        integ = self.integral
        for i in range(3):
            e = rate_sp_frd[i] - rate_frd[i]
            out[i] = g.p[i] * e + integ[i] - g.d[i] * a[i] + g.ff[i] * rate_sp_frd[i]
            if landed:
                continue  # PX4 keeps the integrator frozen while landed
            if sat_pos[i]:
                e = min(e, 0.0)
            if sat_neg[i]:
                e = max(e, 0.0)
            f = e / _I_FADE_RAD_S
            f = max(0.0, 1.0 - f * f)
            v = integ[i] + f * g.i[i] * e * dt
            lim = g.int_lim[i]
            integ[i] = -lim if v < -lim else (lim if v > lim else v)
        return (out[0], out[1], out[2])
