"""The emulator's parameter table: PX4 names, types, defaults and ranges, with PX4's encoding.

INT32 values travel in PARAM_VALUE/PARAM_SET's float field with PX4's *bytewise* encoding (the
int's four bytes reinterpreted as a float: 2 -> 2.8e-45). Names are at most 16 characters.
Values are validated on every set (range, integer-ness); a rejected set leaves the value
unchanged and the caller echoes the old value, as PX4 does.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

from quadinv_mav.config.spec import ConfigError

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9

_F = struct.Struct("<f")
_I = struct.Struct("<i")


@dataclass(frozen=True)
class ParamDef:
    name: str
    default: float
    is_int: bool
    min: float
    max: float
    description: str
    unit: str = ""


def _f(name: str, default: float, lo: float, hi: float, desc: str, unit: str = "") -> ParamDef:
    return ParamDef(name, float(default), False, lo, hi, desc, unit)


def _i(name: str, default: int, lo: int, hi: int, desc: str) -> ParamDef:
    return ParamDef(name, float(default), True, lo, hi, desc)


# PX4 defaults (v1.14) unless noted; SIM_* are the emulator's own.
DEFINITIONS: tuple[ParamDef, ...] = (
    _i("MAV_SYS_ID", 1, 1, 250, "MAVLink system id (instance N: N + 1)"),
    _i("MAV_TYPE", 2, 0, 30, "MAV_TYPE (2 quadrotor)"),
    _i("SYS_AUTOSTART", 10040, 0, 9999999, "airframe (10040 sihsim_quadx)"),
    # commander
    _f("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "offboard setpoint loss timeout", "s"),
    _i("COM_OBL_RC_ACT", 0, 0, 7, "offboard loss action: 0 Position 1 Altitude 2 Manual "
       "3 Return 4 Land 5 Hold 6 Terminate 7 Disarm"),
    _i("COM_RCL_EXCEPT", 0, 0, 7, "RC loss exceptions bitmask: 1 mission 2 hold 4 offboard"),
    _f("COM_RC_LOSS_T", 0.5, 0.0, 35.0, "RC loss timeout", "s"),
    _i("NAV_RCL_ACT", 2, 0, 6, "RC loss action: 0 disabled 1 Hold 2 Return 3 Land 5 Terminate "
       "6 Disarm"),
    _i("NAV_DLL_ACT", 0, 0, 6, "data link loss action: 0 disabled 1 Hold 2 Return 3 Land "
       "5 Terminate 6 Disarm"),
    _i("COM_DL_LOSS_T", 10, 5, 300, "data link loss timeout (s)"),
    _f("COM_DISARM_LAND", 2.0, -1.0, 20.0, "auto-disarm after landing (< 0 off)", "s"),
    _f("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "auto-disarm if no takeoff (< 0 off)", "s"),
    _i("COM_RC_IN_MODE", 1, 0, 4, "manual control input: 1 MAVLink joystick only (SITL rcS), "
       "4 disabled"),
    _i("COM_RC_OVERRIDE", 1, 0, 7, "stick takeover: bit 0 in auto modes, bit 1 in offboard"),
    _f("COM_RC_STICK_OV", 30.0, 5.0, 80.0, "stick movement that takes over (per second)", "%"),
    _i("COM_DLL_EXCEPT", 0, 0, 7, "data link loss exceptions bitmask: 1 mission 2 hold 4 offboard"),
    _f("COM_FAIL_ACT_T", 5.0, 0.0, 25.0, "failsafe hold delay before the action", "s"),
    _i("COM_LOW_BAT_ACT", 0, 0, 3, "low battery action: 0 warning 1 Return 2 Land "
       "3 Return at critical, Land at emergency"),
    _i("GF_ACTION", 2, 0, 5, "geofence action: 0 none 1 warning 2 Hold 3 Return 4 Terminate "
       "5 Land"),
    _f("GF_MAX_HOR_DIST", 0.0, 0.0, 10000.0, "geofence max horizontal distance from home "
       "(0 off)", "m"),
    _f("GF_MAX_VER_DIST", 0.0, 0.0, 10000.0, "geofence max altitude above home (0 off)", "m"),
    # battery (PX4 SITL battery_simulator)
    _f("BAT_LOW_THR", 0.15, 0.12, 0.5, "low battery threshold"),
    _f("BAT_CRIT_THR", 0.07, 0.05, 0.5, "critical battery threshold"),
    _f("BAT_EMERGEN_THR", 0.05, 0.03, 0.5, "emergency battery threshold"),
    _i("BAT1_N_CELLS", 4, 1, 50, "battery cells (4 in SITL's rcS)"),
    _f("BAT1_V_EMPTY", 3.6, 2.5, 4.5, "empty cell voltage", "V"),
    _f("BAT1_V_CHARGED", 4.05, 3.0, 4.5, "full cell voltage", "V"),
    _f("SIM_BAT_DRAIN", 60.0, 1.0, 86400.0, "simulated battery: full to empty while armed", "s"),
    _f("SIM_BAT_MIN_PCT", 50.0, 0.0, 100.0, "simulated battery never below this", "%"),
    # navigator
    _f("MIS_TAKEOFF_ALT", 2.5, 0.0, 200.0, "takeoff altitude above home", "m"),
    _f("RTL_RETURN_ALT", 60.0, 0.0, 1000.0, "RTL return altitude above home", "m"),
    _f("RTL_DESCEND_ALT", 30.0, 2.0, 500.0, "RTL loiter altitude before landing", "m"),
    _f("NAV_ACC_RAD", 2.0, 0.05, 200.0, "mission acceptance radius (multicopter default)", "m"),
    _f("NAV_MC_ALT_RAD", 0.8, 0.05, 200.0, "mission altitude acceptance radius", "m"),
    # multicopter position control
    _f("MPC_THR_HOVER", 0.5, 0.1, 0.8, "hover thrust (normalized)"),
    _f("MPC_THR_MIN", 0.12, 0.05, 1.0, "minimum collective thrust in auto modes"),
    _f("MPC_THR_MAX", 1.0, 0.0, 1.0, "maximum collective thrust in auto modes"),
    _f("MPC_XY_P", 0.95, 0.0, 2.0, "horizontal position P", "1/s"),
    _f("MPC_Z_P", 1.0, 0.0, 2.0, "vertical position P", "1/s"),
    _f("MPC_XY_VEL_P_ACC", 1.8, 1.2, 5.0, "horizontal velocity P", "1/s"),
    _f("MPC_XY_VEL_I_ACC", 0.4, 0.0, 60.0, "horizontal velocity I", "1/s^2"),
    _f("MPC_XY_VEL_D_ACC", 0.2, 0.0, 2.0, "horizontal velocity D"),
    _f("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0, "vertical velocity P", "1/s"),
    _f("MPC_Z_VEL_I_ACC", 2.0, 0.2, 3.0, "vertical velocity I", "1/s^2"),
    _f("MPC_Z_VEL_D_ACC", 0.0, 0.0, 2.0, "vertical velocity D"),
    _f("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "maximum horizontal velocity", "m/s"),
    _f("MPC_XY_CRUISE", 5.0, 3.0, 20.0, "auto-mode cruise speed", "m/s"),
    _f("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "maximum climb rate", "m/s"),
    _f("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "maximum descent rate", "m/s"),
    _f("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "maximum tilt", "deg"),
    _f("MPC_ACC_HOR", 3.0, 2.0, 15.0, "auto-mode horizontal acceleration", "m/s^2"),
    _f("MPC_Z_V_AUTO_UP", 3.0, 0.5, 8.0, "auto-mode climb rate", "m/s"),
    _f("MPC_Z_V_AUTO_DN", 1.5, 0.5, 4.0, "auto-mode descent rate", "m/s"),
    _f("MPC_ACC_UP_MAX", 4.0, 2.0, 15.0, "auto-mode upward acceleration", "m/s^2"),
    _f("MPC_ACC_DOWN_MAX", 3.0, 2.0, 15.0, "auto-mode downward acceleration", "m/s^2"),
    _f("MPC_JERK_AUTO", 4.0, 1.0, 80.0, "auto-mode jerk limit", "m/s^3"),
    _f("MPC_XY_TRAJ_P", 0.5, 0.1, 1.0, "auto-mode corner acceleration scale"),
    _f("MPC_XY_ERR_MAX", 2.0, 0.1, 10.0, "auto-mode trajectory lead over the vehicle", "m"),
    _f("MPC_TKO_SPEED", 1.5, 1.0, 5.0, "takeoff climb rate", "m/s"),
    _f("MPC_LAND_ALT1", 10.0, 0.0, 122.0, "auto takeoff climbs at MPC_TKO_SPEED below this",
       "m"),
    _f("MPC_LAND_SPEED", 0.7, 0.6, 4.0, "landing descent rate", "m/s"),
    # multicopter attitude control
    _f("MC_ROLL_P", 6.5, 0.0, 12.0, "roll attitude P", "1/s"),
    _f("MC_PITCH_P", 6.5, 0.0, 12.0, "pitch attitude P", "1/s"),
    _f("MC_YAW_P", 2.8, 0.0, 5.0, "yaw attitude P", "1/s"),
    _f("MC_YAW_WEIGHT", 0.4, 0.0, 1.0, "yaw weight in attitude control"),
    _f("MC_ROLLRATE_MAX", 220.0, 0.0, 1800.0, "max roll rate", "deg/s"),
    _f("MC_PITCHRATE_MAX", 220.0, 0.0, 1800.0, "max pitch rate", "deg/s"),
    _f("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0, "max yaw rate", "deg/s"),
    # multicopter rate control (ranges widened beyond PX4's so the paper vehicle fits)
    _f("MC_ROLLRATE_P", 0.15, 0.0, 100.0, "roll rate P"),
    _f("MC_ROLLRATE_I", 0.2, 0.0, 100.0, "roll rate I"),
    _f("MC_ROLLRATE_D", 0.003, 0.0, 10.0, "roll rate D"),
    _f("MC_ROLLRATE_FF", 0.0, 0.0, 100.0, "roll rate feed-forward"),
    _f("MC_ROLLRATE_K", 1.0, 0.01, 100.0, "roll rate controller gain"),
    _f("MC_RR_INT_LIM", 0.3, 0.0, 1.0, "roll rate integrator limit"),
    _f("MC_PITCHRATE_P", 0.15, 0.0, 100.0, "pitch rate P"),
    _f("MC_PITCHRATE_I", 0.2, 0.0, 100.0, "pitch rate I"),
    _f("MC_PITCHRATE_D", 0.003, 0.0, 10.0, "pitch rate D"),
    _f("MC_PITCHRATE_FF", 0.0, 0.0, 100.0, "pitch rate feed-forward"),
    _f("MC_PITCHRATE_K", 1.0, 0.01, 100.0, "pitch rate controller gain"),
    _f("MC_PR_INT_LIM", 0.3, 0.0, 1.0, "pitch rate integrator limit"),
    _f("MC_YAWRATE_P", 0.2, 0.0, 500.0, "yaw rate P"),
    _f("MC_YAWRATE_I", 0.1, 0.0, 500.0, "yaw rate I"),
    _f("MC_YAWRATE_D", 0.0, 0.0, 10.0, "yaw rate D"),
    _f("MC_YAWRATE_FF", 0.0, 0.0, 100.0, "yaw rate feed-forward"),
    _f("MC_YAWRATE_K", 1.0, 0.01, 100.0, "yaw rate controller gain"),
    _f("MC_YR_INT_LIM", 0.3, 0.0, 1.0, "yaw rate integrator limit"),
    _f("IMU_DGYRO_CUTOFF", 30.0, 0.0, 1000.0, "D-term (angular acceleration) low-pass", "Hz"),
    _f("THR_MDL_FAC", 0.0, 0.0, 1.0, "thrust model factor (read-only here: from the vehicle)"),
    # the emulator's own
    # the vehicle (PX4 SIH names; boot values come from the vehicle file, changes take effect)
    _f("SIH_MASS", 1.0, 0.01, 1000.0, "vehicle mass", "kg"),
    _f("SIH_IXX", 0.025, 1e-5, 1e4, "inertia about body x", "kg m^2"),
    _f("SIH_IYY", 0.025, 1e-5, 1e4, "inertia about body y", "kg m^2"),
    _f("SIH_IZZ", 0.030, 1e-5, 1e4, "inertia about body z", "kg m^2"),
    _f("SIH_T_MAX", 5.0, 0.01, 1e4, "maximum thrust of one rotor", "N"),
    _f("SIH_Q_MAX", 0.1, 0.0, 1e3, "maximum yaw torque of one rotor (c T_max)", "N m"),
    _f("SIH_L_ROLL", 0.2, 0.01, 10.0, "roll moment arm of a rotor", "m"),
    _f("SIH_KDV", 1.0, 0.0, 100.0, "linear drag", "N s/m"),
    _f("SIH_KDW", 0.025, 0.0, 100.0, "angular damping", "N m s/rad"),
    _f("SIH_T_TAU", 0.05, 0.0, 1.0, "motor time constant", "s"),
    _f("SIM_JP", 0.0, 0.0, 100.0, "rotor inertia (the paper's Jp)", "kg m^2"),
    _f("SIM_KDV2", 0.0, 0.0, 10.0, "quadratic drag k: F = -k |v| v (not in SIH)", "N s^2/m^2"),
    _i("SIM_DIST_CASE", 0, 0, 3, "input disturbance: 0 none, 3 paper Case 3"),
    _f("SIM_WIND_N", 0.0, -50.0, 50.0, "steady wind towards north", "m/s"),
    _f("SIM_WIND_E", 0.0, -50.0, 50.0, "steady wind towards east", "m/s"),
    _f("SIM_WIND_D", 0.0, -10.0, 10.0, "steady wind downwards", "m/s"),
    _f("SIM_GUST_STD", 0.0, 0.0, 20.0, "gust intensity (std per axis)", "m/s"),
    _f("SIM_GUST_TAU", 2.0, 0.05, 60.0, "gust correlation time", "s"),
    _f("SIM_FI_LOSS", 0.0, 0.0, 1.0, "outgoing packet loss probability"),
    _f("SIM_FI_IN_LOSS", 0.0, 0.0, 1.0, "incoming packet loss probability"),
    _f("SIM_FI_LAT_MS", 0.0, 0.0, 5000.0, "outgoing latency (simulated time)", "ms"),
    _f("SIM_FI_DUP", 0.0, 0.0, 1.0, "outgoing duplication probability"),
    _f("SIM_FI_REORD", 0.0, 0.0, 1.0, "outgoing reordering probability"),
    _f("SIM_FI_TLM_OFF", 0.0, 0.0, 600.0, "telemetry dropout from now for this long", "s"),
    _f("SIM_FI_NOISE_P", 0.0, 0.0, 10.0, "position estimate noise (std)", "m"),
    _f("SIM_FI_NOISE_V", 0.0, 0.0, 10.0, "velocity estimate noise (std)", "m/s"),
    _f("SIM_FI_NOISE_A", 0.0, 0.0, 0.5, "attitude estimate noise (std per axis)", "rad"),
    _f("SIM_FI_NOISE_G", 0.0, 0.0, 1.0, "gyro noise (std)", "rad/s"),
    _i("SIM_FI_SEED", 1, 0, 2**31 - 1, "random seed of fault injection, noise and gusts"),
    _i("SIM_FI_BAD_N", 0, 0, 1_000_000,
       "corrupt the next N LOCAL_POSITION_NED / ATTITUDE_QUATERNION / ODOMETRY messages"),
    _i("SIM_FI_BAD_KIND", 0, 0, 1, "corrupt samples: 0 NaN, 1 wild (random jumps of up to "
       "50 m, random attitudes)"),
    # the reported estimate (sim_bridge/estimator.py; docs/SIM_BRIDGE.md "The px4 estimate")
    _i("SIM_EST_MODE", 0, 0, 1, "reported estimate: 0 the truth, 1 PX4-like EKF2 output"),
    _f("SIM_EST_DELAY_MS", 25.0, 0.0, 500.0, "estimate: state delay", "ms"),
    _f("SIM_EST_RATE_HZ", 125.0, 1.0, 1000.0, "estimate: output rate", "Hz"),
    _f("SIM_EST_VH_STD", 0.30, 0.0, 10.0, "estimate: horizontal velocity error (std)", "m/s"),
    _f("SIM_EST_VV_STD", 0.05, 0.0, 10.0, "estimate: vertical velocity error (std)", "m/s"),
    _f("SIM_EST_V_TAU", 2.0, 0.01, 600.0, "estimate: velocity error correlation time", "s"),
    _f("SIM_EST_P_TAU", 5.0, 0.01, 600.0, "estimate: position error correction time", "s"),
    _f("SIM_EST_P_NOISE", 0.01, 0.0, 10.0, "estimate: white position noise (std)", "m"),
    _f("SIM_EST_V_NOISE", 0.02, 0.0, 10.0, "estimate: white velocity noise (std)", "m/s"),
    _f("SIM_EST_Z_OFF", 0.0, -100.0, 100.0, "estimate: altitude offset (NED z)", "m"),
    _f("SIM_EST_Z_DRIFT", -0.01, -1.0, 1.0, "estimate: altitude drift (NED z)", "m/s"),
)

_BY_NAME: dict[str, ParamDef] = {d.name: d for d in DEFINITIONS}


def encode_value(value: float, is_int: bool) -> float:
    """Value -> the float that travels in PARAM_VALUE (bytewise for INT32, as PX4)."""
    if is_int:
        return float(_F.unpack(_I.pack(int(value)))[0])
    return float(value)


def decode_value(wire: float, param_type: int) -> float:
    """PARAM_SET's float field -> the value; INT32 types are decoded bytewise."""
    if param_type in (1, 2, 3, 4, 5, MAV_PARAM_TYPE_INT32):
        return float(_I.unpack(_F.pack(wire))[0])
    return float(wire)


class ParamStore:
    """PX4 parameters by name, in a stable order (PARAM_VALUE param_index)."""

    def __init__(self, overrides: Mapping[str, float] | None = None) -> None:
        self._values: dict[str, float] = {d.name: d.default for d in DEFINITIONS}
        self._names: tuple[str, ...] = tuple(d.name for d in DEFINITIONS)
        self._index = {n: i for i, n in enumerate(self._names)}
        self._listeners: list[Callable[[str, float], None]] = []
        for name, value in (overrides or {}).items():
            try:
                self.set(name, value)
            except ConfigError as exc:
                raise ConfigError(f"px4_params.{name}: {exc}") from None

    def __len__(self) -> int:
        return len(self._names)

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __contains__(self, name: object) -> bool:
        return name in self._values

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    @property
    def live_values(self) -> dict[str, float]:
        """The live name -> value table (read-only by convention: use :meth:`set`), for the
        compiled per-step code, where a dict lookup costs far less than a method call."""
        return self._values

    def definition(self, name: str) -> ParamDef:
        return _BY_NAME[name]

    def index(self, name: str) -> int:
        return self._index[name]

    def name_at(self, index: int) -> str:
        return self._names[index]

    def on_change(self, fn: Callable[[str, float], None]) -> None:
        self._listeners.append(fn)

    def set(self, name: str, value: float) -> float:
        """Validate and store; returns the stored value. ConfigError names the problem."""
        d = _BY_NAME.get(name)
        if d is None:
            raise ConfigError(f"{name}: unknown parameter")
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value):
            raise ConfigError(f"{name}: expected a finite number, got {value!r}")
        v = float(value)
        if d.is_int and not v.is_integer():
            raise ConfigError(f"{name}: expected an integer, got {value!r}")
        if v < d.min or v > d.max:
            unit = f" {d.unit}" if d.unit else ""
            raise ConfigError(f"{name}: {value!r}{unit} outside [{d.min:g}, {d.max:g}]{unit}")
        old = self._values[name]
        self._values[name] = v
        try:
            for fn in self._listeners:
                fn(name, v)
        except ConfigError:
            self._values[name] = old  # a listener refused it (e.g. a vehicle that cannot fly)
            for fn in self._listeners:
                fn(name, old)
            raise
        return v

    def wire(self, name: str) -> tuple[float, int]:
        """(encoded float, MAV_PARAM_TYPE) for PARAM_VALUE."""
        d = _BY_NAME[name]
        t = MAV_PARAM_TYPE_INT32 if d.is_int else MAV_PARAM_TYPE_REAL32
        return encode_value(self._values[name], d.is_int), t
