"""Recorded telemetry of one vehicle as sampled channels, from a .tlog or a .ulg.

``Telemetry`` holds, per channel, sample times ``t_s`` (seconds from the log's first record;
tlog: record time, ulog: ``timestamp``) and values in PX4 frames (NED / FRD, rad, m, m/s):

* ``pos_ned_m`` / ``vel_ned_m_s``: LOCAL_POSITION_NED, else GLOBAL_POSITION_INT about its first
  fix (``frames.geodetic_to_local_ned``); ulog ``vehicle_local_position``
* ``euler_rad`` (roll, pitch, yaw ZYX) and ``omega_frd_rad_s``: ATTITUDE, else
  ATTITUDE_QUATERNION; ulog ``vehicle_attitude`` (+ ``vehicle_angular_velocity``)
* ``att_target``: ATTITUDE_TARGET (q -> euler, body rates, thrust 0..1); ulog
  ``vehicle_attitude_setpoint`` + ``vehicle_rates_setpoint``
* ``pos_target_ned_m``: POSITION_TARGET_LOCAL_NED; ulog ``vehicle_local_position_setpoint``
* ``servo``: SERVO_OUTPUT_RAW servo1..8 (PWM us); ulog ``actuator_outputs`` (as logged)
* ``armed``: HEARTBEAT base_mode armed bit; ulog ``vehicle_status.arming_state == 2``
* ``sent_rates_frd_rad_s`` / ``sent_thrust``: SET_ATTITUDE_TARGET an offboard client sent to the
  vehicle (our ``fly`` tlogs record them), any source
* ``accel_frd_m_s2``: HIGHRES_IMU specific force; ulog ``sensor_combined``
* ``hover_thrust_px4``: ulog ``hover_thrust_estimate`` (PX4's own, valid samples only)

A tlog whose time jumps back by more than 1 s holds overlapping recordings: the segment with
the most position and attitude samples is used (``segments``, ``segment``).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadinv_mav import frames
from quadinv_mav.errors import LogFormatError
from quadinv_mav.logs.tlog_reader import TlogReader
from quadinv_mav.mavlink.codec import Codec

Channel = tuple[np.ndarray, np.ndarray]
"""(t_s of shape (N,), values of shape (N, k))."""


@dataclass
class Telemetry:
    source: str
    vehicle: str
    pos_ned_m: Channel | None = None
    vel_ned_m_s: Channel | None = None
    euler_rad: Channel | None = None
    omega_frd_rad_s: Channel | None = None
    att_target_euler_rad: Channel | None = None
    att_target_rates_frd_rad_s: Channel | None = None
    att_target_thrust: Channel | None = None
    pos_target_ned_m: Channel | None = None
    servo: Channel | None = None
    armed: Channel | None = None
    sent_rates_frd_rad_s: Channel | None = None
    """SET_ATTITUDE_TARGET body rates an offboard client sent (e.g. our ``fly``)."""
    sent_thrust: Channel | None = None
    accel_frd_m_s2: Channel | None = None
    """Specific force, body FRD (HIGHRES_IMU; ulog ``sensor_combined``)."""
    hover_thrust_px4: Channel | None = None
    """PX4's own hover-thrust estimate (ulog ``hover_thrust_estimate``, where it is valid)."""
    t0_unix_s: float = 0.0
    notes: list[str] = field(default_factory=list)

    def has_state(self) -> bool:
        return all(c is not None and len(c[0]) >= 2 for c in (
            self.pos_ned_m, self.vel_ned_m_s, self.euler_rad, self.omega_frd_rad_s))


def _channel(rows: list[tuple[float, ...]]) -> Channel | None:
    if not rows:
        return None
    a = np.asarray(rows, dtype=float)
    order = np.argsort(a[:, 0], kind="stable")
    a = a[order]
    keep = np.all(np.isfinite(a), axis=1)
    a = a[keep]
    if len(a) == 0:
        return None
    return a[:, 0], a[:, 1:]


# --- tlog ------------------------------------------------------------------------------------

_TLOG_TYPES = ("HEARTBEAT", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ATTITUDE",
               "ATTITUDE_QUATERNION", "ATTITUDE_TARGET", "POSITION_TARGET_LOCAL_NED",
               "SERVO_OUTPUT_RAW", "SET_ATTITUDE_TARGET", "HIGHRES_IMU")


def telemetry_from_tlog(path: str | Path | bytes, *, dialect: str = "all",
                        progress: Any = None) -> Telemetry:
    """Extract the vehicle's channels from a tlog (see module docstring)."""
    codec = Codec(dialect)
    ids = {name: codec.msgid(name) for name in _TLOG_TYPES}
    idx = {name: {f: i for i, f in enumerate(codec.fieldnames(m))} for name, m in ids.items()}
    reader = TlogReader(path, codec=codec, decode=set(ids.values()), progress=progress)
    # rows per segment per kind; a segment starts at every backwards time jump over 1 s
    segs: list[dict[str, list[tuple[float, ...]]]] = [{}]
    counts: list[Counter[int]] = [Counter()]
    t_first: int | None = None
    last = -1
    hb = ids["HEARTBEAT"]
    vehicle_src: Counter[tuple[int, int]] = Counter()
    records = []
    for t, msgid, sysid, compid, _s, values, _v, _o in reader.records():
        if t_first is None:
            t_first = t
        if values is None:
            continue
        if last >= 0 and t < last - 1_000_000:
            segs.append({})
            counts.append(Counter())
        last = t
        if msgid == hb and values[idx["HEARTBEAT"]["autopilot"]] != 8 and values[
                idx["HEARTBEAT"]["type"]] != 6:
            vehicle_src[(sysid, compid)] += 1
        counts[-1][msgid] += 1
        records.append((len(segs) - 1, t, msgid, (sysid, compid), values))
    if t_first is None:
        label = "<bytes>" if isinstance(path, bytes) else str(path)
        raise LogFormatError(f"{label}: no MAVLink message could be read")
    # the autopilot: the source whose HEARTBEAT says so (a companion may share its sysid)
    source = vehicle_src.most_common(1)[0][0] if vehicle_src else None
    att_ids = (ids["ATTITUDE"], ids["ATTITUDE_QUATERNION"])
    pos_ids = (ids["LOCAL_POSITION_NED"], ids["GLOBAL_POSITION_INT"])
    best = max(range(len(segs)), key=lambda i: min(
        sum(counts[i][m] for m in att_ids), sum(counts[i][m] for m in pos_ids)))
    tel = Telemetry(source=str(path) if not isinstance(path, bytes) else "<bytes>",
                    vehicle=(f"sysid {source[0]} compid {source[1]}" if source is not None
                             else "unknown"),
                    t0_unix_s=t_first / 1e6)
    if len(segs) > 1:
        tel.notes.append(f"{len(segs)} overlapping time segments; using segment {best}")
    rows: dict[str, list[tuple[float, ...]]] = {k: [] for k in (
        "lpos", "gpos", "att", "attq", "tgt", "ptgt", "servo", "armed", "sent", "imu")}
    I = idx
    lp, gp, at, aq = (I["LOCAL_POSITION_NED"], I["GLOBAL_POSITION_INT"], I["ATTITUDE"],
                      I["ATTITUDE_QUATERNION"])
    tg, pt, sv, hbi = (I["ATTITUDE_TARGET"], I["POSITION_TARGET_LOCAL_NED"],
                       I["SERVO_OUTPUT_RAW"], I["HEARTBEAT"])
    name_of = {v: k for k, v in ids.items()}
    clock: list[tuple[float, float]] = []  # (record time, vehicle time_boot) pairs
    sat = I["SET_ATTITUDE_TARGET"]
    for seg, t, msgid, src, v in records:
        if seg != best:
            continue
        ts = (t - t_first) / 1e6
        name = name_of[msgid]
        if name == "SET_ATTITUDE_TARGET":  # sent by a client, to the vehicle
            if source is None or v[sat["target_system"]] in (0, source[0]):
                rows["sent"].append((ts, v[sat["body_roll_rate"]], v[sat["body_pitch_rate"]],
                                     v[sat["body_yaw_rate"]], v[sat["thrust"]]))
            continue
        if source is not None and src != source:
            continue
        if name in ("LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION"):
            clock.append((ts, v[I[name]["time_boot_ms"]] * 1e-3))
        if name == "LOCAL_POSITION_NED":
            rows["lpos"].append((ts, v[lp["x"]], v[lp["y"]], v[lp["z"]], v[lp["vx"]],
                                 v[lp["vy"]], v[lp["vz"]]))
        elif name == "GLOBAL_POSITION_INT":
            if v[gp["lat"]] == 0 and v[gp["lon"]] == 0:
                continue  # no fix
            rows["gpos"].append((ts, v[gp["lat"]] * 1e-7, v[gp["lon"]] * 1e-7,
                                 v[gp["relative_alt"]] * 1e-3, v[gp["vx"]] * 0.01,
                                 v[gp["vy"]] * 0.01, v[gp["vz"]] * 0.01))
        elif name == "ATTITUDE":
            rows["att"].append((ts, v[at["roll"]], v[at["pitch"]], v[at["yaw"]],
                                v[at["rollspeed"]], v[at["pitchspeed"]], v[at["yawspeed"]]))
        elif name == "ATTITUDE_QUATERNION":
            q = (v[aq["q1"]], v[aq["q2"]], v[aq["q3"]], v[aq["q4"]])
            try:
                e = frames.q_ned_frd_to_euler_zyx(frames.quat_normalize(q))
            except ValueError:
                continue
            rows["attq"].append((ts, *e, v[aq["rollspeed"]], v[aq["pitchspeed"]],
                                 v[aq["yawspeed"]]))
        elif name == "ATTITUDE_TARGET":
            q = tuple(v[tg["q"]])
            try:
                e = frames.q_ned_frd_to_euler_zyx(frames.quat_normalize(q))
            except ValueError:
                e = (float("nan"),) * 3
            rows["tgt"].append((ts, *e, v[tg["body_roll_rate"]], v[tg["body_pitch_rate"]],
                                v[tg["body_yaw_rate"]], v[tg["thrust"]]))
        elif name == "POSITION_TARGET_LOCAL_NED":
            rows["ptgt"].append((ts, v[pt["x"]], v[pt["y"]], v[pt["z"]]))
        elif name == "SERVO_OUTPUT_RAW":
            rows["servo"].append((ts, *(v[sv[f"servo{i}_raw"]] for i in range(1, 9))))
        elif name == "HEARTBEAT":
            rows["armed"].append((ts, float(bool(v[hbi["base_mode"]] & 128))))
        elif name == "HIGHRES_IMU":
            im = I["HIGHRES_IMU"]
            rows["imu"].append((ts, v[im["xacc"]], v[im["yacc"]], v[im["zacc"]]))
    if rows["lpos"]:
        c = _channel(rows["lpos"])
        if c is not None:
            tel.pos_ned_m, tel.vel_ned_m_s = (c[0], c[1][:, :3]), (c[0], c[1][:, 3:])
    elif rows["gpos"]:
        c = _channel(rows["gpos"])
        if c is not None:
            lat0, lon0, alt0 = c[1][0, 0], c[1][0, 1], c[1][0, 2]
            ned = np.array([frames.geodetic_to_local_ned(a, b, h, lat0, lon0, alt0)
                            for a, b, h in c[1][:, :3]])
            tel.pos_ned_m, tel.vel_ned_m_s = (c[0], ned), (c[0], c[1][:, 3:])
            tel.notes.append("no LOCAL_POSITION_NED: position from GLOBAL_POSITION_INT")
    att = _channel(rows["att"] or rows["attq"])
    if att is not None:
        tel.euler_rad, tel.omega_frd_rad_s = (att[0], att[1][:, :3]), (att[0], att[1][:, 3:])
    tgt = _channel([r for r in rows["tgt"] if np.isfinite(r[1])])
    if tgt is not None:
        tel.att_target_euler_rad = (tgt[0], tgt[1][:, :3])
        tel.att_target_rates_frd_rad_s = (tgt[0], tgt[1][:, 3:6])
        tel.att_target_thrust = (tgt[0], tgt[1][:, 6:7])
    tel.pos_target_ned_m = _channel(rows["ptgt"])
    tel.servo = _channel(rows["servo"])
    tel.armed = _channel(rows["armed"])
    sent = _channel(rows["sent"])
    if sent is not None:
        tel.sent_rates_frd_rad_s, tel.sent_thrust = (sent[0], sent[1][:, :3]), (sent[0],
                                                                               sent[1][:, 3:])
    tel.accel_frd_m_s2 = _channel(rows["imu"])
    _vehicle_clock(tel, clock)
    return tel


CLOCK_RATIO_OK = (0.8, 1.25)


def _vehicle_clock(tel: Telemetry, pairs: list[tuple[float, float]]) -> None:
    """Put every channel on the vehicle's clock when the record times are not real time.

    A lockstep emulator runs many times faster (or slower) than the wall clock that stamps the
    records: then the vehicle's own time_boot_ms (of LOCAL_POSITION_NED / ATTITUDE*) is the
    time axis, and every record time is mapped onto it by interpolation. Real logs, whose
    record times advance like time_boot_ms, keep their record times.
    """
    if len(pairs) < 10:
        return
    a = np.asarray(sorted(pairs))
    rec, boot = a[:, 0], a[:, 1]
    span_rec, span_boot = rec[-1] - rec[0], boot[-1] - boot[0]
    if span_rec <= 0 or span_boot <= 0:
        return
    ratio = span_boot / span_rec
    if CLOCK_RATIO_OK[0] <= ratio <= CLOCK_RATIO_OK[1]:
        return
    if np.any(np.diff(boot) < -0.5):
        tel.notes.append(f"record times run at {ratio:.2f}x the vehicle clock, which resets: "
                         "record times kept")
        return
    boot = np.maximum.accumulate(boot)

    def remap(ch: Channel | None) -> Channel | None:
        if ch is None:
            return None
        return rec[0] + np.interp(ch[0], rec, boot) - boot[0], ch[1]

    for name in ("pos_ned_m", "vel_ned_m_s", "euler_rad", "omega_frd_rad_s",
                 "att_target_euler_rad", "att_target_rates_frd_rad_s", "att_target_thrust",
                 "pos_target_ned_m", "servo", "armed", "sent_rates_frd_rad_s", "sent_thrust",
                 "accel_frd_m_s2"):
        setattr(tel, name, remap(getattr(tel, name)))
    tel.notes.append(f"record times run at {1 / ratio:.2f}x the vehicle clock (lockstep?): "
                     "time axis = the vehicle's time_boot_ms")


# --- ulog ------------------------------------------------------------------------------------

ULOG_TOPICS = ("vehicle_local_position", "vehicle_attitude", "vehicle_angular_velocity",
               "vehicle_attitude_setpoint", "vehicle_rates_setpoint",
               "vehicle_local_position_setpoint", "actuator_outputs", "vehicle_status",
               "vehicle_thrust_setpoint", "sensor_combined", "hover_thrust_estimate")
"""The topics :func:`telemetry_from_ulog` reads (pyulog loads no others)."""


def _topic(ulog: Any, name: str) -> Any:
    ds = [d for d in ulog.data_list if d.name == name]
    return min(ds, key=lambda d: d.multi_id) if ds else None


def telemetry_from_ulog(path: str | Path, progress: Any = None) -> Telemetry:
    """Extract the vehicle's channels from a PX4 ULog through pyulog."""
    from quadinv_mav.logs.ulog import open_ulog

    ulog = open_ulog(path, progress, topics=list(ULOG_TOPICS))  # only these in memory
    t0 = ulog.start_timestamp
    tel = Telemetry(source=str(path), vehicle=str(ulog.msg_info_dict.get("ver_hw", "PX4")),
                    t0_unix_s=0.0)
    if ulog.file_corruption:
        tel.notes.append("pyulog reports file corruption (some data skipped)")

    def ts(d: Any) -> np.ndarray:
        return (np.asarray(d.data["timestamp"], dtype=float) - t0) / 1e6

    def cols(d: Any, *names: str) -> np.ndarray:
        return np.column_stack([np.asarray(d.data[n], dtype=float) for n in names])

    lp = _topic(ulog, "vehicle_local_position")
    if lp is not None:
        tel.pos_ned_m = (ts(lp), cols(lp, "x", "y", "z"))
        tel.vel_ned_m_s = (ts(lp), cols(lp, "vx", "vy", "vz"))
    va = _topic(ulog, "vehicle_attitude")
    if va is not None:
        q = cols(va, "q[0]", "q[1]", "q[2]", "q[3]")
        eul = np.array([frames.q_ned_frd_to_euler_zyx(tuple(r)) for r in q])
        tel.euler_rad = (ts(va), eul)
        if "rollspeed" in va.data:
            tel.omega_frd_rad_s = (ts(va), cols(va, "rollspeed", "pitchspeed", "yawspeed"))
    av = _topic(ulog, "vehicle_angular_velocity")
    if av is not None:
        tel.omega_frd_rad_s = (ts(av), cols(av, "xyz[0]", "xyz[1]", "xyz[2]"))
    sp = _topic(ulog, "vehicle_attitude_setpoint")
    if sp is not None:
        qd = cols(sp, "q_d[0]", "q_d[1]", "q_d[2]", "q_d[3]")
        tel.att_target_euler_rad = (ts(sp), np.array(
            [frames.q_ned_frd_to_euler_zyx(tuple(r)) if np.linalg.norm(r) > 0.5 else (np.nan,) * 3
             for r in qd]))
        # collective thrust magnitude: newer PX4 (the v1.12 and v1.15 logs here) logs the FRD
        # thrust vector (z < 0 lifts), older ones (the v1.6 log) a positive scalar
        thrust = (-cols(sp, "thrust_body[2]") if "thrust_body[2]" in sp.data
                  else cols(sp, "thrust"))
        tel.att_target_thrust = (ts(sp), thrust)
    rs = _topic(ulog, "vehicle_rates_setpoint")
    if rs is not None:
        tel.att_target_rates_frd_rad_s = (ts(rs), cols(rs, "roll", "pitch", "yaw"))
    ps = _topic(ulog, "vehicle_local_position_setpoint")
    if ps is not None:
        tel.pos_target_ned_m = (ts(ps), cols(ps, "x", "y", "z"))
    ao = _topic(ulog, "actuator_outputs")
    if ao is not None:
        tel.servo = (ts(ao), cols(ao, *(f"output[{i}]" for i in range(8))))
    if tel.att_target_thrust is None:
        ths = _topic(ulog, "vehicle_thrust_setpoint")
        if ths is not None:  # PX4 >= 1.13: the FRD thrust vector, z < 0 lifts
            tel.att_target_thrust = (ts(ths), -cols(ths, "xyz[2]"))
    sc = _topic(ulog, "sensor_combined")
    if sc is not None:
        tel.accel_frd_m_s2 = (ts(sc), cols(sc, "accelerometer_m_s2[0]", "accelerometer_m_s2[1]",
                                           "accelerometer_m_s2[2]"))
    he = _topic(ulog, "hover_thrust_estimate")
    if he is not None:
        ok = np.asarray(he.data["valid"]) > 0
        tel.hover_thrust_px4 = (ts(he)[ok], cols(he, "hover_thrust")[ok])
    vs = _topic(ulog, "vehicle_status")
    if vs is not None:
        tel.armed = (ts(vs), (np.asarray(vs.data["arming_state"]) == 2).astype(float)[:, None])
    return tel


def load_telemetry(path: str | Path, *, dialect: str = "all", progress: Any = None) -> Telemetry:
    """Telemetry of a .ulg (pyulog) or a .tlog."""
    if str(path).lower().endswith(".ulg"):
        return telemetry_from_ulog(path, progress)
    return telemetry_from_tlog(path, dialect=dialect, progress=progress)
