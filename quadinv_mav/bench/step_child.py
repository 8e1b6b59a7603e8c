"""The offboard flight's control step alone, timed in a child process for ``bench/loop.py``.

Run with the working directory at a source tree (this one or ``QUADINV_BENCH_REFERENCE_TREE``):
that tree's ``Flight`` is built on a stand-in link, fed one telemetry sample per tick (SIH
quadx hovering at 2 m, armed, offboard) and ``Flight._step`` is timed for ``N`` ticks of a
hover mission, garbage collector off, one ``perf_counter_ns`` pair per step. Prints
``{"median_us": ..., "p99_us": ..., "steps": ...}``. Written against the public construction of
``Flight`` and, for the start of the mission, against either version's internals (before
and after the sequence machine of issue 10), so both trees time the same work.
"""

from __future__ import annotations

import gc
import json
import os
import sys
import time
from typing import Any

sys.path.insert(0, os.getcwd())

STEPS = int(os.environ.get("QUADINV_STEP_CHILD_STEPS", "20000"))


class _Link:
    last_tx_mono = 0.0

    def add_listener(self, fn: Any) -> None:
        pass

    def send_values(self, *args: Any) -> None:
        pass


class _Clock:
    lockstep = True

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def on_message(self, msg: Any) -> None:
        pass


class _Msg:
    def __init__(self, kind: str, **fields: Any) -> None:
        self._kind = kind
        self.__dict__.update(fields)

    def get_type(self) -> str:
        return self._kind

    def get_srcSystem(self) -> int:
        return 1


def main() -> None:
    import numpy as np

    from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
    from quadinv_mav.control.controller import DynamicInversionController
    from quadinv_mav.control.gains import gains_path, load_gains
    from quadinv_mav.control.limits import load_limits
    from quadinv_mav.control.mission import mission_from_mapping
    from quadinv_mav.mavlink.discovery import Target
    from quadinv_mav.offboard.flight import Flight, FlightConfig

    veh = load_vehicle(vehicle_path("sih_quadx"))
    gp = gains_path("sih_quadx")
    mission = mission_from_mapping({"mission": {"name": "hover", "segment": [
        {"hover_s": STEPS * 0.004 + 10.0}]}})
    cfg = FlightConfig(vehicle=veh, gains=load_gains(gp), limits=load_limits(gp),
                       mission=mission)
    clock = _Clock()
    f: Any = Flight(_Link(), cfg, clock)  # type: ignore[arg-type]
    tr = f.tracker
    target = Target(1, 1, 12, 2)
    ctl = DynamicInversionController(veh, cfg.gains, cfg.limits)
    if hasattr(f, "seq"):  # the sequence machine (issue 10)
        from quadinv_mav.offboard.pipeline import ControlPipeline
        from quadinv_mav.offboard.sequence import State

        f.autopilot.target = f.stream.target = target
        f.seq.pipeline = ControlPipeline(ctl, f.mapper)
        f.seq.machine.state = State.ARMING
        f.seq.mission_t0_s = 0.0
    else:
        f.target = target
        f._controller = ctl
        f.phase = "arming"
        f._mission_t0_s = 0.0
    tr(_Msg("HEARTBEAT", type=2, autopilot=12, base_mode=128, custom_mode=6 << 16))
    ns: list[int] = []
    gc.disable()
    for i in range(STEPS + 500):
        clock.t = 0.004 * i
        tr(_Msg("LOCAL_POSITION_NED", x=0.001, y=-0.002, z=-2.0, vx=0.0, vy=0.0, vz=0.0))
        tr(_Msg("ATTITUDE_QUATERNION", time_boot_ms=4 * i, q1=1.0, q2=0.001, q3=-0.001,
                q4=0.0, rollspeed=0.01, pitchspeed=-0.01, yawspeed=0.0))
        t0 = time.perf_counter_ns()
        f._step(clock.t)
        ns.append(time.perf_counter_ns() - t0)
    gc.enable()
    a = np.asarray(ns[500:]) * 1e-3
    assert f.phase == "mission", f.phase
    sys.stdout.write(json.dumps({"median_us": round(float(np.median(a)), 3),
                                 "p99_us": round(float(np.percentile(a, 99)), 3),
                                 "steps": len(a)}) + "\n")


if __name__ == "__main__":
    main()
