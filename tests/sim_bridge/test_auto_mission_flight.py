"""AUTO.MISSION flown by the emulator in lockstep, driven by a raw pymavlink client: upload
over the mission microservice, Mission mode, MISSION_CURRENT / MISSION_ITEM_REACHED, and the
vehicle at each item's position (sim_bridge/mission_nav.py)."""

from __future__ import annotations

import asyncio
import math

import pytest
from simclient import LockstepClient, mavlink

from sim_bridge import SimBridge
from sim_bridge.mission_nav import EARTH_R_M

pytestmark = [pytest.mark.io]
HOME = (47.397742, 8.545594, 488.0)
TAKEOFF, WAYPOINT, LAND, RTL, CHANGE_SPEED = 22, 16, 21, 20, 178
REL_INT, MISSION_FRAME = 6, 2


def latlon_e7(north_m: float, east_m: float) -> tuple[int, int]:
    lat = HOME[0] + math.degrees(north_m / EARTH_R_M)
    lon = HOME[1] + math.degrees(east_m / (EARTH_R_M * math.cos(math.radians(HOME[0]))))
    return round(lat * 1e7), round(lon * 1e7)


ACCEPT_M = 0.3
"""Waypoint acceptance radius (param2) of these missions: PX4 completes a waypoint once the
vehicle is within it (NAV_ACC_RAD, 2 m, when 0): 0.3 m makes the vehicle reach each one."""


async def upload(c: LockstepClient, items: list[tuple[int, float, float, float]],
                 accept_m: float = ACCEPT_M) -> int:
    """(command, north m, east m, altitude above home m) items; returns MISSION_ACK.type.
    Waypoints get the acceptance radius ``accept_m``, DO_CHANGE_SPEED the speed ``north``."""
    ack = c.expect("MISSION_ACK")
    c.send(mavlink.MAVLink_mission_count_message(1, 1, len(items), 0))
    for i, (command, n, e, alt) in enumerate(items):
        req = c.expect("MISSION_REQUEST", lambda m, i=i: m.seq == i)
        req_int = c.expect("MISSION_REQUEST_INT", lambda m, i=i: m.seq == i)
        await asyncio.wait([req, req_int], timeout=2.0, return_when=asyncio.FIRST_COMPLETED)
        assert req.done() or req_int.done(), f"item {i} never requested"
        frame = MISSION_FRAME if command in (RTL, CHANGE_SPEED) else REL_INT
        x, y = latlon_e7(n, e) if frame == REL_INT else (0, 0)
        p2 = n if command == CHANGE_SPEED else (accept_m if command == WAYPOINT else 0.0)
        c.send(mavlink.MAVLink_mission_item_int_message(
            1, 1, i, frame, command, int(i == 0), 1, 0.0, p2, 0.0, math.nan, x, y, alt, 0))
    return int((await asyncio.wait_for(ack, 2.0)).type)


class Recorder:
    """Lockstep ticks (attitude-rate setpoints: proof of life, ignored outside Offboard) and
    what the flight showed: MISSION_ITEM_REACHED order, MISSION_CURRENT seqs, closest approach
    to each target."""

    def __init__(self, sim: SimBridge, c: LockstepClient,
                 targets_ned: list[tuple[float, float, float]]) -> None:
        self.sim, self.c = sim, c
        self.targets = targets_ned
        self.closest = [math.inf] * len(targets_ned)
        self.reached: list[int] = []
        self.current: list[int] = []

    async def fly(self, until: str, limit_s: float) -> None:
        sim, c = self.sim, self.c
        while sim.time_s < limit_s:
            await c.rates(n=5)
            p = sim.truth.position_ned_m
            for i, tg in enumerate(self.targets):
                self.closest[i] = min(self.closest[i], math.dist(p, tg))
            r = c.last.get("MISSION_ITEM_REACHED")
            if r is not None and (not self.reached or self.reached[-1] != r.seq):
                self.reached.append(r.seq)
            cur = c.last.get("MISSION_CURRENT")
            if cur is not None and (not self.current or self.current[-1] != cur.seq):
                self.current.append(cur.seq)
            if until == "disarmed" and not sim.armed:
                return
            if until == "rtl" and sim.mode.name == "RTL":
                return
        raise AssertionError(f"not {until} after {limit_s} s: {sim.mode}, {sim.truth}")


async def test_mission_flies_takeoff_three_waypoints_and_land_to_each_target(
        lockstep) -> None:
    sim, c = lockstep
    items = [(TAKEOFF, 0.0, 0.0, 5.0), (WAYPOINT, 10.0, 0.0, 5.0), (WAYPOINT, 10.0, 10.0, 8.0),
             (WAYPOINT, 0.0, 10.0, 5.0), (LAND, 0.0, 0.0, 0.0)]
    assert await upload(c, items) == 0
    assert sim.autopilot.commander.mission_valid
    ack = await c.command(176, 1, 4, 4)  # DO_SET_MODE AUTO.MISSION
    assert (ack.result, sim.mode.name) == (0, "MISSION")
    assert (await c.command(400, 1)).result == 0
    rec = Recorder(sim, c, [(n, e, -alt) for _, n, e, alt in items])
    await rec.fly("disarmed", 120.0)
    assert rec.reached == [0, 1, 2, 3, 4]
    assert rec.current[-1] == 4 and set(rec.current) >= {1, 2, 3, 4}
    # a multicopter's takeoff is reached on altitude, within NAV_MC_ALT_RAD (mission_block.cpp);
    # the vehicle came within 0.5 m of every other item's position, and landed on the last
    assert rec.closest[0] < sim.params["NAV_MC_ALT_RAD"], rec.closest
    assert max(rec.closest[1:]) < 0.5, rec.closest
    n, e, d = sim.truth.position_ned_m
    assert math.hypot(n, e) < 0.5 and d == pytest.approx(0.0, abs=0.05)
    assert any(m.get_type() == "STATUSTEXT" and m.text == "Disarmed by landing" for m in c.log)
    assert 25.0 < sim.time_s < 60.0  # 10 m legs at MPC_XY_CRUISE 5 m/s, 0.7 m/s descent
    assert c.last["MISSION_CURRENT"].mission_state == 5  # MISSION_STATE_COMPLETE


async def test_mission_start_command_arms_and_an_rtl_item_switches_to_return(
        lockstep) -> None:
    sim, c = lockstep
    items = [(TAKEOFF, 0.0, 0.0, 4.0), (CHANGE_SPEED, 8.0, 0.0, 0.0),
             (WAYPOINT, 15.0, 0.0, 4.0), (RTL, 0.0, 0.0, 0.0)]
    assert await upload(c, items) == 0
    await c.rates(n=2)
    ack = await c.command(300, 0, 0)  # MAV_CMD_MISSION_START from item 0
    assert ack.result == 0 and sim.armed and sim.mode.name == "MISSION"
    rec = Recorder(sim, c, [(0.0, 0.0, -4.0), (15.0, 0.0, -4.0)])
    await rec.fly("rtl", 60.0)
    assert rec.reached[-1] in (2, 3), rec.reached
    assert rec.closest[0] < sim.params["NAV_MC_ALT_RAD"] and rec.closest[1] < 0.5, rec.closest
    assert any(m.get_type() == "STATUSTEXT" and m.text == "Mode: Return" for m in c.log)


async def test_mission_mode_is_refused_without_a_mission_and_mission_start_is_denied(
        lockstep) -> None:
    sim, c = lockstep
    assert (await c.command(176, 1, 4, 4)).result == 1  # TEMPORARILY_REJECTED
    assert sim.mode.name == "HOLD"
    assert (await c.command(300, 0, 0)).result == 2  # DENIED
    texts = [m.text for m in c.log if m.get_type() == "STATUSTEXT"]
    assert "Switching to Mission is currently not available" in texts
    assert "Mission start denied! No valid mission" in texts
    assert not sim.armed


@pytest.mark.parametrize("how", ["MISSION_SET_CURRENT", "DO_SET_MISSION_CURRENT"])
async def test_mission_set_current_in_flight_skips_to_that_item(lockstep, how: str) -> None:
    sim, c = lockstep
    items = [(TAKEOFF, 0.0, 0.0, 3.0), (WAYPOINT, 30.0, 0.0, 3.0), (WAYPOINT, 0.0, 6.0, 3.0),
             (LAND, 0.0, 6.0, 0.0)]
    assert await upload(c, items) == 0
    await c.command(176, 1, 4, 4)
    await c.command(400, 1)
    rec = Recorder(sim, c, [(30.0, 0.0, -3.0), (0.0, 6.0, -3.0)])
    while sim.autopilot.mission_nav.current != 1:  # the takeoff done, item 1 ...
        assert sim.time_s < 30.0, "the takeoff never completed"
        await c.rates(n=5)
    if how == "MISSION_SET_CURRENT":  # ... is skipped
        c.send(mavlink.MAVLink_mission_set_current_message(1, 1, 2))
    else:
        assert (await c.command(224, 2)).result == 0
        assert (await c.command(224, 9)).result == 2  # out of range: DENIED
    await rec.fly("disarmed", 90.0)
    assert rec.closest[0] > 20.0  # never went to the 30 m waypoint
    assert rec.closest[1] < 0.5
    assert 2 in rec.reached and 1 not in rec.reached


# MAVSDK-Python's examples/mission.py, as MAVSDK (4.x) uploads it: three fly-through waypoints at
# 25 m with param2 (acceptance radius) 3 m, DO_CHANGE_SPEED 10 m/s after each, then Return
MAVSDK_ACCEPT_M = 3.0
MAVSDK_EXAMPLE = ((47.398039859999997, 8.5455725400000002),
                  (47.398036222362471, 8.5450146439425509),
                  (47.397825620791885, 8.5450092830163271))


def ned(lat: float, lon: float) -> tuple[float, float]:
    return (math.radians(lat - HOME[0]) * EARTH_R_M,
            math.radians(lon - HOME[1]) * EARTH_R_M * math.cos(math.radians(HOME[0])))


async def test_fly_through_waypoints_are_rounded_inside_the_acceptance_radius_as_px4(
        lockstep) -> None:
    """PX4's rule (docs/SIM_BRIDGE.md, "Missions"): a waypoint is reached as soon as the vehicle
    is within its acceptance radius (MAVSDK's 3 m), and the trajectory slows only to the
    corner speed of a turn inside that radius: the vehicle rounds each corner, it does not stop
    on the point. The last one is reached 3 m out and Return starts there. Figures of this
    flight (lockstep, deterministic; MAVSDK's own run of the example gives the same):
    closest approach 1.08 / 0.78 / 2.39 m, lowest speed near the corners 1.64 / 1.80 m/s."""
    sim, c = lockstep
    targets = [(*ned(lat, lon), -25.0) for lat, lon in MAVSDK_EXAMPLE]
    items: list[tuple[int, float, float, float]] = []
    for n, e, _ in targets:
        items += [(WAYPOINT, n, e, 25.0), (CHANGE_SPEED, 10.0, 0.0, 0.0)]
    assert await upload(c, [*items, (RTL, 0.0, 0.0, 0.0)], accept_m=MAVSDK_ACCEPT_M) == 0
    await c.command(176, 1, 4, 4)
    assert (await c.command(400, 1)).result == 0
    closest = [math.inf] * 3
    corner_speed = [math.inf] * 3  # the lowest ground speed within 3 m of each waypoint
    at_return = t_rtl = math.nan
    while math.isnan(t_rtl) or sim.time_s < t_rtl + 5.0:
        assert sim.time_s < 120.0, (sim.mode, sim.truth)
        await c.rates()
        p = sim.truth.position_ned_m
        v = sim.autopilot.body
        for i, tg in enumerate(targets):
            d = math.dist(p, tg)
            closest[i] = min(closest[i], d)
            if d < 3.0:
                corner_speed[i] = min(corner_speed[i], math.hypot(v.vx, v.vy))
        if sim.mode.name == "RTL" and math.isnan(at_return):
            at_return, t_rtl = math.dist(p, targets[2]), sim.time_s
    acc_rad = MAVSDK_ACCEPT_M
    assert closest[0] == pytest.approx(1.08, abs=0.1), closest
    assert closest[1] == pytest.approx(0.78, abs=0.1), closest
    # the corners flown near PX4's corner speed sqrt(MPC_XY_TRAJ_P * MPC_ACC_HOR * 3 m *
    # tan(45 deg)) = 2.1 m/s for 90 deg, not stopped on
    assert min(corner_speed[:2]) > 1.4, corner_speed
    # the last waypoint: reached at the acceptance radius, Return from there
    assert acc_rad - 0.1 < at_return <= acc_rad
    assert 1.0 < closest[2] < acc_rad, closest
