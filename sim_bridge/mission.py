"""PX4's mission microservice (``MavlinkMissionManager``) as a pure state machine.

The reference is PX4's ``src/modules/mavlink/mavlink_mission.cpp`` (functions named below);
the protocol is https://mavlink.io/en/services/mission.html. No sockets and no clocks: the
bridge hands every MISSION_* message to :meth:`MissionManager.handle` with the simulated time,
calls :meth:`MissionManager.tick` periodically (retries and timeouts), and sends the returned
:class:`Outgoing` messages (``peer`` = the transfer partner's address, an opaque value here;
None = every link).

States (``MAVLINK_WPM_STATE_*``) and what moves between them (each message's handler in
``HANDLERS`` applies these for the state it finds; anything else leaves the state as it is):

- IDLE --MISSION_COUNT n>0--> GETLIST (upload: request item 0, 1, ... then ACK)
- IDLE --MISSION_REQUEST_LIST--> SENDLIST (download: COUNT, items on request, the client ACKs)
- GETLIST --last item / bad item / ACK CANCELLED / 5 s silence--> IDLE
- SENDLIST --ACK / unexpected request / 5 s silence--> IDLE

Three stores, one per ``mission_type`` (0 mission, 1 geofence, 2 rally), as PX4's dataman.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

# MAV_MISSION_TYPE
MISSION, FENCE, RALLY, ALL = 0, 1, 2, 255
# MAV_MISSION_RESULT
ACCEPTED, ERROR, UNSUPPORTED_FRAME, UNSUPPORTED, NO_SPACE, INVALID = 0, 1, 2, 3, 4, 5
INVALID_PARAM1 = 6
OPERATION_CANCELLED = 15
# message ids
MISSION_ITEM, MISSION_REQUEST, MISSION_CURRENT, MISSION_COUNT = 39, 40, 42, 44
MISSION_ITEM_REACHED, MISSION_ACK, MISSION_REQUEST_INT, MISSION_ITEM_INT = 46, 47, 51, 73
STATUSTEXT = 253
SEV_CRITICAL, SEV_INFO = 2, 6

PROTOCOL_TIMEOUT_S = 5.0
"""MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT (mavlink_mission.h): a transfer silent this long
is abandoned ("Operation timeout")."""
RETRY_TIMEOUT_S = 0.25
"""MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT: an upload's item request is re-sent after this."""
MAX_COUNT = {MISSION: 500, FENCE: 64, RALLY: 32}
"""MAX_COUNT per type (mavlink_mission.h): DM_KEY_WAYPOINTS_OFFBOARD_0_MAX (PX4's
CONFIG_NUM_MISSION_ITMES_SUPPORTED; 500 here), DM_KEY_FENCE_POINTS_MAX, DM_KEY_SAFE_POINTS_MAX
(dataman.h)."""

# MAV_FRAME
FRAME_GLOBAL, FRAME_MISSION, FRAME_GLOBAL_REL = 0, 2, 3
FRAME_GLOBAL_INT, FRAME_GLOBAL_REL_INT = 5, 6
# MAV_CMD accepted in a global frame / in MAV_FRAME_MISSION (parse_mavlink_mission_item)
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH = 16, 17, 19, 20
NAV_LAND, NAV_TAKEOFF, NAV_ROI, DO_SET_ROI = 21, 22, 80, 201
FENCE_POLYGON_INCL, FENCE_POLYGON_EXCL, FENCE_CIRCLE_INCL, FENCE_CIRCLE_EXCL = \
    5001, 5002, 5003, 5004
NAV_RALLY_POINT = 5100
GEOFENCE_COMMANDS = frozenset((FENCE_POLYGON_INCL, FENCE_POLYGON_EXCL, FENCE_CIRCLE_INCL,
                               FENCE_CIRCLE_EXCL))
GLOBAL_COMMANDS = frozenset((NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_LAND,
                             NAV_TAKEOFF, 31, NAV_ROI, DO_SET_ROI, 195, 84, 85, 4501, 5000,
                             NAV_RALLY_POINT)) | GEOFENCE_COMMANDS
MISSION_FRAME_COMMANDS = frozenset((
    177, NAV_ROI, DO_SET_ROI, 42600, 211, 178, 179, 189, 2003, 203, 204, 205, 1000, 532, 1001,
    2000, 2001, 2500, 2501, 200, 206, 260, 214, 530, 534, 3000, 93, NAV_RETURN_TO_LAUNCH, 196,
    197, 112, 114, 187))


@dataclass(frozen=True)
class MissionItem:
    """One stored item, as MISSION_ITEM(_INT) carries it. ``x``/``y``: latitude/longitude in
    degrees for a global frame (whichever message brought it), the raw values otherwise."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: float
    y: float
    z: float
    mission_type: int = MISSION

    @property
    def is_global(self) -> bool:
        return self.frame != FRAME_MISSION


@dataclass(frozen=True)
class Outgoing:
    """A message to send: ``fields`` by pymavlink name (missing ones are 0)."""

    msgid: int
    fields: Mapping[str, Any] = field(default_factory=dict)
    peer: Any = None


class State(Enum):
    IDLE = 0
    SENDLIST = 1
    GETLIST = 2


HANDLERS: dict[int, str] = {
    MISSION_COUNT: "_on_count",
    MISSION_ITEM: "_on_item",
    MISSION_ITEM_INT: "_on_item",
    MISSION_REQUEST: "_on_request",
    MISSION_REQUEST_INT: "_on_request",
    43: "_on_request_list",  # MISSION_REQUEST_LIST
    MISSION_ACK: "_on_ack",
    41: "_on_set_current",  # MISSION_SET_CURRENT
    45: "_on_clear_all",  # MISSION_CLEAR_ALL
}
"""Message id -> handler; each handler applies the transitions above for the current state."""


class MissionManager:
    """The stores and one transfer at a time (PX4: one per MAVLink instance, stores shared)."""

    def __init__(self, sysid: int = 1, compid: int = 1) -> None:
        self.sysid = sysid
        self.compid = compid
        self.stores: dict[int, tuple[MissionItem, ...]] = {MISSION: (), FENCE: (), RALLY: ()}
        self.current_seq = 0
        """The active mission's current item (PX4's _current_seq)."""
        self.version = 0
        """Incremented whenever the active mission changes (upload, clear)."""
        self.state = State.IDLE
        self.mission_type = MISSION
        self.int_mode = False  # PX4 starts in float mode and follows what the partner uses
        self.partner: tuple[int, int] = (0, 0)
        self.peer: Any = None
        self.transfer_seq = 0
        self.transfer_count = 0
        self.transfer_current_seq = -1
        self._transfer_items: list[MissionItem] = []
        self.time_last_recv = 0.0
        self.time_last_sent = 0.0
        self._out: list[Outgoing] = []

    # --- the interface ---------------------------------------------------------------------

    def handle(self, msgid: int, m: Mapping[str, Any], src: tuple[int, int], peer: Any,
               t: float) -> list[Outgoing]:
        """One received MISSION_* message (fields by name) from ``src`` (sysid, compid)."""
        self._out = []
        if not self._for_us(m):
            return []
        name = HANDLERS.get(msgid)
        if name is not None:
            getattr(self, name)(msgid, m, src, peer, t)
        return self._out

    def tick(self, t: float) -> list[Outgoing]:
        """Retries and timeouts (the end of PX4's MavlinkMissionManager::send)."""
        self._out = []
        if self.state is State.GETLIST and self.time_last_sent > 0 \
                and t - self.time_last_sent > RETRY_TIMEOUT_S:
            self._send_request(self.transfer_seq, t)
        elif self.state is not State.IDLE and self.time_last_recv > 0 \
                and t - self.time_last_recv > PROTOCOL_TIMEOUT_S:
            self._text("Operation timeout")
            self.state = State.IDLE
        elif self.state is State.IDLE:
            self.time_last_sent = self.time_last_recv = 0.0
        return self._out

    @property
    def mission(self) -> tuple[MissionItem, ...]:
        return self.stores[MISSION]

    def current_message(self, mission_state: int = 0) -> Outgoing:
        """MISSION_CURRENT (send_mission_current): total = UINT16_MAX without a mission."""
        n = len(self.mission)
        return Outgoing(MISSION_CURRENT, {"seq": self.current_seq,
                                          "total": n if n > 0 else 0xFFFF,
                                          "mission_state": mission_state})

    # --- helpers ---------------------------------------------------------------------------

    def _for_us(self, m: Mapping[str, Any]) -> bool:
        """CHECK_SYSID_COMPID_MISSION: our system, our component, the mission planner or all."""
        return int(m.get("target_system", -1)) == self.sysid and \
            int(m.get("target_component", -1)) in (self.compid, 190, 0)

    def _ack(self, result: int, peer: Any, src: tuple[int, int],
             mission_type: int | None = None) -> None:
        self._out.append(Outgoing(MISSION_ACK, {
            "target_system": src[0], "target_component": src[1], "type": result,
            "mission_type": self.mission_type if mission_type is None else mission_type}, peer))

    def _text(self, text: str, severity: int = SEV_CRITICAL) -> None:
        self._out.append(Outgoing(STATUSTEXT, {"severity": severity, "text": text}))

    def _send_request(self, seq: int, t: float) -> None:
        """send_mission_request: MISSION_REQUEST_INT in int mode, MISSION_REQUEST otherwise."""
        self.time_last_sent = t
        self._out.append(Outgoing(MISSION_REQUEST_INT if self.int_mode else MISSION_REQUEST, {
            "target_system": self.partner[0], "target_component": self.partner[1], "seq": seq,
            "mission_type": self.mission_type}, self.peer))

    def _send_item(self, seq: int, t: float) -> None:
        """send_mission_item (format_mavlink_mission_item): x/y as 1e7 integers in int mode."""
        it = self.stores[self.mission_type][seq]
        self.time_last_sent = t
        frame = it.frame
        x, y = it.x, it.y
        if self.int_mode:
            if it.is_global:
                frame = {FRAME_GLOBAL: FRAME_GLOBAL_INT, FRAME_GLOBAL_REL: FRAME_GLOBAL_REL_INT
                         }.get(frame, frame)
                x, y = round(x * 1e7), round(y * 1e7)
            else:
                x, y = round(x), round(y)
        elif it.is_global:
            frame = {FRAME_GLOBAL_INT: FRAME_GLOBAL, FRAME_GLOBAL_REL_INT: FRAME_GLOBAL_REL
                     }.get(frame, frame)
        current = 1 if self.mission_type == MISSION and seq == self.current_seq else 0
        self._out.append(Outgoing(MISSION_ITEM_INT if self.int_mode else MISSION_ITEM, {
            "target_system": self.partner[0], "target_component": self.partner[1], "seq": seq,
            "frame": frame, "command": it.command, "current": current,
            "autocontinue": it.autocontinue, "param1": it.param1, "param2": it.param2,
            "param3": it.param3, "param4": it.param4, "x": x, "y": y, "z": it.z,
            "mission_type": self.mission_type}, self.peer))

    def _store(self, mission_type: int, items: tuple[MissionItem, ...], current: int) -> None:
        """update_active_mission / update_geofence_count / update_safepoint_count."""
        self.stores[mission_type] = items
        if mission_type == MISSION:
            self.current_seq = max(current, 0)
            self.version += 1

    # --- handlers (one per MISSION_* message, PX4's handle_mission_*) ----------------------

    def _on_count(self, msgid: int, m: Mapping[str, Any], src: tuple[int, int], peer: Any,
                  t: float) -> None:
        """handle_mission_count: start an upload (count 0 clears that type's store)."""
        count = int(m["count"])
        mtype = int(m.get("mission_type", MISSION))
        if self.state is State.IDLE:
            self.time_last_recv = t
            self.partner = src
            self.peer = peer
            self.mission_type = mtype
            if count > MAX_COUNT.get(mtype, 0):
                self._ack(NO_SPACE, peer, src)
                return
            if count == 0:
                if mtype in self.stores:
                    self._store(mtype, (), 0)
                self._ack(ACCEPTED, peer, src)
                return
            self.state = State.GETLIST
            self.transfer_seq = 0
            self.transfer_count = count
            self.transfer_current_seq = -1
            self._transfer_items = []
        elif self.state is State.GETLIST:
            self.time_last_recv = t
            if src != self.partner:
                self._ack(ERROR, peer, src)
                return
            if self.transfer_seq != 0:  # already receiving: busy
                self._text("WPM: REJ. CMD: Busy")
                self._ack(ERROR, self.peer, self.partner)
                return
            # our first MISSION_REQUEST was lost: request it again
        else:
            self._text("WPM: IGN MISSION_COUNT: Busy")
            self._ack(ERROR, peer, src)
            return
        self._send_request(self.transfer_seq, t)

    def _on_item(self, msgid: int, m: Mapping[str, Any], src: tuple[int, int], peer: Any,
                 t: float) -> None:
        """handle_mission_item_both: store the expected item, request the next or ACK."""
        self.int_mode = msgid == MISSION_ITEM_INT
        if src != self.partner:
            self._text("REJ. MIS ITEM: partner id mismatch")
            return
        seq = int(m["seq"])
        if int(m.get("mission_type", MISSION)) != self.mission_type:
            self._ack(ERROR, self.peer, self.partner)
            return
        if self.state is State.GETLIST:
            self.time_last_recv = t
            if seq != self.transfer_seq:
                return  # not the expected one: ignored (the retry asks again)
        elif self.state is State.IDLE:
            if self.transfer_seq == seq + 1:  # the last item again: our ACK was lost
                self._ack(ACCEPTED, self.peer, self.partner)
            else:
                self._text("IGN MISSION_ITEM: No transfer")
                self._ack(ERROR, self.peer, self.partner)
            return
        else:
            self._text("IGN MISSION_ITEM: Busy")
            self._ack(ERROR, self.peer, self.partner)
            return
        item, result = self._parse(m)
        if item is None:
            self._text("IGN MISSION_ITEM: Invalid item")
            self._ack(result, self.peer, self.partner)
            self.state = State.IDLE
            return
        cmd = item.command
        bad = (self.mission_type == MISSION and (cmd in GEOFENCE_COMMANDS
                                                 or cmd == NAV_RALLY_POINT)) or \
            (self.mission_type == FENCE and cmd in (FENCE_POLYGON_INCL, FENCE_POLYGON_EXCL)
             and int(item.param1 + 0.5) < 3)  # "Fence: too few vertices"
        if bad:
            self._ack(ERROR, self.peer, self.partner)
            self.state = State.IDLE
            return
        if item.current:
            self.transfer_current_seq = seq
        self._transfer_items.append(item)
        self.transfer_seq = seq + 1
        if self.transfer_seq == self.transfer_count:
            self.state = State.IDLE
            self._store(self.mission_type, tuple(self._transfer_items),
                        self.transfer_current_seq)
            self._ack(ACCEPTED, self.peer, self.partner)
        else:
            self._send_request(self.transfer_seq, t)

    def _parse(self, m: Mapping[str, Any]) -> tuple[MissionItem | None, int]:
        """parse_mavlink_mission_item: the item, or None and the MAV_MISSION_RESULT."""
        frame = int(m["frame"])
        cmd = int(m["command"])
        p1 = float(m["param1"])
        x, y = float(m["x"]), float(m["y"])
        if frame in (FRAME_GLOBAL, FRAME_GLOBAL_REL) or (
                self.int_mode and frame in (FRAME_GLOBAL_INT, FRAME_GLOBAL_REL_INT)):
            if cmd not in GLOBAL_COMMANDS:
                return None, UNSUPPORTED
            if cmd in (NAV_ROI, DO_SET_ROI) and int(p1) not in (0, 3):  # ROI_NONE, LOCATION
                return None, INVALID_PARAM1
            if self.int_mode:
                x, y = x * 1e-7, y * 1e-7
        elif frame == FRAME_MISSION:
            if cmd not in MISSION_FRAME_COMMANDS:
                return None, UNSUPPORTED
            if cmd in (NAV_ROI, DO_SET_ROI) and int(p1) not in (0, 1, 2):  # NONE/WPNEXT/INDEX
                return None, INVALID_PARAM1
        else:
            return None, UNSUPPORTED_FRAME
        return MissionItem(int(m["seq"]), frame, cmd, int(m.get("current", 0)),
                           int(m.get("autocontinue", 1)), p1, float(m["param2"]),
                           float(m["param3"]), float(m["param4"]), x, y, float(m["z"]),
                           self.mission_type), ACCEPTED

    def _on_request_list(self, msgid: int, m: Mapping[str, Any], src: tuple[int, int],
                         peer: Any, t: float) -> None:
        """handle_mission_request_list: start a download with MISSION_COUNT."""
        mtype = int(m.get("mission_type", MISSION))
        if self.state is State.SENDLIST and self.transfer_seq == self.transfer_count:
            self.state = State.IDLE  # all sent, the ACK never came: a quick reconnect
        if self.state is State.IDLE or (self.state is State.SENDLIST and mtype ==
                                        self.mission_type and src == self.partner):
            self.time_last_recv = t
            self.state = State.SENDLIST
            self.mission_type = mtype
            self.transfer_seq = 0
            self.transfer_count = len(self.stores.get(mtype, ()))
            self.partner = src
            self.peer = peer
            self.time_last_sent = t
            self._out.append(Outgoing(MISSION_COUNT, {
                "target_system": src[0], "target_component": src[1],
                "count": self.transfer_count, "mission_type": mtype}, peer))
        else:
            self._text("Mission download request ignored, already active", SEV_INFO)

    def _on_request(self, msgid: int, m: Mapping[str, Any], src: tuple[int, int], peer: Any,
                    t: float) -> None:
        """handle_mission_request_both: send the requested item (this one or the last again)."""
        self.int_mode = msgid == MISSION_REQUEST_INT
        if src != self.partner:
            self._text("WPM: REJ. CMD: partner id mismatch")
            return
        if self.state is State.IDLE:
            return  # silently ignored, as PX4 does (buggy OSDs)
        if self.state is not State.SENDLIST:
            self._text("WPM: REJ. CMD: Busy")
            return
        if int(m.get("mission_type", MISSION)) != self.mission_type:
            return
        self.time_last_recv = t
        seq = int(m["seq"])
        if seq == self.transfer_seq and self.transfer_seq < self.transfer_count:
            self.transfer_seq += 1
        elif seq != self.transfer_seq - 1:
            self.state = State.IDLE
            self._ack(ERROR, self.peer, self.partner)
            self._text("WPM: REJ. CMD: Req. WP was unexpected")
            return
        if seq < len(self.stores.get(self.mission_type, ())):
            self._send_item(seq, t)
        else:
            self.state = State.IDLE
            self._ack(ERROR, self.peer, self.partner)
            self._text("WPM: REJ. CMD: Req. WP was unexpected")

    def _on_ack(self, msgid: int, m: Mapping[str, Any], src: tuple[int, int], peer: Any,
                t: float) -> None:
        """handle_mission_ack: a download's end, or an upload partner's refusal."""
        if src != self.partner:
            self._text("REJ. WP CMD: partner id mismatch")
            return
        result = int(m["type"])
        if self.state is State.SENDLIST and int(m.get("mission_type", MISSION)) == \
                self.mission_type:
            self.time_last_recv = t
            self.state = State.IDLE
        elif self.state is State.GETLIST:
            if result == UNSUPPORTED:  # the partner wants the other (int / float) mode
                self.int_mode = not self.int_mode
                self._send_request(self.transfer_seq, t)
            elif result == OPERATION_CANCELLED:
                self.state = State.IDLE

    def _on_set_current(self, msgid: int, m: Mapping[str, Any], src: tuple[int, int],
                        peer: Any, t: float) -> None:
        """handle_mission_set_current: jump to another item of the active mission."""
        if self.state is not State.IDLE:
            self._text("WPM: IGN WP CURR CMD: Busy")
            return
        self.time_last_recv = t
        seq = int(m["seq"])
        if seq < len(self.mission):
            self.current_seq = seq
            self.version += 1
            self._out.append(self.current_message())
        else:
            self._text("WPM: WP CURR CMD: Not in list")

    def _on_clear_all(self, msgid: int, m: Mapping[str, Any], src: tuple[int, int],
                      peer: Any, t: float) -> None:
        """handle_mission_clear_all: empty one store (or all three for MAV_MISSION_TYPE_ALL)."""
        if self.state is not State.IDLE:
            self._text("WPM: IGN CLEAR CMD: Busy")
            return
        self.time_last_recv = t
        mtype = int(m.get("mission_type", MISSION))
        self.mission_type = mtype
        for k in ((MISSION, FENCE, RALLY) if mtype == ALL else (mtype,)):
            if k in self.stores:
                self._store(k, (), 0)
        self._ack(ACCEPTED, peer, src, mtype)

