"""Pipeline stage: ground contact at lift-off and at touchdown (what the controller must not
learn from, and when the landing is over).

While the ground holds the vehicle its commands have no effect, so the integrators and the
disturbance observer learn a bias; PX4 freezes its own on its landed state (mc_rate_control
``MulticopterRateControl::Run``: ``_rate_control.update(..., _maybe_landed || _landed)``;
mc_pos_control ``MulticopterPositionControl::limit_thrust_during_landing``: zero thrust and
integrators reset on ground contact or maybe landed).

**Lift-off** (:class:`LiftoffDetector`) is judged on the position, every tick (the 5 Hz
EXTENDED_SYS_STATE would make the reset's tick depend on its phase, and lockstep runs would
not repeat): ``LIFTOFF_HEIGHT_M`` above the mission's start.

**Touchdown** (:class:`TouchdownDetector`) is judged as PX4's land detector does it
(src/modules/land_detector/MulticopterLandDetector.cpp), never from a ground height: the
estimate's altitude drifts (a barometer's drift moved the ground 0.5 m on a real PX4 SITL), so
"z = 0" says nothing about where the ground is.

- *ground contact* (``_get_ground_contact_state``): in a commanded descent (:func:`in_descent`:
  the reference descends faster than ``IN_DESCENT_M_S``, PX4's ``_in_descend``, at its cruise
  speed), after the vehicle was seen descending faster than ``IN_DESCENT_M_S``, no vertical
  motion for ``CONTACT_HOLD_MS``: ``|v_z|`` below ``LAND_VZ_MAX_M_S`` (PX4's LNDMC_Z_VEL_MAX)
  with a thrust command well below hover (below ``LOW_THRUST_FRACTION`` of the weight, PX4's
  ``_has_low_throttle``), or below ``STOP_VZ_M_S`` at any thrust.

  The cruise and the seen-descending tests keep a vehicle that lags its reference from counting
  as stopped (measured in the emulator with the px4 estimate, 2026-12-18: a contact at the start
  of the land segment's ramp dropped a vehicle at idle thrust for 0.12 s at 2.5 m; at the start
  of the cruise a vehicle lagged it by 0.15 m at 0.22 m/s, braking at 1.4x its weight for the
  tilt of a turn). The any-thrust test is ours: the controller's rotor allocation keeps the
  collective near hover while the attitude loop asks for torque, and on the ground, where the
  vehicle cannot tilt, it does (10.2 N = 1.04x the weight from 0.1 s after touchdown on, the
  rate commands at their 6 rad/s clamp 0.1 s after it); in flight a vehicle stops a descent its
  reference goes on with only by braking against the controller. Its threshold is tighter than
  PX4's: a vehicle behind its 0.5 m/s reference descended at 0.19-0.26 m/s (estimated; 0.27 m/s
  true) at 0.76-0.96x its weight, while on the ground the estimate's vertical velocity stayed
  within 0.12 m/s;
- *landed*: ground contact, the vertical-motion threshold widened 2.5x as PX4 does once maybe
  landed, for ``TOUCHDOWN_HOLD_MS`` more; or PX4's own landed state (EXTENDED_SYS_STATE
  ON_GROUND, counted only after it was seen in the air) held ``PX4_LANDED_GRACE_MS`` during a
  descent or a contact. The grace makes PX4's word the fallback (our estimate's vertical
  velocity could be wrong): normally our own evidence comes first, and it is decided at a
  control tick, where PX4's 5 Hz message arrives at a phase that changes from run to run.

Vertical motion during ground contact ends it (PX4: "if one criteria is not met, then vehicle
exits the state directly"). Durations are whole milliseconds of the flight clock, so lockstep
flights decide on the same tick in every run. Pure; the sequencer turns the verdicts into
sequence events (``offboard/sequencer.py``).
"""

from __future__ import annotations

import enum

Vec3 = tuple[float, float, float]

LIFTOFF_HEIGHT_M = 0.05
"""Height above the mission's start at which the vehicle counts as lifted off, m."""

LAND_VZ_MAX_M_S = 0.25
"""No vertical motion: ``|v_z|`` below this, m/s (PX4's LNDMC_Z_VEL_MAX default, v1.16)."""
IN_DESCENT_M_S = 1.1 * LAND_VZ_MAX_M_S
"""A descent is commanded: the reference descends at least this fast, m/s (PX4 counts ground
contact only while the trajectory setpoint descends faster than 1.1 x LNDMC_Z_VEL_MAX)."""
CRUISE_ACC_M_S2 = 0.05
"""The descending reference is at its cruise speed: its vertical acceleration below this,
m/s^2 (the land segment's ramp peaks at 0.94 m/s^2 at 0.5 m/s)."""
CONTACT_VZ_WIDEN = 2.5
"""The vertical-motion threshold is this much wider once in ground contact (PX4 widens its
thresholds the same way once maybe landed: the estimate's v_z is noisy on the ground)."""
LOW_THRUST_FRACTION = 0.5
"""Thrust command well below hover: below this fraction of the vehicle's weight. In flight a
thrust of half the weight accelerates the vehicle down at g/2: a vehicle seen descending does
not stop at it."""
CONTACT_HOLD_MS = 40
"""Ground-contact evidence must hold this long before the thrust idles, ms (the estimate's
vertical velocity shows a touchdown 25-40 ms late with the emulator's px4 estimate, and the
rate commands reached their clamp 80-100 ms after it when the controller flew on)."""
STOP_VZ_M_S = 0.15
"""No vertical motion at any thrust: ``|v_z|`` below this, m/s."""
TOUCHDOWN_HOLD_MS = 300
"""Ground contact must last this long more before the vehicle counts as landed, ms (PX4:
LNDMC_TRIG_TIME / 3 per stage)."""
PX4_LANDED_GRACE_MS = 500
"""PX4's landed state must last this long (during a descent or a contact) to count, ms."""


def in_descent(ref_vz_up_m_s: float, ref_az_up_m_s2: float) -> bool:
    """A descent is commanded: the reference (vertical velocity and acceleration, up
    positive) descends faster than ``IN_DESCENT_M_S`` at its cruise speed."""
    return ref_vz_up_m_s <= -IN_DESCENT_M_S and -CRUISE_ACC_M_S2 < ref_az_up_m_s2 < CRUISE_ACC_M_S2


class LiftoffDetector:
    """True once, at the first position ``LIFTOFF_HEIGHT_M`` above home, if it started on
    the ground."""

    def __init__(self, home_z_ned_m: float, on_ground: bool) -> None:
        self.home_z_ned_m = home_z_ned_m
        self.grounded = on_ground

    def lifted_off(self, pos_ned_m: Vec3) -> bool:
        if self.grounded and self.home_z_ned_m - pos_ned_m[2] > LIFTOFF_HEIGHT_M:
            self.grounded = False
            return True
        return False


class Verdict(enum.Enum):
    NONE = "nothing new"
    CONTACT = "ground contact"
    CONTACT_LOST = "ground contact lost"
    LANDED = "landed"


class TouchdownDetector:
    """Ground contact and touchdown during a commanded descent (module docstring).

    ``update`` once per control tick: ``t_ms`` the flight clock in whole milliseconds,
    ``descending`` whether a descent is commanded, ``vz_m_s`` the estimate's vertical velocity
    (any sign convention: only its magnitude counts), ``thrust_n`` the thrust last commanded,
    ``px4_landed`` the autopilot's landed state. ``reason`` says why the last LANDED came."""

    def __init__(self, weight_n: float) -> None:
        if not weight_n > 0.0:
            raise ValueError(f"weight_n must be > 0, got {weight_n!r}")
        self.low_thrust_n = LOW_THRUST_FRACTION * weight_n
        self.in_contact = False
        self.landed = False
        self.reason = ""
        self._since_ms: int | None = None
        """When the stop below STOP_VZ_M_S (or, in contact, the contact) began."""
        self._low_since_ms: int | None = None
        """When the stop below LAND_VZ_MAX_M_S at low thrust began."""
        self._px4_airborne = False
        """PX4's landed state was seen false (in the air) since the detector began."""
        self._px4_since_ms: int | None = None
        """When PX4's landed state began (during a descent or a contact)."""
        self._moving_down = False
        """The vehicle was seen descending faster than IN_DESCENT_M_S in this descent."""

    def update(self, t_ms: int, *, descending: bool, vz_m_s: float, thrust_n: float,
               px4_landed: bool) -> Verdict:
        if self.landed:
            return Verdict.NONE
        if not px4_landed or not (descending or self.in_contact):
            self._px4_airborne = self._px4_airborne or not px4_landed
            self._px4_since_ms = None
        elif self._px4_airborne:
            if self._px4_since_ms is None:
                self._px4_since_ms = t_ms
            if t_ms - self._px4_since_ms >= PX4_LANDED_GRACE_MS:
                return self._land(f"PX4's landed state for {PX4_LANDED_GRACE_MS} ms")
        vz = abs(vz_m_s)
        if self.in_contact:
            if not vz < LAND_VZ_MAX_M_S * CONTACT_VZ_WIDEN:  # a NaN is motion
                self.in_contact = False
                self._since_ms = None
                return Verdict.CONTACT_LOST
            assert self._since_ms is not None
            if t_ms - self._since_ms >= TOUCHDOWN_HOLD_MS:
                return self._land(f"no vertical motion at idle thrust for {TOUCHDOWN_HOLD_MS} "
                                  "ms after ground contact")
            return Verdict.NONE
        self._moving_down = descending and (self._moving_down or vz >= IN_DESCENT_M_S)
        if not (self._moving_down and vz < STOP_VZ_M_S):
            self._since_ms = None
        elif self._since_ms is None:
            self._since_ms = t_ms
        if not (self._moving_down and vz < LAND_VZ_MAX_M_S and thrust_n < self.low_thrust_n):
            self._low_since_ms = None
        elif self._low_since_ms is None:
            self._low_since_ms = t_ms
        if ((self._since_ms is not None and t_ms - self._since_ms >= CONTACT_HOLD_MS)
                or (self._low_since_ms is not None
                    and t_ms - self._low_since_ms >= CONTACT_HOLD_MS)):
            self.in_contact = True
            self._since_ms = t_ms
            self._low_since_ms = None
            return Verdict.CONTACT
        return Verdict.NONE

    def _land(self, reason: str) -> Verdict:
        self.landed, self.in_contact, self.reason = True, False, reason
        return Verdict.LANDED
