"""The mission microservice state machine (sim_bridge/mission.py), without sockets: PX4's
MavlinkMissionManager answers (mavlink_mission.cpp), message by message."""

from __future__ import annotations

import math
from typing import Any

import pytest

from sim_bridge.mission import (
    ACCEPTED,
    ERROR,
    FENCE,
    INVALID_PARAM1,
    MISSION,
    MISSION_ACK,
    MISSION_COUNT,
    MISSION_CURRENT,
    MISSION_ITEM,
    MISSION_ITEM_INT,
    MISSION_REQUEST,
    MISSION_REQUEST_INT,
    NO_SPACE,
    OPERATION_CANCELLED,
    RALLY,
    STATUSTEXT,
    UNSUPPORTED,
    UNSUPPORTED_FRAME,
    MissionManager,
    Outgoing,
    State,
)

GCS = (255, 190)
PEER = "gcs-address"
REQUEST_LIST, SET_CURRENT, CLEAR_ALL = 43, 41, 45


def item(seq: int, command: int = 16, frame: int = 6, *, x: float = 473977420,
         y: float = 85455940, z: float = 10.0, current: int = 0, param1: float = 0.0,
         mission_type: int = MISSION) -> dict[str, Any]:
    return {"target_system": 1, "target_component": 1, "seq": seq, "frame": frame,
            "command": command, "current": current, "autocontinue": 1, "param1": param1,
            "param2": 0.0, "param3": 0.0, "param4": math.nan, "x": x, "y": y, "z": z,
            "mission_type": mission_type}


def count(n: int, mission_type: int = MISSION) -> dict[str, Any]:
    return {"target_system": 1, "target_component": 1, "count": n, "mission_type": mission_type}


def only(out: list[Outgoing]) -> Outgoing:
    assert len(out) == 1, out
    return out[0]


def upload(mm: MissionManager, items: list[dict[str, Any]], t: float = 1.0,
           mission_type: int = MISSION) -> Outgoing:
    """Upload ``items`` as MAVSDK does (int mode); returns the final answer."""
    out = mm.handle(MISSION_COUNT, count(len(items), mission_type), GCS, PEER, t)
    for it in items:
        o = only(out)
        if o.msgid == MISSION_ACK:
            return o
        assert o.msgid in (MISSION_REQUEST, MISSION_REQUEST_INT)
        assert o.fields["seq"] == it["seq"]
        out = mm.handle(MISSION_ITEM_INT, it, GCS, PEER, t)
    return next(o for o in out if o.msgid != STATUSTEXT)


def test_upload_requests_each_item_then_acks_and_activates_the_mission() -> None:
    mm = MissionManager()
    out = only(mm.handle(MISSION_COUNT, count(3), GCS, PEER, 1.0))
    # PX4 starts in float mode: MISSION_REQUEST, to whoever sent the count
    assert (out.msgid, out.fields["seq"], out.peer) == (MISSION_REQUEST, 0, PEER)
    assert mm.state is State.GETLIST
    out = only(mm.handle(MISSION_ITEM_INT, item(0, current=1), GCS, PEER, 1.1))
    assert (out.msgid, out.fields["seq"]) == (MISSION_REQUEST_INT, 1)  # follows the partner
    only(mm.handle(MISSION_ITEM_INT, item(1), GCS, PEER, 1.2))
    ack = only(mm.handle(MISSION_ITEM_INT, item(2, z=30.0), GCS, PEER, 1.3))
    assert (ack.msgid, ack.fields["type"], ack.fields["mission_type"]) == (MISSION_ACK, ACCEPTED,
                                                                           MISSION)
    assert mm.state is State.IDLE
    assert [it.seq for it in mm.mission] == [0, 1, 2]
    assert mm.mission[0].x == pytest.approx(47.397742) and mm.mission[2].z == 30.0
    assert mm.version == 1 and mm.current_seq == 0


def test_a_partner_refusing_float_requests_gets_int_requests() -> None:
    """MAVSDK answers MISSION_REQUEST with MISSION_ACK UNSUPPORTED; PX4 switches to INT."""
    mm = MissionManager()
    mm.handle(MISSION_COUNT, count(1), GCS, PEER, 1.0)
    out = only(mm.handle(MISSION_ACK, {"target_system": 1, "target_component": 1,
                                       "type": UNSUPPORTED, "mission_type": 0}, GCS, PEER, 1.1))
    assert (out.msgid, out.fields["seq"]) == (MISSION_REQUEST_INT, 0)


def test_a_lost_item_is_requested_again_after_the_retry_timeout() -> None:
    mm = MissionManager()
    mm.handle(MISSION_COUNT, count(2), GCS, PEER, 1.0)
    mm.handle(MISSION_ITEM_INT, item(0), GCS, PEER, 1.0)
    assert mm.tick(1.2) == []  # < 0.25 s: nothing yet
    out = only(mm.tick(1.3))
    assert (out.msgid, out.fields["seq"]) == (MISSION_REQUEST_INT, 1)


def test_a_silent_upload_times_out_after_five_seconds_and_keeps_the_old_mission() -> None:
    mm = MissionManager()
    assert upload(mm, [item(0)]).fields["type"] == ACCEPTED
    mm.handle(MISSION_COUNT, count(2), GCS, PEER, 10.0)
    mm.handle(MISSION_ITEM_INT, item(0, z=99.0), GCS, PEER, 10.0)
    t = 10.0
    texts: list[str] = []
    while mm.state is not State.IDLE and t < 20.0:
        t += 0.1
        texts += [o.fields["text"] for o in mm.tick(t) if o.msgid == STATUSTEXT]
    assert texts == ["Operation timeout"]
    assert t == pytest.approx(15.1, abs=0.11)
    assert [it.z for it in mm.mission] == [10.0]


def test_download_sends_count_then_the_requested_items() -> None:
    mm = MissionManager()
    upload(mm, [item(0, current=1), item(1, command=21, z=0.0)])
    c = only(mm.handle(REQUEST_LIST, {"target_system": 1, "target_component": 1,
                                      "mission_type": 0}, GCS, PEER, 2.0))
    assert (c.msgid, c.fields["count"]) == (MISSION_COUNT, 2)
    i0 = only(mm.handle(MISSION_REQUEST_INT, {"target_system": 1, "target_component": 1,
                                              "seq": 0, "mission_type": 0}, GCS, PEER, 2.1))
    assert (i0.msgid, i0.fields["x"], i0.fields["frame"], i0.fields["current"]) == \
        (MISSION_ITEM_INT, 473977420, 6, 1)
    # the float request gets the float item (degrees, non-INT frame)
    i1 = only(mm.handle(MISSION_REQUEST, {"target_system": 1, "target_component": 1,
                                          "seq": 1, "mission_type": 0}, GCS, PEER, 2.2))
    assert (i1.msgid, i1.fields["command"], i1.fields["frame"]) == (MISSION_ITEM, 21, 3)
    assert i1.fields["x"] == pytest.approx(47.397742)
    assert mm.handle(MISSION_ACK, {"target_system": 1, "target_component": 1, "type": 0,
                                   "mission_type": 0}, GCS, PEER, 2.3) == []
    assert mm.state is State.IDLE


def test_download_of_an_unexpected_item_is_refused() -> None:
    mm = MissionManager()
    upload(mm, [item(0), item(1)])
    mm.handle(REQUEST_LIST, {"target_system": 1, "target_component": 1, "mission_type": 0},
              GCS, PEER, 2.0)
    out = mm.handle(MISSION_REQUEST_INT, {"target_system": 1, "target_component": 1, "seq": 1,
                                          "mission_type": 0}, GCS, PEER, 2.1)
    assert (out[0].msgid, out[0].fields["type"]) == (MISSION_ACK, ERROR)
    assert out[1].fields["text"] == "WPM: REJ. CMD: Req. WP was unexpected"


def test_clear_all_set_current_and_count_zero() -> None:
    mm = MissionManager()
    upload(mm, [item(0), item(1), item(2)])
    cur = only(mm.handle(SET_CURRENT, {"target_system": 1, "target_component": 1, "seq": 2},
                         GCS, PEER, 3.0))
    assert (cur.msgid, cur.fields["seq"], cur.fields["total"]) == (MISSION_CURRENT, 2, 3)
    bad = only(mm.handle(SET_CURRENT, {"target_system": 1, "target_component": 1, "seq": 3},
                         GCS, PEER, 3.0))
    assert bad.fields["text"] == "WPM: WP CURR CMD: Not in list"
    ack = only(mm.handle(CLEAR_ALL, {"target_system": 1, "target_component": 1,
                                     "mission_type": 0}, GCS, PEER, 3.1))
    assert (ack.msgid, ack.fields["type"]) == (MISSION_ACK, ACCEPTED)
    assert mm.mission == () and mm.current_message().fields["total"] == 0xFFFF
    upload(mm, [item(0)])
    assert only(mm.handle(MISSION_COUNT, count(0), GCS, PEER, 4.0)).fields["type"] == ACCEPTED
    assert mm.mission == ()


def test_geofence_and_rally_points_are_stored_apart_from_the_mission() -> None:
    mm = MissionManager()
    upload(mm, [item(0)])
    polygon = [item(i, 5001, 5, param1=4, mission_type=FENCE) for i in range(4)]
    assert upload(mm, polygon, mission_type=FENCE).fields == {
        "target_system": 255, "target_component": 190, "type": ACCEPTED, "mission_type": FENCE}
    assert upload(mm, [item(0, 5100, 5, mission_type=RALLY)],
                  mission_type=RALLY).fields["type"] == ACCEPTED
    assert len(mm.stores[FENCE]) == 4 and len(mm.stores[RALLY]) == 1 and len(mm.mission) == 1
    c = only(mm.handle(REQUEST_LIST, {"target_system": 1, "target_component": 1,
                                      "mission_type": FENCE}, GCS, PEER, 2.0))
    assert (c.fields["count"], c.fields["mission_type"]) == (4, FENCE)


@pytest.mark.parametrize(("items", "mission_type", "result"), [
    ([item(0, 5001, 5, param1=2, mission_type=FENCE)], FENCE, ERROR),  # < 3 vertices
    ([item(0, 5003, 5)], MISSION, ERROR),            # a geofence item in a mission
    ([item(0, 5100, 5)], MISSION, ERROR),            # a rally point in a mission
    ([item(0, 31000)], MISSION, UNSUPPORTED),        # unknown command
    ([item(0, frame=1)], MISSION, UNSUPPORTED_FRAME),  # MAV_FRAME_LOCAL_NED
    ([item(0, 201, param1=4)], MISSION, INVALID_PARAM1),  # DO_SET_ROI, ROI_TARGET
    ([item(0, mission_type=FENCE)], MISSION, ERROR),  # item of another type
])
def test_refused_items_get_px4s_mission_result(items: list[dict[str, Any]], mission_type: int,
                                                result: int) -> None:
    mm = MissionManager()
    upload(mm, [item(0)])
    ack = upload(mm, items, mission_type=mission_type)
    assert (ack.msgid, ack.fields["type"]) == (MISSION_ACK, result)
    assert len(mm.mission) == 1 and mm.stores[FENCE] == ()


def test_too_many_items_is_no_space() -> None:
    mm = MissionManager()
    ack = only(mm.handle(MISSION_COUNT, count(65, FENCE), GCS, PEER, 1.0))
    assert (ack.fields["type"], ack.fields["mission_type"]) == (NO_SPACE, FENCE)
    assert mm.state is State.IDLE


def test_a_repeated_last_item_is_acked_again_and_cancel_ends_an_upload() -> None:
    mm = MissionManager()
    upload(mm, [item(0), item(1)])
    again = only(mm.handle(MISSION_ITEM_INT, item(1), GCS, PEER, 2.0))
    assert (again.msgid, again.fields["type"]) == (MISSION_ACK, ACCEPTED)
    mm.handle(MISSION_COUNT, count(2), GCS, PEER, 3.0)
    mm.handle(MISSION_ACK, {"target_system": 1, "target_component": 1,
                            "type": OPERATION_CANCELLED, "mission_type": 0}, GCS, PEER, 3.1)
    assert mm.state is State.IDLE and len(mm.mission) == 2


def test_messages_for_another_system_or_from_another_partner_are_not_taken() -> None:
    mm = MissionManager()
    assert mm.handle(MISSION_COUNT, {**count(1), "target_system": 2}, GCS, PEER, 1.0) == []
    mm.handle(MISSION_COUNT, count(2), GCS, PEER, 1.0)
    other = mm.handle(MISSION_COUNT, count(1), (254, 1), "other", 1.1)
    assert [(o.msgid, o.fields["type"], o.peer) for o in other] == [(MISSION_ACK, ERROR, "other")]
    out = mm.handle(MISSION_ITEM_INT, item(0), (254, 1), "other", 1.2)
    assert [o.fields["text"] for o in out] == ["REJ. MIS ITEM: partner id mismatch"]
    assert mm.state is State.GETLIST and mm.transfer_seq == 0
