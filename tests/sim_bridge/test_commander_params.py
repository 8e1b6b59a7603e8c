"""Pure logic of the emulator (no network): PX4 parameter encoding and the commander's rules."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from quadinv_mav.config.spec import ConfigError
from sim_bridge.commander import Commander
from sim_bridge.modes import Mode
from sim_bridge.params import (
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    ParamStore,
    decode_value,
    encode_value,
)


@given(st.integers(-(2**31), 2**31 - 1))
def test_int32_bytewise_encoding_round_trips(v: int) -> None:
    wire = encode_value(v, is_int=True)
    assert struct.pack("<f", wire) == struct.pack("<i", v) or math.isnan(wire)
    if not math.isnan(wire):
        assert decode_value(wire, MAV_PARAM_TYPE_INT32) == v


def test_int_2_travels_as_a_denormal_float() -> None:
    assert encode_value(2, is_int=True) == pytest.approx(2.8e-45, rel=0.01)
    assert decode_value(1.5, MAV_PARAM_TYPE_REAL32) == 1.5


def test_param_set_validates_range_and_integers_naming_the_parameter() -> None:
    p = ParamStore()
    with pytest.raises(ConfigError, match="COM_OF_LOSS_T"):
        p.set("COM_OF_LOSS_T", 61.0)
    with pytest.raises(ConfigError, match=r"COM_OBL_RC_ACT.*integer"):
        p.set("COM_OBL_RC_ACT", 1.5)
    with pytest.raises(ConfigError, match="NOPE: unknown"):
        p.set("NOPE", 1.0)
    with pytest.raises(ConfigError, match="finite"):
        p.set("MPC_THR_HOVER", float("nan"))
    assert p["COM_OF_LOSS_T"] == 1.0


def test_param_names_fit_mavlink_and_indices_are_stable() -> None:
    p = ParamStore()
    assert all(len(n) <= 16 for n in p)
    assert [p.index(n) for n in p] == list(range(len(p)))


def _streaming(c: Commander, t0: float, t1: float, hz: float = 50.0) -> None:
    t = t0
    while t <= t1 + 1e-9:
        c.setpoint_received(t)
        t += 1.0 / hz


@pytest.mark.parametrize("loss_t", [0.5, 1.0, 3.0])
def test_offboard_is_available_while_the_latest_setpoint_is_younger_than_com_of_loss_t(
        loss_t: float) -> None:
    """offboardCheck.cpp: no minimum stream length, one setpoint is enough."""
    c = Commander(ParamStore({"COM_OF_LOSS_T": loss_t}))
    assert not c.offboard_available(0.0)  # never a setpoint
    c.setpoint_received(1.0)
    assert c.offboard_available(1.0 + loss_t - 0.01)
    assert not c.offboard_available(1.0 + loss_t)
    assert c.set_mode(1.0 + loss_t - 0.01, Mode.OFFBOARD)[0] is True


@pytest.mark.parametrize(("action", "mode", "armed"), [
    (0, Mode.HOLD, True), (1, Mode.HOLD, True), (2, Mode.HOLD, True), (3, Mode.RTL, True),
    (4, Mode.LAND, True), (5, Mode.HOLD, True), (6, Mode.OFFBOARD, False),
    (7, Mode.OFFBOARD, False)])
def test_offboard_loss_takes_com_obl_rc_act_at_once(action: int, mode: Mode,
                                                     armed: bool) -> None:
    """failsafe.cpp fromOffboardLossActParam; without manual control the Position, Altitude
    and Stabilized fallbacks take NAV_RCL_ACT's action (0 here: Hold). No COM_FAIL_ACT_T hold
    delay: the mode fallback's takeover is Always, not Auto (framework.cpp checkFailsafe
    starts the delay for Auto only)."""
    p = ParamStore({"COM_OBL_RC_ACT": action, "NAV_RCL_ACT": 0})
    c = Commander(p)
    c.setpoint_received(1.5)
    assert c.set_mode(1.5, Mode.OFFBOARD)[0]
    assert c.arm(1.5, 0.0, force=False)[0]
    c.update(1.6, on_ground=False, thrust_low=False)  # in the air
    c.update(1.5 + 0.99, on_ground=False, thrust_low=False)
    assert c.mode is Mode.OFFBOARD
    c.update(1.5 + 1.01, on_ground=False, thrust_low=False)  # COM_OF_LOSS_T = 1 s passed
    assert "Failsafe activated" in [e.text for e in c.events]
    assert (c.mode, c.armed) == (mode, armed)
    assert c.failsafe == "Offboard signal lost" or not armed


def test_arming_is_refused_in_the_air_and_when_tilted() -> None:
    c = Commander(ParamStore())
    assert c.arm(0.0, math.radians(50), force=False) == (False, "Arming denied: attitude not level")
    c.landed = False
    assert c.arm(0.0, 0.0, force=False)[0] is False
    assert c.arm(0.0, 0.0, force=True)[0] is True  # 21196


def test_auto_disarm_after_landing_and_before_takeoff() -> None:
    p = ParamStore({"NAV_RCL_ACT": 0})
    c = Commander(p)
    assert c.arm(0.0, 0.0, force=False)[0]
    c.update(9.9, on_ground=True, thrust_low=True)
    assert c.armed
    c.update(10.01, on_ground=True, thrust_low=True)
    assert not c.armed  # COM_DISARM_PRFLT 10 s
    assert c.arm(20.0, 0.0, force=False)[0]
    c.update(20.5, on_ground=False, thrust_low=False)  # took off
    c.update(30.0, on_ground=True, thrust_low=True)
    c.update(30.3, on_ground=True, thrust_low=True)  # landed (0.3 s)
    c.update(32.2, on_ground=True, thrust_low=True)
    assert c.armed
    c.update(32.4, on_ground=True, thrust_low=True)
    assert not c.armed  # COM_DISARM_LAND 2 s after landing


def _quanta_to_land_and_disarm(t0_us: int) -> tuple[int, int]:
    """Quanta of 4 ms (times as the autopilot gives them: ``time_us * 1e-6``) from touchdown
    at ``t0_us`` to landed, and to disarmed."""
    c = Commander(ParamStore({"NAV_RCL_ACT": 0}))
    assert c.arm(t0_us * 1e-6, 0.0, force=False)[0]
    c.update(t0_us * 1e-6, on_ground=False, thrust_low=False)  # took off
    landed_at = disarmed_at = -1
    for k in range(1, 2000):
        c.update((t0_us + 4000 * k) * 1e-6, on_ground=True, thrust_low=True)
        if c.landed and landed_at < 0:
            landed_at = k
        if not c.armed:
            disarmed_at = k
            break
    return landed_at, disarmed_at


def test_landing_and_auto_disarm_take_the_same_quanta_whatever_instant_the_flight_began() -> None:
    # a lockstep flight begins wherever wall time left the idle emulator; the landed hold
    # (0.3 s) and COM_DISARM_LAND (2 s) must end on the same quantum from every start, or a
    # lockstep flight does not repeat bit for bit (it did not: one start in eight differed)
    starts = [1_836_000, 1_872_000, 1_900_000, 1_936_000, 1_964_000, 2_048_000, 123_456_000]
    counts = {_quanta_to_land_and_disarm(t0) for t0 in starts}
    assert counts == {(1 + 75, 1 + 75 + 500)}, counts  # first ground quantum + 0.3 s, + 2 s
