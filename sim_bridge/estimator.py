"""What PX4's estimator reports, as opposed to the truth: the optional "px4" estimate model.

With SIM_EST_MODE = 0 (the default) the telemetry reports the rigid body's state as it is
(plus the SIM_FI_NOISE_* white noise): the ideal estimate the paper's cases and the lockstep
regression tests fly on. With SIM_EST_MODE = 1 (``sim --estimator px4``) it reports what a
GPS-aided EKF2 on PX4 SITL reports instead:

- **state delay** SIM_EST_DELAY_MS: the reported state is the truth of that long ago (a client
  of a real PX4 SITL sees a state 18-30 ms old at the median, shared/docs PX4_EMULATION.md);
- **output rate** SIM_EST_RATE_HZ: the estimate changes only at that rate (EKF2 publishes
  ``vehicle_local_position`` at about 125 Hz in SITL; faster streams repeat it);
- **correlated position and velocity error**: per axis, a Gauss-Markov velocity error
  (std SIM_EST_VH_STD / SIM_EST_VV_STD, correlation time SIM_EST_V_TAU) integrated into a
  position error that the GNSS corrections pull back with time constant SIM_EST_P_TAU. The
  error is internally consistent (the reported position moves at the reported velocity error),
  as an INS whose drift GNSS corrects: to the controller it is an unmodelled, slowly wandering
  force, the "slow wander of 20-40 cm over 5-10 s" seen on a real PX4 SITL;
- **white noise** SIM_EST_P_NOISE (m) and SIM_EST_V_NOISE (m/s) on each sample (EKF2's output
  predictor passes part of the GNSS and IMU noise through);
- **altitude offset and drift** SIM_EST_Z_OFF (m) and SIM_EST_Z_DRIFT (m/s): the estimate's
  z = true z + offset + drift * (time since arming) (NED), as a barometer drift (PX4's
  SensorBaroSim drifts its pressure at a constant rate) moves the estimated ground in flight.

Each figure's PX4 source and the fit to the real SITL flights are in docs/SIM_BRIDGE.md
("The px4 estimate"). Pure and deterministic: its own ``random.Random`` seeded from
SIM_FI_SEED (so turning it on does not change the other faults' random sequence), advanced
by :meth:`EstimateModel.update` from the autopilot's state at the start of each quantum (the
same grid in lockstep and on the wall clock); the processes run while armed, from zero and
from the seed at each arming, so a lockstep flight repeats exactly.
"""

from __future__ import annotations

import collections
import math
import random
from typing import Any

from sim_bridge.params import ParamStore

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Sample = tuple[Vec3, Vec3, Quat, Vec3]
"""(position NED m, velocity NED m/s, q_ned_frd, omega FRD rad/s)."""

_SEED_SALT = 0x5E57
"""Added to SIM_FI_SEED for this model's own generator."""

PX4_PRESET: tuple[tuple[str, float], ...] = (("SIM_EST_MODE", 1),)
"""``sim --estimator px4``: the model on with its documented defaults."""


class EstimateModel:
    """The reported estimate under SIM_EST_* (see the module docstring).

    ``enabled`` (SIM_EST_MODE = 1) is read by the telemetry once per estimate; ``output`` is
    the current reported sample, valid only while enabled."""

    def __init__(self, params: ParamStore) -> None:
        self._params = params
        self.enabled = False
        self.output: Sample = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                               (0.0, 0.0, 0.0))
        self._rng = random.Random()
        self._history: collections.deque[tuple[int, Sample]] = collections.deque()
        self._p_err = [0.0, 0.0, 0.0]
        self._v_err = [0.0, 0.0, 0.0]
        self._last_us = -1
        self._next_out_us = 0
        self._armed_us = -1
        """Simulated time of the last arming (us), -1 while disarmed."""
        params.on_change(self._changed)
        self._changed("SIM_FI_SEED", params["SIM_FI_SEED"])

    def _changed(self, name: str, value: float) -> None:
        if name in ("SIM_EST_MODE", "SIM_FI_SEED"):
            self.enabled = self._params["SIM_EST_MODE"] == 1
            self._restart()

    def _restart(self) -> None:
        """Errors back to zero and the generator to its seed: when enabled and at each arming
        or disarming. While disarmed the errors stay at zero (the estimate is the delayed truth
        with the altitude offset): an EKF's error relative to where it was armed grows from
        there, and a lockstep flight repeats exactly whatever wall time passed on the ground
        before it (a lockstep emulator grants itself time at wall-clock pace while disarmed
        and idle)."""
        self._rng.seed(int(self._params["SIM_FI_SEED"]) + _SEED_SALT)
        self._history.clear()
        self._p_err = [0.0, 0.0, 0.0]
        self._v_err = [0.0, 0.0, 0.0]
        self._last_us = -1
        self._next_out_us = 0

    def update(self, ap: Any) -> None:
        """Record the autopilot's truth now and advance the error processes to its time
        (``ap``: the Autopilot: ``time_us`` and ``body`` with px..qz, wx..wz)."""
        t_us: int = ap.time_us
        if t_us == self._last_us:
            return
        armed: bool = ap.commander.armed
        if armed != (self._armed_us >= 0):
            self._restart()
            self._armed_us = t_us if armed else -1
        p = self._params
        bd = ap.body
        truth: Sample = ((bd.px, bd.py, bd.pz), (bd.vx, bd.vy, bd.vz),
                         (bd.qw, bd.qx, bd.qy, bd.qz), (bd.wx, bd.wy, bd.wz))
        hist = self._history
        hist.append((t_us, truth))
        dt = 0.0 if self._last_us < 0 else (t_us - self._last_us) * 1e-6
        self._last_us = t_us
        if dt > 0.0 and armed:
            self._advance(dt, p)
        delay_us = int(p["SIM_EST_DELAY_MS"] * 1000.0)
        # the newest sample at least delay_us old (the oldest one while the flight is younger)
        while len(hist) > 1 and hist[1][0] <= t_us - delay_us:
            hist.popleft()
        if t_us < self._next_out_us:
            return  # the estimator has not published since: the last output stands
        self._next_out_us = t_us + int(1e6 / p["SIM_EST_RATE_HZ"])
        (pos, vel, q, om) = hist[0][1]
        pe, ve = self._p_err, self._v_err
        sp, sv = (p["SIM_EST_P_NOISE"], p["SIM_EST_V_NOISE"]) if armed else (0.0, 0.0)
        g = self._rng.gauss
        drift = p["SIM_EST_Z_DRIFT"] if armed else 0.0
        z_bias = p["SIM_EST_Z_OFF"] + drift * (t_us - max(self._armed_us, 0)) * 1e-6
        self.output = (
            (pos[0] + pe[0] + g(0.0, sp), pos[1] + pe[1] + g(0.0, sp),
             pos[2] + pe[2] + z_bias + g(0.0, sp)),
            (vel[0] + ve[0] + g(0.0, sv), vel[1] + ve[1] + g(0.0, sv),
             vel[2] + ve[2] + drift + g(0.0, sv)),
            q, om)

    def _advance(self, dt: float, p: ParamStore) -> None:
        """One step of the per-axis error processes (exact discretisation of the
        Gauss-Markov velocity error; the position error integrates it and leaks back)."""
        tau_v = p["SIM_EST_V_TAU"]
        a_v = math.exp(-dt / tau_v)
        k_v = math.sqrt(max(0.0, 1.0 - a_v * a_v))
        a_p = math.exp(-dt / p["SIM_EST_P_TAU"])
        stds = (p["SIM_EST_VH_STD"], p["SIM_EST_VH_STD"], p["SIM_EST_VV_STD"])
        g = self._rng.gauss
        pe, ve = self._p_err, self._v_err
        for i in range(3):
            pe[i] = a_p * pe[i] + dt * ve[i]
            ve[i] = a_v * ve[i] + k_v * g(0.0, stds[i])

    @property
    def started(self) -> bool:
        """Whether :meth:`update` has run since the last restart (an output exists)."""
        return self._last_us >= 0

    @property
    def error_ned_m(self) -> Vec3:
        """The correlated position error now (without the white noise, offset and drift)."""
        return (self._p_err[0], self._p_err[1], self._p_err[2])
