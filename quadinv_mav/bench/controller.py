"""Controller step benchmark: one ``DynamicInversionController.update`` beside rotorpy's SE3Control.

Both controllers see the same recorded states (a Case 3 run of the paper vehicle, so the
disturbance keeps every quantity moving) and references; they are timed in interleaved rounds
in the same process with the garbage collector off (as ``timeit`` does), one
``perf_counter_ns`` pair per call. Keys: ``controller_step_us`` (the class in use: the
compiled twin when it is built, ``controller_native`` says which) and ``rotorpy_se3_step_us``
({median, p99}), ``controller_step_pure_us`` (the pure-Python class, same run, when the twin is
in use), ``controller_native_speedup`` (pure median / compiled median),
``controller_vs_rotorpy_ratio`` (rotorpy median / ours), ``reference_eval_us`` (one min-jerk
``reference_at``) and ``python_float_op_ns`` (one scalar float operation in a Python function,
to compare absolute figures across machine loads).
"""

from __future__ import annotations

import gc
import importlib
import math
import time
from typing import Any

from quadinv_mav import frames, native
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.controller import NATIVE, DynamicInversionController
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.control.types import Reference, State
from quadinv_mav.paper.cases import CASES, case_trajectory, run_case


def _float_op_ns() -> float:
    """Cost of one scalar float multiply-add in a Python function here (ns), to normalise the
    absolute figures of a loaded shared machine (min of 5 repeats)."""
    def chain(a: float, b: float, c: float) -> float:
        x = a * b + c
        y = x * a - b
        z = y * c + x
        w = z * b - y
        x = w * a + z
        y = x * c - w
        z = y * b + x
        w = z * a - y
        x = w * c + z
        return x * b - w

    pc = time.perf_counter_ns
    best = math.inf
    for _ in range(5):
        t0 = pc()
        for _ in range(20_000):
            chain(1.0001, 0.9999, 0.5)
        t1 = pc()
        for _ in range(20_000):
            pass
        best = min(best, (t1 - t0 - (pc() - t1)) / 20_000 / 20)
    return round(best, 2)


def _stats(ns: list[int]) -> dict[str, float]:
    s = sorted(ns)
    return {"median": round(s[len(s) // 2] / 1000.0, 3),
            "p99": round(s[min(len(s) - 1, int(len(s) * 0.99))] / 1000.0, 3)}


def _rotorpy_inputs(states: list[State], refs: list[Reference]) -> tuple[Any, list[Any]] | None:
    try:
        np = importlib.import_module("numpy")
        ctl_mod = importlib.import_module("rotorpy.controllers.quadrotor_control")
        params = importlib.import_module("rotorpy.vehicles.px4_sihsim_quadx_params")
    except ModuleNotFoundError:
        return None
    se3 = ctl_mod.SE3Control(params.quad_params)
    items = []
    for st, rf in zip(states, refs, strict=True):
        phi, th, psi = st.eta_rad
        q = frames.rotmat_to_quat(frames.paper_angles_to_rotmat_nwu_flu(phi, th, psi))
        w = frames.paper_rates_to_omega_flu(phi, th, psi, *st.eta_dot_rad_s)
        state = {"x": np.array(st.pos_nwu_m), "v": np.array(st.vel_nwu_m_s),
                 "q": np.array((q[1], q[2], q[3], q[0])), "w": np.array(w)}
        flat = {"x": np.array(rf.pos_nwu_m), "x_dot": np.array(rf.vel_nwu_m_s),
                "x_ddot": np.array(rf.acc_nwu_m_s2), "x_dddot": np.array(rf.jerk_nwu_m_s3),
                "x_ddddot": np.array(rf.snap_nwu_m_s4), "yaw": rf.psi_rad,
                "yaw_dot": rf.psi_dot_rad_s}
        items.append((state, flat))
    return se3, items


def run(quick: bool) -> dict[str, Any]:
    n_ours = 12_000 if quick else 24_000
    rounds = 4 if quick else 8
    duration = n_ours / 1000.0
    sim = run_case(3, duration_s=duration, keep_states=True)
    states = list(sim.states)
    traj = case_trajectory(CASES[3], duration)
    times = [i * 1e-3 for i in range(len(states))]
    refs = [traj.reference_at(t) for t in times]
    vehicle = load_vehicle(vehicle_path("paper"))
    gp = gains_path("paper")
    ctl = DynamicInversionController(vehicle, load_gains(gp), load_limits(gp))
    # the pure-Python class beside the compiled twin (quadinv_mav/native.py), same run
    pure_cls = native.pure("quadinv_mav.control.controller", "DynamicInversionController")
    pure_ctl = (pure_cls(vehicle, load_gains(gp), load_limits(gp))  # type: ignore[operator]
                if NATIVE else None)
    rp = _rotorpy_inputs(states, refs)
    pc = time.perf_counter_ns
    ours: list[int] = []
    ours_pure: list[int] = []
    theirs: list[int] = []
    ref_ns: list[int] = []
    per_round = len(states) // rounds
    n_rp = max(200, per_round // 20)
    gc_was = gc.isenabled()
    gc.disable()
    try:
        for k in range(rounds):
            ctl.reset()
            upd = ctl.update
            lo = k * per_round
            for i in range(per_round):  # one continuous flight segment, warm starts as in flight
                t, s, r = times[i], states[i], refs[i]
                t0 = pc()
                upd(t, s, r)
                ours.append(pc() - t0)
            if pure_ctl is not None:
                pure_ctl.reset()
                upd = pure_ctl.update
                for i in range(per_round // 4):
                    t, s, r = times[i], states[i], refs[i]
                    t0 = pc()
                    upd(t, s, r)
                    ours_pure.append(pc() - t0)
            for i in range(lo, lo + min(per_round, 2000)):
                t0 = pc()
                traj.reference_at(times[i])
                ref_ns.append(pc() - t0)
            if rp is not None:
                se3, items = rp
                for i in range(lo, lo + n_rp):
                    st_, fl = items[i]
                    t0 = pc()
                    se3.update(times[i], st_, fl)
                    theirs.append(pc() - t0)
    finally:
        if gc_was:
            gc.enable()
    out: dict[str, Any] = {"controller_step_us": {**_stats(ours), "calls": len(ours)},
                           "reference_eval_us": _stats(ref_ns),
                           "python_float_op_ns": _float_op_ns(),
                           "controller_native": NATIVE}
    if ours_pure:
        out["controller_step_pure_us"] = {**_stats(ours_pure), "calls": len(ours_pure)}
        out["controller_native_speedup"] = round(
            out["controller_step_pure_us"]["median"] / out["controller_step_us"]["median"], 2)
    if theirs:
        out["rotorpy_se3_step_us"] = {**_stats(theirs), "calls": len(theirs)}
        out["controller_vs_rotorpy_ratio"] = round(
            out["rotorpy_se3_step_us"]["median"] / out["controller_step_us"]["median"], 2)
    else:
        out["rotorpy_se3_step_us"] = None  # rotorpy not installed: pip install -e '.[bench]'
    return out
