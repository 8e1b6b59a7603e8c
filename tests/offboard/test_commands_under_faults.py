"""Arming and mode changes over a faulty link, in lockstep: the stream keeps granting quanta
while a command waits for its answer (a delayed ACK comes in simulated time), commands are
re-sent with backoff until a deadline, and a heartbeat showing the command done decides it
when every ACK was lost (offboard/retry.py)."""

from __future__ import annotations

import math
from typing import Any

import pytest
from offboard_sim import Flown, fly_lockstep, mission
from pymavlink.dialects.v20 import common as mavlink2

from quadinv_mav.errors import LinkError
from quadinv_mav.offboard.flight import Flight
from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.retry import RetryPolicy
from sim_bridge.bridge import SimBridge

pytestmark = [pytest.mark.io, pytest.mark.slow]

TICK = 1 / 250
ARM_DISARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
# a 1 m climb and a hover: the mission's end hands the landing to PX4's AUTO.LAND
SHORT = {"mission": {"name": "short_climb", "segment": [
    {"to_position_ned_m": [0.0, 0.0, -1.0], "duration_s": 2.0}, {"hover_s": 2.0}]}}


def _tilt_meter() -> tuple[Any, list[float]]:
    tilt = [0.0]

    def during(flight: Flight, sim: SimBridge) -> None:
        tilt[0] = max(tilt[0], sim.autopilot.tilt())
    return during, tilt


def _sent(f: Flown, command: int) -> int:
    """COMMAND_LONGs of ``command`` the flight sent (from its recorded frames)."""
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    n = 0
    for direction, frame in f.tlog:
        if direction != "out":
            continue
        for m in mav.parse_buffer(frame) or []:
            n += m.get_type() == "COMMAND_LONG" and m.command == command
    return n


def _events(f: Flown) -> dict[str, float]:
    return {what.split(":")[0]: t for t, what in reversed(f.result.events)}


@pytest.mark.parametrize("latency_ms", [20.0, 50.0, 100.0])
async def test_auto_land_is_accepted_in_lockstep_with_telemetry_latency(latency_ms: float
                                                                        ) -> None:
    """SIM_FI_LAT_MS delays every frame, the COMMAND_ACK included, by simulated time: the
    stream keeps granting quanta while AUTO.LAND waits for its answer, so it comes
    ``latency_ms`` after the landing's decision (before: time stood still, the ACK never
    came, and the flight fell back to its own descent)."""
    during, tilt = _tilt_meter()
    f = await fly_lockstep("sih_quadx", mission(SHORT), during=during,
                           extra_px4_params=(("SIM_FI_LAT_MS", latency_ms),),
                           params=OffboardParams(tick_timeout_s=1.0))
    r, ev = f.result, _events(f)
    assert r.mission_completed and r.landed and r.disarmed and not r.failsafe
    assert "AUTO.LAND accepted" in ev, r.events
    # the command took effect at the decision's quantum; its ACK came one latency later
    waited_ms = round((ev["AUTO.LAND accepted"] - ev["land"]) * 1e3)  # whole ms (quanta)
    # the ACK leaves in the quantum (4 ms) in which its latency has passed: 20, 52, 100 ms
    assert waited_ms == math.ceil(latency_ms / 4) * 4, waited_ms
    assert _sent(f, mavlink2.MAV_CMD_DO_SET_MODE) == 2  # offboard, land: no re-send needed
    assert math.degrees(tilt[0]) < 10.0  # PX4 landed it level
    assert f.sim.truth.position_ned_m[2] == pytest.approx(0.0, abs=0.05)
    assert f.sim.armed is False


def _lossy_from_prestream(loss: float, seed: int) -> tuple[Any, list[float]]:
    """A ``during`` hook: ``loss`` both ways (SIM_FI_LOSS, SIM_FI_IN_LOSS) from the start of
    the pre-stream on (discovery and the preflight reads are not what is tested here); it
    records the largest tilt of the vehicle."""
    tilt = [0.0]

    def during(flight: Flight, sim: SimBridge) -> None:
        tilt[0] = max(tilt[0], sim.autopilot.tilt())
        if flight.phase == "prestream" and sim.params["SIM_FI_LOSS"] != loss:
            sim.params.set("SIM_FI_SEED", seed)
            sim.params.set("SIM_FI_LOSS", loss)
            sim.params.set("SIM_FI_IN_LOSS", loss)
    return during, tilt


@pytest.mark.parametrize("seed", [1, 2])
async def test_arming_and_the_mission_complete_at_50_percent_loss_both_ways(seed: int) -> None:
    """Half of the emulator's frames (ACKs, heartbeats, telemetry) and half of ours
    (commands, setpoints) lost: ARM and the mode changes are re-sent until answered."""
    during, tilt = _lossy_from_prestream(0.5, seed)
    f = await fly_lockstep("sih_quadx", mission(SHORT), during=during)
    r, ev = f.result, _events(f)
    assert "armed" in ev and "AUTO.LAND accepted" in ev, r.events
    assert r.mission_completed and r.landed and r.disarmed and not r.failsafe
    assert f.sim.faults.dropped > 1000  # the loss was real
    assert all(e < 0.05 for e in r.max_pos_err_m), r.max_pos_err_m
    assert math.degrees(tilt[0]) < 10.0


def _drop_in_arming(types: tuple[str, ...]) -> tuple[Any, list[bool], list[str]]:
    """A ``during`` hook that drops, while arming, every ARM/DISARM ACK (and every message
    of ``types``) before the flight sees it; it records whether the emulator was armed, and
    the types it dropped."""
    armed_seen: list[bool] = []
    dropped: list[str] = []

    def install(flight: Flight, sim: SimBridge) -> None:
        armed_seen.append(sim.armed)
        link = flight.link
        if getattr(link, "_lossy", False):
            return
        deliver = link._dispatch

        def dispatch(msg: Any) -> None:
            if flight.phase == "arming" and (
                    msg.get_type() in types
                    or (msg.get_type() == "COMMAND_ACK" and msg.command == ARM_DISARM)):
                dropped.append(msg.get_type())
                return
            deliver(msg)

        link._dispatch = dispatch  # type: ignore[method-assign]
        link._lossy = True  # type: ignore[attr-defined]
    return install, armed_seen, dropped


async def test_arming_with_every_ack_lost_is_decided_by_the_autopilots_heartbeat() -> None:
    install, armed_seen, dropped = _drop_in_arming(())
    f = await fly_lockstep("sih_quadx", mission(SHORT), during=install)
    r, ev = f.result, _events(f)
    assert any(armed_seen) and "COMMAND_ACK" in dropped  # it armed, its answer was lost
    # the 1 Hz heartbeat showed it armed: the mission flew (re-sent every 0.25 s, x1.5)
    assert "armed" in ev and r.mission_completed and r.landed and r.disarmed
    assert 1 <= _sent(f, ARM_DISARM) <= 6


async def test_an_expired_command_deadline_is_a_clear_error_and_disarms() -> None:
    # every ARM ACK and every heartbeat lost while arming: nothing can tell that it armed
    install, armed_seen, _ = _drop_in_arming(("HEARTBEAT",))
    with pytest.raises(LinkError, match=r"COMPONENT_ARM_DISARM: no COMMAND_ACK from 1/1 and "
                                        r"no heartbeat showing it done within the 1 s "
                                        r"deadline \(3 sends\); .*--command-deadline"):
        await fly_lockstep("sih_quadx", mission(SHORT), during=install,
                           params=OffboardParams(command_deadline_s=1.0))
    assert any(armed_seen)  # it did arm
    assert armed_seen[-1] is False  # and was disarmed before the flight gave up


def test_the_resend_waits_back_off_and_fill_the_deadline() -> None:
    w = RetryPolicy(deadline_s=10.0, first_resend_s=0.25, max_resend_s=1.0).resend_waits()
    assert w[:4] == pytest.approx([0.25, 0.375, 0.5625, 0.84375])
    assert max(w) == 1.0 and sum(w) == pytest.approx(10.0)
    assert len(w) == 12  # 4 growing waits, 7 of 1 s, the rest
    assert RetryPolicy(1.0, 0.25, 1.0).resend_waits() == pytest.approx([0.25, 0.375, 0.375])
    p = RetryPolicy.from_params(OffboardParams(command_deadline_s=3.0, command_resend_s=2.0,
                                               command_resend_max_s=0.5))
    assert p.resend_waits() == pytest.approx([2.0, 1.0])  # the largest wait is at least the first


def test_the_command_deadline_is_set_from_the_cli_and_checked() -> None:
    from quadinv_mav.cli.fly import flight_config
    from quadinv_mav.cli.main import build_parser
    from quadinv_mav.config.spec import ConfigError

    parser = build_parser()
    args = parser.parse_args(["fly", "--vehicle", "sih_quadx", "--mission", "hover",
                              "--command-deadline", "25"])
    assert flight_config(args).params.command_deadline_s == 25.0
    args = parser.parse_args(["fly", "--vehicle", "sih_quadx", "--mission", "hover",
                              "--command-deadline", "0.1"])
    with pytest.raises(ConfigError, match=r"--command-deadline: 0\.1 s must be in 0\.5\.\.120"):
        flight_config(args)


async def test_the_disturbance_is_switched_on_at_the_missions_start_with_telemetry_latency(
        ) -> None:
    """paper_case3: the stream is held at the mission's first tick until SIM_DIST_CASE's
    PARAM_SET is sent (so the emulator applies it at that quantum), then flows while the
    delayed echo comes (before: held until the echo, which never came; the flight landed on
    "SIM_DIST_CASE: set 3, got None")."""
    f = await fly_lockstep("paper", mission("paper_case3"), params=OffboardParams(
        tick_timeout_s=1.0), extra_px4_params=(("SIM_FI_LAT_MS", 12.0),))
    r, ev = f.result, _events(f)
    assert f.sim.params["SIM_DIST_CASE"] == 3
    assert r.mission_completed and r.landed and r.disarmed and not r.failsafe, r.failsafe
    # the PARAM_SET goes out right after the mission's first setpoint, so the emulator
    # applies it at the mission's second quantum (4 ms, as without latency), and its echo
    # comes 12 ms later
    assert round((ev["emulator disturbance case 3 on"] - ev["phase mission"]) * 1e3) == 16
    assert all(e <= 0.01 for e in r.rms_pos_err_m), r.rms_pos_err_m
