"""PX4-style mixing of normalized controls into motor outputs, and its physical effectiveness.

Shared by the emulator (``sim_bridge``, which mixes) and the offboard client (actuator output
mode and rate-mode normalisation). Built once per :class:`VehicleParams`; the hot methods are
scalar pure Python.

Conventions
-----------
* Controls ``(roll, pitch, yaw, thrust)``: roll, pitch, yaw are normalized body torques about
  the FRD axes in [-1, 1]; ``thrust`` is the normalized collective thrust in [0, 1] (upwards,
  i.e. along body -z).
* Motor outputs ``u_i`` in [0, 1], rotor i gives ``f_i = motor_max_thrust_n * g(u_i)`` with
  PX4's thrust curve ``g(u) = (1 - THR_MDL_FAC) u + THR_MDL_FAC u^2``. Mixing works in linear
  "thrust space" ``t_i = g(u_i)`` and converts to ``u_i`` last (PX4's THR_MDL_FAC
  linearisation), so the effectiveness below is linear in the controls.
* Motor order: ``x`` is PX4 quadx (1 front-right CCW, 2 rear-left CCW, 3 front-left CW,
  4 rear-right CW); ``plus`` is the paper's eq 10 (rotors 1..4 at FRD (0,-l), (l,0), (0,l),
  (-l,0); 1 and 3 spin CCW seen from above: tau_yaw = c (f1 - f2 + f3 - f4)).

Normalisation (what 1.0 means), as PX4's ``ControlAllocationPseudoInverse`` does it: the mix
matrix is the pseudo-inverse of the rotor effectiveness, roll and pitch columns share one scale
``max(|col_roll|, |col_pitch|) / sqrt(n/2)``, yaw is scaled by its largest entry and thrust so
that collective 1.0 puts every rotor at full thrust. For the quadrotors here this gives

* roll or pitch 1.0 -> ``2 l T_max`` N m (both layouts; ``l`` arm length, ``T_max`` one rotor's
  maximum thrust): sih_quadx 2.83 N m (l = 0.283 m), paper vehicle 20 N m;
* yaw 1.0 -> ``4 c T_max`` N m (sih_quadx 0.4 N m, paper 2.0 N m);
* thrust 1.0 -> ``4 T_max`` N (sih_quadx 20 N, paper 40 N).

Use :meth:`Mixer.effectiveness` for these numbers rather than the formulas.

Desaturation (PX4 ``ControlAllocationSequentialDesaturation``, airmode off): mix roll, pitch
and thrust; reduce thrust only (never raise it) to unsaturate; then reduce roll, then pitch if
still saturated; then add yaw and reduce yaw alone to unsaturate (allowing 15 % headroom above
full output, as PX4 does), and finally reduce thrust again; clip to [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from quadinv_mav.config.spec import ConfigError
from quadinv_mav.config.vehicle import VehicleParams

Controls = tuple[float, float, float, float]
"""(roll, pitch, yaw, thrust): torques normalized [-1, 1] about FRD axes, thrust [0, 1]."""
Motors = tuple[float, float, float, float]

_MINIMUM_YAW_MARGIN = 0.15  # PX4: yaw may push outputs 15 % above max before desaturating


@dataclass(frozen=True)
class Effectiveness:
    """Physical effect of a unit normalized control: N m per unit roll/pitch/yaw, N per thrust."""

    roll_nm: float
    pitch_nm: float
    yaw_nm: float
    thrust_n: float


def invert4(m: list[list[float]]) -> list[list[float]]:
    """Inverse of a 4x4 matrix by Gauss-Jordan with partial pivoting (construction only)."""
    n = 4
    a = [row[:] + [1.0 if i == j else 0.0 for j in range(n)] for i, row in enumerate(m)]
    for col in range(n):
        piv = max(range(col, n), key=lambda r: abs(a[r][col]))
        if abs(a[piv][col]) < 1e-12:
            raise ConfigError("vehicle.layout: rotor geometry gives a singular allocation")
        a[col], a[piv] = a[piv], a[col]
        p = a[col][col]
        a[col] = [v / p for v in a[col]]
        for r in range(n):
            if r != col and a[r][col] != 0.0:
                f = a[r][col]
                a[r] = [v - f * w for v, w in zip(a[r], a[col], strict=True)]
    return [row[n:] for row in a]


class Mixer:
    """PX4-like control allocation for a 4-rotor vehicle (see the module docstring)."""

    def __init__(self, vehicle: VehicleParams) -> None:
        self.vehicle = vehicle
        t_max = vehicle.motor_max_thrust_n
        c = vehicle.yaw_moment_coeff_m
        pos = vehicle.rotor_positions_frd_m()
        # spin: +1 = CCW seen from above -> reaction torque +yaw (about FRD z, down)
        spin = (1.0, 1.0, -1.0, -1.0) if vehicle.layout == "x" else (1.0, -1.0, 1.0, -1.0)
        # Effectiveness B (rows roll, pitch, yaw torque N m; thrust N up) per unit thrust-space t_i.
        # Thrust along -z_frd at (x, y): torque = r x F = (-y f, x f, 0) with f = T_max t.
        b = [
            [-y * t_max for (_, y) in pos],
            [x * t_max for (x, _) in pos],
            [s * c * t_max for s in spin],
            [t_max] * 4,
        ]
        binv = invert4(b)  # 4 motors x 4 axes (the pseudo-inverse of a square B)
        cols = [[binv[i][j] for i in range(4)] for j in range(4)]
        half_n = 4 / 2.0
        rp = max(math.sqrt(sum(v * v for v in cols[0]) / half_n),
                 math.sqrt(sum(v * v for v in cols[1]) / half_n))
        yaw_s = max(cols[2])
        thr_s = sum(cols[3]) / 4.0  # PX4 scales thrust so that each rotor gets 1 at thrust 1
        scale = (rp, rp, yaw_s, thr_s)
        # mix[j][i]: thrust-space output of motor i per unit normalized control j
        self._mix: tuple[tuple[float, ...], ...] = tuple(
            tuple(_snap(v / scale[j]) for v in cols[j]) for j in range(4)
        )
        # B @ mix = diag(1 / scale): a unit normalized control gives 1 / scale_j physical units
        self._eff = (1.0 / rp, 1.0 / rp, 1.0 / yaw_s, 1.0 / thr_s)
        self.effectiveness = Effectiveness(*self._eff)
        self._fac = vehicle.thrust_model_factor
        self._t_max = t_max

    # --- allocation ------------------------------------------------------------------------

    @property
    def mix_matrix(self) -> tuple[tuple[float, ...], ...]:
        """Rows roll, pitch, yaw, thrust; column i = motor i's thrust-space output per unit."""
        return self._mix

    def mix(self, roll: float, pitch: float, yaw: float, thrust: float) -> Motors:
        """Motor outputs u_i in [0, 1] for normalized controls (PX4 airmode-off desaturation).

        Inputs are clipped to their ranges first; NaN inputs count as 0 (a safe, logged
        fallback is the caller's job: this function must never raise on the hot path).
        """
        return self.mix_ex(roll, pitch, yaw, thrust)[0]

    def mix_ex(self, roll: float, pitch: float, yaw: float,
               thrust: float) -> tuple[Motors, bool]:
        """:meth:`mix`, plus whether desaturation changed the request (for anti-windup)."""
        # clip to the ranges; NaN (fails every comparison) becomes 0
        if not -1.0 <= roll <= 1.0:
            roll = _clip(roll, -1.0, 1.0)
        if not -1.0 <= pitch <= 1.0:
            pitch = _clip(pitch, -1.0, 1.0)
        if not -1.0 <= yaw <= 1.0:
            yaw = _clip(yaw, -1.0, 1.0)
        if not 0.0 <= thrust <= 1.0:
            thrust = _clip(thrust, 0.0, 1.0)
        mr, mp, my, mt = self._mix
        s0 = mr[0] * roll + mp[0] * pitch + mt[0] * thrust + my[0] * yaw
        s1 = mr[1] * roll + mp[1] * pitch + mt[1] * thrust + my[1] * yaw
        s2 = mr[2] * roll + mp[2] * pitch + mt[2] * thrust + my[2] * yaw
        s3 = mr[3] * roll + mp[3] * pitch + mt[3] * thrust + my[3] * yaw
        if self._fac <= 1e-9 and 0.0 <= s0 <= 1.0 and 0.0 <= s1 <= 1.0 and 0.0 <= s2 <= 1.0 \
                and 0.0 <= s3 <= 1.0:
            return (s0, s1, s2, s3), False  # the common case: nothing saturates
        sp = [s0, s1, s2, s3]
        saturated = False
        if min(sp) < 0.0 or max(sp) > 1.0:
            # PX4 order: roll/pitch/thrust first, then yaw on its own
            saturated = True
            sp = [mr[i] * roll + mp[i] * pitch + mt[i] * thrust for i in range(4)]
            _desaturate(sp, mt, 1.0, reduce_only=True)
            _desaturate(sp, mr, 1.0, reduce_only=False)
            _desaturate(sp, mp, 1.0, reduce_only=False)
            for i in range(4):
                sp[i] += my[i] * yaw
            _desaturate(sp, my, 1.0 + _MINIMUM_YAW_MARGIN, reduce_only=False)
            _desaturate(sp, mt, 1.0, reduce_only=True)
        fac = self._fac
        out = []
        for t in sp:
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            if fac > 1e-9:
                # invert g(u) = (1 - fac) u + fac u^2
                t = (-(1.0 - fac) + math.sqrt((1.0 - fac) ** 2 + 4.0 * fac * t)) / (2.0 * fac)
            out.append(t)
        return (out[0], out[1], out[2], out[3]), saturated

    # --- physics of the outputs ------------------------------------------------------------

    def rotor_thrust_n(self, u: float) -> float:
        """Thrust in N of one rotor at motor output u in [0, 1] (PX4 thrust curve)."""
        u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
        return self._t_max * ((1.0 - self._fac) * u + self._fac * u * u)

    def wrench_from_rotor_thrusts(self, f: Motors) -> tuple[float, float, float, float]:
        """(tau_x, tau_y, tau_z N m in FRD, collective thrust N up) of rotor thrusts f_i in N."""
        v = self.vehicle
        c = v.yaw_moment_coeff_m
        if v.layout == "x":
            d = v.arm_length_m / math.sqrt(2.0)
            return (d * (-f[0] + f[1] + f[2] - f[3]), d * (f[0] - f[1] + f[2] - f[3]),
                    c * (f[0] + f[1] - f[2] - f[3]), f[0] + f[1] + f[2] + f[3])
        l = v.arm_length_m
        return (l * (f[0] - f[2]), l * (f[1] - f[3]),
                c * (f[0] - f[1] + f[2] - f[3]), f[0] + f[1] + f[2] + f[3])

    # --- effectiveness ---------------------------------------------------------------------

    def physical_from_normalized(self, roll: float, pitch: float, yaw: float,
                                 thrust: float) -> tuple[float, float, float, float]:
        """(tau_x, tau_y, tau_z) N m in FRD and collective thrust N that unsaturated
        normalized controls produce (linear, no clipping)."""
        e = self._eff
        return (roll * e[0], pitch * e[1], yaw * e[2], thrust * e[3])

    def normalized_from_physical(self, torque_frd_nm: tuple[float, float, float],
                                 thrust_n: float) -> Controls:
        """Normalized (roll, pitch, yaw, thrust) for a body FRD torque (N m) and thrust (N).

        Exact inverse of :meth:`physical_from_normalized` (no clipping: values outside
        [-1, 1] / [0, 1] mean the request exceeds what the vehicle can produce).
        """
        e = self._eff
        return (torque_frd_nm[0] / e[0], torque_frd_nm[1] / e[1], torque_frd_nm[2] / e[2],
                thrust_n / e[3])


def _snap(v: float) -> float:
    return 0.0 if abs(v) < 1e-9 else v


def _clip(v: float, lo: float, hi: float) -> float:
    if v != v:  # NaN
        return 0.0
    return lo if v < lo else (hi if v > hi else v)


def _gain(sp: list[float], vec: tuple[float, ...], hi: float) -> float:
    """PX4 computeDesaturationGain: k so that sp + k vec is back inside [0, hi]."""
    k_min = 0.0
    k_max = 0.0
    for i in range(4):
        d = vec[i]
        if -1e-7 < d < 1e-7:
            continue
        s = sp[i]
        if s < 0.0:
            k = -s / d
            k_min = min(k_min, k)
            k_max = max(k_max, k)
        if s > hi:
            k = (hi - s) / d
            k_min = min(k_min, k)
            k_max = max(k_max, k)
    return k_min + k_max


def _desaturate(sp: list[float], vec: tuple[float, ...], hi: float, *, reduce_only: bool) -> None:
    """PX4 desaturateActuators (two passes, the second one halved for symmetry)."""
    k = _gain(sp, vec, hi)
    if reduce_only and k > 0.0:
        k = 0.0
    for i in range(4):
        sp[i] += k * vec[i]
    k = 0.5 * _gain(sp, vec, hi)
    if reduce_only and k > 0.0:
        k = 0.0
    for i in range(4):
        sp[i] += k * vec[i]
