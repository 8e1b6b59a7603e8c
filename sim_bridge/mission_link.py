"""The bridge's side of missions: MAVLink in and out of the mission microservice
(sim_bridge/mission.py) and its link to the navigator that flies the mission
(sim_bridge/mission_nav.py, run by the autopilot in Mode.MISSION).

PX4's structure: ``MavlinkMissionManager`` (mavlink_mission.cpp) stores the mission and
publishes it; the navigator flies it and publishes ``mission_result``; the manager's ``send()``
turns a new result into MISSION_CURRENT / MISSION_ITEM_REACHED and sends MISSION_CURRENT at
1 Hz. Here :meth:`MissionLink.sync` is the publication, :meth:`MissionLink.progress` the
result (the autopilot queues a "mission" event when it changes), :meth:`MissionLink.tick` the
1 Hz part and the manager's retries and timeouts (called by the bridge's clocks).
"""

from __future__ import annotations

import math
from typing import Any

from sim_bridge.commander import SEV_CRITICAL
from sim_bridge.mission import MISSION_ITEM_REACHED, STATUSTEXT, MissionManager, Outgoing
from sim_bridge.mission_nav import nav_item
from sim_bridge.modes import Mode

# MAV_RESULT
ACCEPTED, TEMP_REJECTED, DENIED = 0, 1, 2
# MISSION_STATE
UNKNOWN, NOT_STARTED, ACTIVE, PAUSED, COMPLETE = 0, 2, 3, 4, 5
REACHED_REPEATS = 10
"""MISSION_ITEM_REACHED is sent again at 1 Hz this many times (MavlinkMissionManager::send)."""


class MissionLink:
    """One per bridge (``bridge``: a SimBridge, duck-typed: send, links, codec, statustext,
    autopilot, config, mode, landed)."""

    def __init__(self, bridge: Any) -> None:
        self.b = bridge
        self.manager = MissionManager(bridge.sysid, 1)
        self._version = 0
        self._next_s = 0.0
        self._reached_sent = -1
        self._reached_repeats = 0

    # --- in --------------------------------------------------------------------------------

    def handle(self, m: Any, peer: tuple[Any, Any]) -> None:
        """A MISSION_* message (pymavlink) from ``peer`` = (link, address)."""
        out = self.manager.handle(m.get_msgId(), m.to_dict(),
                                  (m.get_srcSystem(), m.get_srcComponent()), peer,
                                  self.b.autopilot.time_s)
        self.send(out)
        self.sync()

    def start(self, t: float, first: float) -> int:
        """MAV_CMD_MISSION_START (Commander::handle_command): Mission mode and arm; the
        MAV_RESULT."""
        b = self.b
        cmd = b.autopilot.commander
        mm = self.manager
        if not cmd.mission_valid:
            b.statustext("Mission start denied! No valid mission", SEV_CRITICAL)
            return DENIED
        if not (math.isfinite(first) and -1 <= first < len(mm.mission)):
            return DENIED
        if first >= 0 and int(first) != mm.current_seq:
            mm.current_seq = int(first)
            mm.version += 1
            self.sync()
        ok, _ = cmd.set_mode(t, Mode.MISSION)
        if ok:
            ok, _ = cmd.arm(t, b.autopilot.tilt(), False)
        if not ok:
            b.statustext("Mission start denied", SEV_CRITICAL)
            return TEMP_REJECTED
        return ACCEPTED

    def set_current(self, seq: float) -> int:
        """MAV_CMD_DO_SET_MISSION_CURRENT (Navigator::run): jump to item ``seq``; DENIED
        without a mission or out of range."""
        mm = self.manager
        if not (math.isfinite(seq) and 0 <= seq < len(mm.mission)):
            return DENIED
        mm.current_seq = int(seq)
        mm.version += 1
        self.sync()
        self.send([mm.current_message(self.state())])
        return ACCEPTED

    # --- between the manager and the navigator ------------------------------------------------

    def sync(self) -> None:
        """A new active mission (upload, clear, MISSION_SET_CURRENT): the navigator flies it."""
        mm = self.manager
        if mm.version == self._version:
            return
        self._version = mm.version
        ap = self.b.autopilot
        items = tuple(nav_item(it, self.b.config.home) for it in mm.mission)
        ap.mission_nav.load(items, mm.current_seq)
        ap.commander.mission_valid = len(items) > 0
        self._reached_sent = -1
        if ap.commander.mode is Mode.MISSION and ap.commander.armed:  # changed in flight
            body = ap.body
            ap.mission_nav.activate((body.px, body.py, body.pz), self.b.landed)

    def state(self) -> int:
        """MISSION_CURRENT.mission_state (MavlinkMissionManager::get_mission_state)."""
        nav = self.b.autopilot.mission_nav
        mode = self.b.mode
        if not nav.items:
            return UNKNOWN  # PX4 has no valid mission result then
        if nav.finished:
            return COMPLETE
        if nav.reached < 0:
            return ACTIVE if mode is Mode.MISSION else NOT_STARTED
        return {Mode.MISSION: ACTIVE, Mode.HOLD: PAUSED}.get(mode, UNKNOWN)

    def progress(self) -> None:
        """The navigator's progress changed: MISSION_CURRENT and MISSION_ITEM_REACHED."""
        nav = self.b.autopilot.mission_nav
        mm = self.manager
        if nav.current != mm.current_seq or nav.finished:
            mm.current_seq = nav.current
            self.send([mm.current_message(self.state())])
        if nav.reached >= 0 and nav.reached != self._reached_sent:
            self._reached_sent = nav.reached
            self._reached_repeats = 0
            self.send([Outgoing(MISSION_ITEM_REACHED, {"seq": nav.reached})])

    def tick(self) -> None:
        """The manager's retries and timeouts; at 1 Hz of simulated time MISSION_CURRENT and
        the last MISSION_ITEM_REACHED again (PX4's _slow_rate_limiter)."""
        t = self.b.autopilot.time_s
        mm = self.manager
        self.send(mm.tick(t))
        if t < self._next_s:
            return
        self._next_s = t + 1.0
        self.send([mm.current_message(self.state())])
        nav = self.b.autopilot.mission_nav
        if mm.mission and nav.reached >= 0 and self._reached_repeats < REACHED_REPEATS:
            self._reached_repeats += 1
            self.send([Outgoing(MISSION_ITEM_REACHED, {"seq": nav.reached})])

    # --- out ---------------------------------------------------------------------------------

    def send(self, out: list[Outgoing]) -> None:
        """Encode and send: to the transfer partner's link and address, or on every link."""
        b = self.b
        for o in out:
            if o.msgid == STATUSTEXT:
                b.statustext(str(o.fields["text"]), int(o.fields["severity"]))
                continue
            values = [o.fields.get(n, 0) for n in b.codec.fieldnames(o.msgid)]
            if o.peer is not None:
                link, addr = o.peer
                b.send(link, o.msgid, values, addr)
            else:
                for link in b.links:
                    b.send(link, o.msgid, values)
