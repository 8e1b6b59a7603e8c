"""One-pass summary of a tlog: duration, vehicles, mode/arming timeline, rates, gaps, skips.

``summarize_tlog(reader) -> dict`` (JSON-ready). Times in the timeline are seconds from the
first record; ``t_unix_s`` fields are absolute. ``vehicles[].vehicle_clock_s`` is the span
(max - min) of the vehicle's own clock (time_boot_ms of its state messages): for a lockstep
flight recorded with wall-clock stamps it is the simulated duration.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from pymavlink import mavutil

from quadinv_mav.logs.messages import REPLAY_MESSAGES
from quadinv_mav.logs.tlog_reader import TlogReader
from quadinv_mav.mavlink.codec import Codec, CodecError

MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_TYPE_GCS = 6
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1


def replay_msgids(codec: Codec) -> set[int]:
    """The message ids of :data:`REPLAY_MESSAGES` that ``codec``'s dialect defines."""
    out = set()
    for name in REPLAY_MESSAGES:
        try:
            out.add(codec.msgid(name))
        except CodecError:  # a dialect without the message simply lacks it
            continue
    return out


def _enum_name(codec: Codec, enum: str, value: int) -> str:
    import importlib
    mod = importlib.import_module(f"pymavlink.dialects.v20.{codec.dialect}")
    entry = mod.enums.get(enum, {}).get(value)
    return entry.name.removeprefix(enum + "_") if entry is not None else str(value)


def mode_name(autopilot: int, mav_type: int, base_mode: int, custom_mode: int) -> str:
    """Flight mode name from a HEARTBEAT (PX4 and ArduPilot mappings of pymavlink)."""
    if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"base_mode {base_mode}"
    if autopilot == MAV_AUTOPILOT_PX4:
        return str(mavutil.interpret_px4_mode(base_mode, custom_mode))
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        mapping = mavutil.mode_mapping_bynumber(mav_type) or {}
        return str(mapping.get(custom_mode, f"mode {custom_mode}"))
    return f"custom {custom_mode}"


def _firmware(values: tuple[Any, ...], names: tuple[str, ...]) -> str:
    v = dict(zip(names, values, strict=True))
    sw = int(v.get("flight_sw_version", 0))
    major, minor, patch, kind = sw >> 24 & 0xFF, sw >> 16 & 0xFF, sw >> 8 & 0xFF, sw & 0xFF
    kinds = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}
    return f"{major}.{minor}.{patch} {kinds.get(kind, kind)}"


def summarize_tlog(reader: TlogReader, *, text_limit: int = 20) -> dict[str, Any]:
    """Read ``reader`` once (decoding the replay messages) and summarise it."""
    codec = reader.codec
    wanted = replay_msgids(codec)
    reader.decode = wanted
    ids = {name: codec.msgid(name) for name in ("HEARTBEAT", "AUTOPILOT_VERSION", "STATUSTEXT")}
    hb_names = codec.fieldnames(ids["HEARTBEAT"])
    i_type, i_ap, i_base, i_custom = (hb_names.index(f) for f in (
        "type", "autopilot", "base_mode", "custom_mode"))
    av_names = codec.fieldnames(ids["AUTOPILOT_VERSION"])
    vehicles: dict[tuple[int, int], dict[str, Any]] = {}
    per_source: Counter[tuple[int, int]] = Counter()
    first_t: dict[int, int] = {}
    last_t: dict[int, int] = {}
    timeline: list[dict[str, Any]] = []
    state: dict[tuple[int, int], tuple[bool, str]] = {}
    texts: list[dict[str, Any]] = []
    t0: int | None = None
    hb, av, stx = ids["HEARTBEAT"], ids["AUTOPILOT_VERSION"], ids["STATUSTEXT"]
    # the vehicle's own clock: time_boot_ms of its state messages, per source
    boot_idx = {codec.msgid(n): codec.fieldnames(codec.msgid(n)).index("time_boot_ms")
                for n in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED")}
    boot: dict[tuple[int, int], list[int]] = {}
    for t, msgid, sysid, compid, _seq, values, _ver, _off in reader.records():
        if t0 is None:
            t0 = t
        src = (sysid, compid)
        per_source[src] += 1
        if msgid not in first_t:
            first_t[msgid] = t
        last_t[msgid] = t
        if values is None:
            continue
        bi = boot_idx.get(msgid)
        if bi is not None:
            ms = values[bi]
            b = boot.get(src)
            if b is None:
                boot[src] = [ms, ms]  # min, max
            elif ms < b[0]:
                b[0] = ms
            elif ms > b[1]:
                b[1] = ms
            continue
        if msgid == hb:
            ap, typ = values[i_ap], values[i_type]
            veh = vehicles.get(src)
            if veh is None:
                veh = vehicles[src] = {
                    "sysid": sysid, "compid": compid,
                    "autopilot": _enum_name(codec, "MAV_AUTOPILOT", ap),
                    "type": _enum_name(codec, "MAV_TYPE", typ), "firmware": None,
                    "heartbeats": 0, "_ap": ap}
            elif veh["autopilot"] is None:  # AUTOPILOT_VERSION came first
                veh["autopilot"] = _enum_name(codec, "MAV_AUTOPILOT", ap)
                veh["type"] = _enum_name(codec, "MAV_TYPE", typ)
            veh["heartbeats"] += 1
            if ap != MAV_AUTOPILOT_INVALID and typ != MAV_TYPE_GCS:
                armed = bool(values[i_base] & MAV_MODE_FLAG_SAFETY_ARMED)
                mode = mode_name(ap, typ, values[i_base], values[i_custom])
                if state.get(src) != (armed, mode):
                    state[src] = (armed, mode)
                    timeline.append({"t_s": round((t - t0) / 1e6, 3), "sysid": sysid,
                                     "compid": compid, "armed": armed, "mode": mode})
        elif msgid == av:
            fw = _firmware(values, av_names)
            vehicles.setdefault(src, {"sysid": sysid, "compid": compid, "autopilot": None,
                                      "type": None, "heartbeats": 0, "_ap": None})["firmware"] = fw
        elif msgid == stx and len(texts) < text_limit:
            texts.append({"t_s": round((t - t0) / 1e6, 3), "sysid": sysid, "text": values[1]})
    st = reader.stats
    for src, veh in vehicles.items():
        veh.pop("_ap", None)
        veh["messages"] = per_source[src]
        if src in boot:
            veh["vehicle_clock_s"] = round((boot[src][1] - boot[src][0]) / 1e3, 3)
        if veh["firmware"] is None:  # ArduPilot announces itself in STATUSTEXT
            for tx in texts:
                if tx["sysid"] == src[0] and any(k in tx["text"] for k in (
                        "ArduCopter", "APM:Copter", "ArduPlane", "PX4")):
                    veh["firmware"] = tx["text"]
                    break
    by_type = {codec.name(k): v for k, v in sorted(st.by_msgid.items(), key=lambda kv: -kv[1])}
    rates = {}
    for k, v in st.by_msgid.items():
        span = (last_t[k] - first_t[k]) / 1e6
        rates[codec.name(k)] = round((v - 1) / span, 2) if span > 0 and v > 1 else None
    span_s = ((st.t_max_us or 0) - (st.t_min_us or 0)) / 1e6
    return {
        "file": str(reader.path) if reader.path else None,
        "bytes": st.bytes_total,
        "messages": st.messages,
        "by_type": by_type,
        "rates_hz": rates,
        "skipped": dict(st.skipped),
        "unknown_msgids": {str(k): v for k, v in st.unknown.items()},
        "bad_crc_by_type": {codec.name(k): v for k, v in st.bad_crc_by_msgid.items()},
        "signed": st.signed,
        "mavlink1": st.v1,
        "mavlink2": st.v2,
        "duration_s": round(span_s, 3),
        "first_to_last_s": round(((st.t_last_us or 0) - (st.t_first_us or 0)) / 1e6, 3),
        "t_start_unix_s": (st.t_min_us or 0) / 1e6,
        "vehicles": sorted(vehicles.values(), key=lambda v: (v["sysid"], v["compid"])),
        "timeline": timeline,
        "gaps": [{"t_s": round((a - (t0 or a)) / 1e6, 3), "length_s": round((b - a) / 1e6, 3)}
                 for a, b in st.gaps],
        "time_jumps_back": [{"offset": off, "back_s": round((a - b) / 1e6, 3)}
                            for off, a, b in st.time_jumps],
        "time_backwards": st.time_backwards,
        "time_outliers": len(st.time_outliers),
        "time_outlier_offsets": [off for off, _ in st.time_outliers[:20]],
        "statustext": texts,
    }
