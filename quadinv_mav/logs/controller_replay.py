"""Controller replay: run the paper's controller offline on a recorded flight.

The state timeline (timeline.py) feeds ``DynamicInversionController.update`` at every grid
sample against a reference: the recorded trajectory smoothed and differentiated (default), or a
mission started at the first recorded position and yaw. Its output goes through the same
``rates`` mapping as ``fly`` (offboard/output.py) to body-rate commands (FRD) and normalized
thrust. The result compares, on the same grid, what the controller would have commanded, what
the autopilot commanded (ATTITUDE_TARGET / vehicle_attitude_setpoint, POSITION_TARGET_LOCAL_NED
/ vehicle_local_position_setpoint, SERVO_OUTPUT_RAW / actuator_outputs) and what the vehicle
did, and can draw a PNG figure.

The controller is open-loop here: the vehicle did not fly its commands, so differences measure
how its demands compare with the autopilot's on the same states, not how it would have flown.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from quadinv_mav import frames
from quadinv_mav.control.types import Reference, State
from quadinv_mav.errors import QuadinvError
from quadinv_mav.logs.telemetry import Telemetry, load_telemetry
from quadinv_mav.logs.timeline import StateTimeline, interp, recorded_reference, state_timeline


def _rms(a: np.ndarray) -> float | None:
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a * a))) if a.size else None


def _deg_rms(a: np.ndarray) -> float | None:
    """RMS in degrees of angle differences in rad (wrapped to +-pi); None if no finite value."""
    v = _rms(np.vectorize(frames.wrap_pi)(a)) if a.size else None
    return None if v is None else round(math.degrees(v), 3)


def _r(v: float | None, nd: int = 4) -> float | None:
    return None if v is None or not math.isfinite(v) else round(v, nd)


def run_controller(tl: StateTimeline, *, vehicle: Any, gains: Any, limits: Any = None,
                   mission: Any = None, offboard: Any = None) -> dict[str, np.ndarray]:
    """Controller outputs on the timeline's grid (arrays, SI units, frames in the keys)."""
    from quadinv_mav.control.controller import DynamicInversionController
    from quadinv_mav.offboard.output import RatesMapper
    from quadinv_mav.offboard.params import load_offboard_params

    ctrl = DynamicInversionController(vehicle, gains, limits)
    mapper = RatesMapper(vehicle, offboard or load_offboard_params())
    n = len(tl.t_s)
    out: dict[str, np.ndarray] = {k: np.full((n, w), np.nan) for k, w in (
        ("thrust_n", 1), ("thrust_norm", 1), ("tau_nm", 3), ("eta_d_rad", 3),
        ("omega_cmd_frd_rad_s", 3), ("euler_d_rad", 3), ("ref_pos_nwu_m", 3),
        ("saturated", 1))}
    if mission is None:
        ref = recorded_reference(tl)
        traj = None
    else:
        p0 = frames.nwu_to_ned(tuple(tl.pos_nwu_m[0]))
        traj = mission.trajectory(current_position_ned_m=p0, current_yaw_rad=tl.eta_rad[0, 2])
    t0 = tl.t_s[0]
    for k in range(n):
        t = float(tl.t_s[k] - t0)
        if traj is None:
            r = Reference(tuple(ref.pos[k]), tuple(ref.vel[k]), tuple(ref.acc[k]),
                          tuple(ref.jerk[k]), tuple(ref.snap[k]), float(ref.psi[k]),
                          float(ref.psi_dot[k]), float(ref.psi_ddot[k]))
        else:
            r = traj.reference_at(t)
        eta = tuple(tl.eta_rad[k])
        s = State(tuple(tl.pos_nwu_m[k]), tuple(tl.vel_nwu_m_s[k]), eta,
                  tuple(tl.eta_dot_rad_s[k]))
        try:
            o = ctrl.update(t, s, r)
        except QuadinvError:
            continue  # a state the controller refuses (e.g. non-finite): left NaN, counted
        sp = mapper.map(o, eta, tuple(tl.omega_frd_rad_s[k]))
        out["thrust_n"][k] = o.thrust_n
        out["thrust_norm"][k] = sp.thrust_norm
        out["tau_nm"][k] = o.tau_nm
        out["eta_d_rad"][k] = o.eta_d_rad
        out["omega_cmd_frd_rad_s"][k] = sp.omega_cmd_frd_rad_s
        q_d = frames.paper_angles_to_q_ned_frd(*o.eta_d_rad)
        out["euler_d_rad"][k] = frames.q_ned_frd_to_euler_zyx(q_d)
        out["ref_pos_nwu_m"][k] = r.pos_nwu_m
        out["saturated"][k] = float(sp.saturated or o.thrust_saturated or o.tilt_saturated)
    return out


def _tracking_err_m(pos_nwu_m: np.ndarray, ref_nwu_m: np.ndarray) -> np.ndarray:
    """|reference - position| where the reference is not below the lowest point the vehicle
    reached (the ground it stood on): a land segment's reference goes on below the ground
    until the flight detects the touchdown (offboard/ground.py), which is no tracking error."""
    ground_up = float(np.nanmin(pos_nwu_m[:, 2]))
    keep = ref_nwu_m[:, 2] >= ground_up - 0.01
    return np.asarray(np.linalg.norm(pos_nwu_m[keep] - ref_nwu_m[keep], axis=1))


def compare(tel: Telemetry, tl: StateTimeline, out: dict[str, np.ndarray]) -> dict[str, Any]:
    """Statistics of controller vs autopilot vs vehicle on the grid."""
    t = tl.t_s
    finite = np.all(np.isfinite(np.column_stack([out["thrust_n"], out["tau_nm"],
                                                 out["omega_cmd_frd_rad_s"]])), axis=1)
    res: dict[str, Any] = {
        "samples": len(t),
        "finite_fraction": round(float(finite.mean()), 4),
        "saturated_fraction": round(float(np.nanmean(out["saturated"])), 4),
        "thrust_norm_mean": _r(float(np.nanmean(out["thrust_norm"]))),
        "thrust_n_mean": _r(float(np.nanmean(out["thrust_n"]))),
        "tau_nm_rms": [_r(_rms(out["tau_nm"][:, i]), 5) for i in range(3)],
        "ref_tracking_rms_m": _r(_rms(_tracking_err_m(tl.pos_nwu_m, out["ref_pos_nwu_m"]))),
        "controller_vs_vehicle_roll_pitch_rms_deg": [
            _deg_rms(out["euler_d_rad"][:, i] - tl.euler_rad[:, i])
            for i in range(2)],
    }
    if tel.att_target_euler_rad is not None:
        tgt = interp(tel.att_target_euler_rad, t)
        res["autopilot_vs_vehicle_roll_pitch_rms_deg"] = [
            _deg_rms(tgt[:, i] - tl.euler_rad[:, i])
            for i in range(2)]
        res["controller_vs_autopilot_roll_pitch_rms_deg"] = [
            _deg_rms(out["euler_d_rad"][:, i] - tgt[:, i])
            for i in range(2)]
    if tel.att_target_rates_frd_rad_s is not None:
        rates = interp(tel.att_target_rates_frd_rad_s, t)
        res["controller_vs_autopilot_body_rate_rms_rad_s"] = [
            _r(_rms(out["omega_cmd_frd_rad_s"][:, i] - rates[:, i])) for i in range(3)]
    if tel.att_target_thrust is not None:
        thr = interp(tel.att_target_thrust, t)[:, 0]
        if not np.any(thr):
            res["autopilot_thrust_note"] = ("the autopilot's thrust target is 0 throughout the "
                                            "window (not filled in by this autopilot)")
        res["autopilot_thrust_mean"] = _r(float(np.mean(thr)))
        ok = np.isfinite(out["thrust_norm"][:, 0])
        if ok.sum() > 2 and np.std(thr[ok]) > 0 and np.std(out["thrust_norm"][ok, 0]) > 0:
            res["thrust_correlation"] = _r(float(np.corrcoef(thr[ok],
                                                             out["thrust_norm"][ok, 0])[0, 1]))
    if tel.sent_rates_frd_rad_s is not None and tel.sent_thrust is not None:
        sent_w = interp(tel.sent_rates_frd_rad_s, t)
        sent_t = interp(tel.sent_thrust, t)[:, 0]
        flying = sent_t > 0.05  # the client was commanding flight, not idling after landing
        res["controller_vs_sent_body_rate_rms_rad_s"] = [
            _r(_rms(out["omega_cmd_frd_rad_s"][flying, i] - sent_w[flying, i]), 5)
            for i in range(3)]
        res["controller_vs_sent_thrust_rms"] = _r(
            _rms(out["thrust_norm"][flying, 0] - sent_t[flying]), 5)
    ptg = _position_target_nwu(tel, t)
    if ptg is not None:
        ok = np.all(np.isfinite(ptg), axis=1)
        res["position_target_fraction"] = _r(float(ok.mean()))
        if ok.any():
            res["autopilot_position_target_vs_vehicle_rms_m"] = _r(_rms(np.linalg.norm(
                ptg[ok] - tl.pos_nwu_m[ok], axis=1)))
            res["reference_vs_autopilot_position_target_rms_m"] = _r(_rms(np.linalg.norm(
                out["ref_pos_nwu_m"][ok] - ptg[ok], axis=1)))
    if tel.servo is not None:
        sv = interp(tel.servo, t)
        active = [i for i in range(sv.shape[1]) if np.nanmax(sv[:, i]) > 0]
        if active:
            res["servo_outputs_mean"] = [_r(float(np.mean(sv[:, i])), 1) for i in active]
    return res


def _position_target_nwu(tel: Telemetry, t: np.ndarray) -> np.ndarray | None:
    """The autopilot's position target (POSITION_TARGET_LOCAL_NED / ULog
    vehicle_local_position_setpoint) on the grid, NWU m, (n, 3); NaN where it set none."""
    if tel.pos_target_ned_m is None:
        return None
    ts, v = tel.pos_target_ned_m
    grid = interp((ts, v), t)
    # a sample between a target and "no target" (NaN) is NaN: np.interp already gives that,
    # and beyond the ends it holds the first/last sample, NaN or not
    return np.array([frames.ned_to_nwu((float(a), float(b), float(c))) for a, b, c in grid])


def figure(path: Path, tel: Telemetry, tl: StateTimeline, out: dict[str, np.ndarray]) -> None:
    """Panels: position (vehicle, reference, autopilot target), roll/pitch (vehicle,
    controller, autopilot), normalized thrust (controller, autopilot), body-rate commands, and
    the servo / actuator outputs the autopilot commanded when the log has them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = tl.t_s
    sv = interp(tel.servo, t) if tel.servo is not None else None
    active = [] if sv is None else [i for i in range(sv.shape[1]) if np.nanmax(sv[:, i]) > 0]
    fig, ax = plt.subplots(5 if active else 4, 1, figsize=(10, 13 if active else 11),
                           sharex=True)
    ptg = _position_target_nwu(tel, t)
    for i, c in enumerate("xyz"):
        ax[0].plot(t, tl.pos_nwu_m[:, i], label=f"{c} recorded", color=f"C{i}")
        ax[0].plot(t, out["ref_pos_nwu_m"][:, i], "--", color=f"C{i}", label=f"{c} reference")
        if ptg is not None:
            ax[0].plot(t, ptg[:, i], ":", color=f"C{i}", label=f"{c} autopilot target")
    ax[0].set_ylabel("position NWU (m)")
    deg = 180.0 / math.pi
    tgt = interp(tel.att_target_euler_rad, t) if tel.att_target_euler_rad is not None else None
    for i, c in enumerate(("roll", "pitch")):
        ax[1].plot(t, deg * tl.euler_rad[:, i], color=f"C{i}", label=f"{c} vehicle")
        ax[1].plot(t, deg * out["euler_d_rad"][:, i], "--", color=f"C{i}",
                   label=f"{c} controller")
        if tgt is not None:
            ax[1].plot(t, deg * tgt[:, i], ":", color=f"C{i}", label=f"{c} autopilot")
    ax[1].set_ylabel("attitude (deg)")
    ax[2].plot(t, out["thrust_norm"][:, 0], label="controller")
    if tel.att_target_thrust is not None:
        ax[2].plot(t, interp(tel.att_target_thrust, t)[:, 0], label="autopilot ATTITUDE_TARGET")
    if tel.sent_thrust is not None:
        ax[2].plot(t, interp(tel.sent_thrust, t)[:, 0], ":", label="sent SET_ATTITUDE_TARGET")
    ax[2].set_ylabel("normalized thrust")
    rates = (interp(tel.att_target_rates_frd_rad_s, t)
             if tel.att_target_rates_frd_rad_s is not None else None)
    for i, c in enumerate(("p", "q", "r")):
        ax[3].plot(t, out["omega_cmd_frd_rad_s"][:, i], color=f"C{i}", label=f"{c} controller")
        if rates is not None:
            ax[3].plot(t, rates[:, i], ":", color=f"C{i}", label=f"{c} autopilot")
    ax[3].set_ylabel("body rate cmd FRD (rad/s)")
    if sv is not None and active:
        for i in active:
            ax[4].plot(t, sv[:, i], lw=0.8, label=f"output {i + 1}")
        ax[4].set_ylabel("autopilot outputs (as logged)")
    ax[-1].set_xlabel("time from log start (s)")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7, ncol=3, loc="upper right")
    fig.suptitle(f"controller replay: {Path(tel.source).name} ({tl.window})", fontsize=10)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=90)
    except OSError as exc:
        raise QuadinvError(f"cannot write figure {path}: {exc}") from None
    finally:
        plt.close(fig)


def _limits(path: Path) -> Any:
    """The ``[limits]`` table of a gains file, if it has one (else the defaults)."""
    import tomllib

    from quadinv_mav.control.limits import Limits, load_limits

    try:
        with open(path, "rb") as fh:
            has = "limits" in tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError):
        has = False
    return load_limits(path) if has else Limits()


def replay_controller(path: str | Path, *, rate_hz: float = 50.0,
                      mission: str | Path | None = None, vehicle: str | Path | None = None,
                      gains: str | Path | None = None,
                      plot: Path | None = None, dialect: str = "all",
                      progress: Any = None) -> dict[str, Any]:
    """Load a log, rebuild its state, run the controller, compare; optionally draw ``plot``."""
    from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
    from quadinv_mav.control.gains import gains_path, load_gains
    from quadinv_mav.control.mission import load_mission, mission_path

    veh = load_vehicle(vehicle_path(vehicle or "sih_quadx"))
    g_path = gains_path(gains) if gains else gains_path(
        veh.name if gains_path(veh.name).is_file() else "sih_quadx")
    # Open loop, the observer would read the gap between the controller's (unapplied) thrust and
    # the recorded acceleration as a disturbance and run away: it is switched off here.
    gns = dataclasses.replace(load_gains(g_path), observer_bandwidth_rad_s=0.0)
    lim = _limits(g_path)
    mis = load_mission(mission_path(mission)) if mission is not None else None
    tel = load_telemetry(path, dialect=dialect, progress=progress)
    tl = state_timeline(tel, rate_hz)
    out = run_controller(tl, vehicle=veh, gains=gns, limits=lim, mission=mis)
    res: dict[str, Any] = {"log": str(path), "vehicle": tel.vehicle, "window": tl.window,
                           "rate_hz": rate_hz,
                           "duration_s": round(float(tl.t_s[-1] - tl.t_s[0]), 2),
                           "reference": "mission" if mis else "recorded trajectory (smoothed)",
                           "controller_vehicle": veh.name, "gains": str(g_path),
                           "notes": tel.notes}
    res.update(compare(tel, tl, out))
    if plot is not None:
        figure(plot, tel, tl, out)
        res["figure"] = str(plot)
    return res
