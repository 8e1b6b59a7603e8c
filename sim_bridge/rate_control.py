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
from typing import TYPE_CHECKING

from quadinv_mav import native

if TYPE_CHECKING:
    from sim_bridge.params import ParamStore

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
    def from_params(cls, prm: ParamStore) -> RateGains:
        g = prm.__getitem__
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
        self._k_cache: dict[float, float] = {}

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
        a = self._alpha
        if prev is not None and dt > 0.0:
            k = self._k_cache.get(dt)
            if k is None:
                fc = g.dgyro_cutoff_hz
                k = self._k_cache[dt] = 1.0 if fc <= 0.0 else 1.0 - math.exp(-2 * math.pi * fc * dt)
            inv = 1.0 / dt
            a[0] += ((rate_frd[0] - prev[0]) * inv - a[0]) * k
            a[1] += ((rate_frd[1] - prev[1]) * inv - a[1]) * k
            a[2] += ((rate_frd[2] - prev[2]) * inv - a[2]) * k
        self._prev_rate = rate_frd
        integ = self.integral
        gp, gd, gff = g.p, g.d, g.ff
        e0 = rate_sp_frd[0] - rate_frd[0]
        e1 = rate_sp_frd[1] - rate_frd[1]
        e2 = rate_sp_frd[2] - rate_frd[2]
        out = (gp[0] * e0 + integ[0] - gd[0] * a[0] + gff[0] * rate_sp_frd[0],
               gp[1] * e1 + integ[1] - gd[1] * a[1] + gff[1] * rate_sp_frd[1],
               gp[2] * e2 + integ[2] - gd[2] * a[2] + gff[2] * rate_sp_frd[2])
        if landed:
            return out  # PX4 keeps the integrator frozen while landed
        gi, lim = g.i, g.int_lim
        integ[0] = _integrate(integ[0], e0, gi[0], lim[0], dt, sat_pos[0], sat_neg[0])
        integ[1] = _integrate(integ[1], e1, gi[1], lim[1], dt, sat_pos[1], sat_neg[1])
        integ[2] = _integrate(integ[2], e2, gi[2], lim[2], dt, sat_pos[2], sat_neg[2])
        return out


def _integrate(v: float, e: float, ki: float, lim: float, dt: float, sat_pos: bool,
               sat_neg: bool) -> float:
    """One PX4 integrator update with anti-windup (see the module docstring)."""
    if (sat_pos and e > 0.0) or (sat_neg and e < 0.0):
        e = 0.0
    f = e / _I_FADE_RAD_S
    f = 1.0 - f * f
    v += (f if f > 0.0 else 0.0) * ki * e * dt
    return -lim if v < -lim else (lim if v > lim else v)


# The compiled twin (mypyc, built by setup.py from this very file) when it is present and
# current; this module's own definitions otherwise (quadinv_mav/native.py).
NATIVE = native.bind_twin(globals(), ("RateController", "RateGains"))
