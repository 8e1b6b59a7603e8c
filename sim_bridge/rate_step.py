"""Roll-rate step response of the emulated rate loop (no network): metrics and the docs figure.

``python -m sim_bridge.rate_step [--out docs/sim_rate_step.png]`` flies each vehicle in
offboard body-rate mode at hover, steps the roll-rate setpoint and reports the time constant
(63 % rise), 10-90 % rise time, overshoot and the equivalent first-order bandwidth 1/tau.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

from quadinv_mav.config.spec import read_toml
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from sim_bridge.autopilot import Autopilot, Setpoint
from sim_bridge.modes import Mode
from sim_bridge.params import ParamStore


@dataclass(frozen=True)
class StepResponse:
    vehicle: str
    step_rad_s: float
    time_s: tuple[float, ...]
    """Time from the step (s)."""
    rate_sp_rad_s: tuple[float, ...]
    rate_rad_s: tuple[float, ...]
    tau_s: float
    """Time to 63 % of the step."""
    rise_10_90_s: float
    overshoot: float
    """Peak above the step, as a fraction of the step."""

    @property
    def bandwidth_rad_s(self) -> float:
        return 1.0 / self.tau_s


def step_response(vehicle_name: str, step_rad_s: float = 0.5, duration_s: float = 0.6,
                  physics_rate_hz: int = 1000) -> StepResponse:
    """Roll-rate step from hover, in the air, with the vehicle file's [px4_params]."""
    ap, hover = _hovering(vehicle_name, physics_rate_hz)
    vehicle = ap.vehicle
    # let the motors and the loop settle at hover first
    ap.setpoint = Setpoint("rates", rates_frd=(0.0, 0.0, 0.0), thrust=hover)
    for _ in range(int(0.2 * physics_rate_hz)):
        ap.step()
    ap.setpoint = Setpoint("rates", rates_frd=(step_rad_s, 0.0, 0.0), thrust=hover)
    ts, sps, rs = [], [], []
    for i in range(int(duration_s * physics_rate_hz)):
        ap.step()
        ts.append((i + 1) / physics_rate_hz)
        sps.append(step_rad_s)
        rs.append(ap.body.wx)

    def first(frac: float) -> float:
        for t, r in zip(ts, rs, strict=True):
            if r >= frac * step_rad_s:
                return t
        return float("nan")
    return StepResponse(vehicle.name, step_rad_s, tuple(ts), tuple(sps), tuple(rs),
                        tau_s=first(0.632), rise_10_90_s=first(0.9) - first(0.1),
                        overshoot=max(0.0, max(rs) / step_rad_s - 1.0))


def _hovering(vehicle_name: str, physics_rate_hz: int) -> tuple[Autopilot, float]:
    path = vehicle_path(vehicle_name)
    vehicle = load_vehicle(path)
    overrides = dict(read_toml(path).get("px4_params", {}))
    overrides.setdefault("MPC_THR_HOVER", round(vehicle.hover_thrust_norm, 4))
    params = ParamStore(overrides)
    ap = Autopilot(vehicle, params, physics_rate_hz=physics_rate_hz)
    ap.body.reset((0.0, 0.0, -50.0))
    ap.commander.landed = False
    ap.commander.armed = True
    ap.commander.mode = Mode.OFFBOARD
    ap.body.u = [vehicle.hover_thrust_norm] * 4
    return ap, params["MPC_THR_HOVER"]


def closed_loop_bandwidth(vehicle_name: str, amplitude_rad_s: float,
                          physics_rate_hz: int = 1000) -> float:
    """-3 dB frequency (rad/s) of the roll-rate loop, from sinusoidal setpoints (bisection)."""

    def gain(w: float) -> float:
        ap, hover = _hovering(vehicle_name, physics_rate_hz)
        dt = 1.0 / physics_rate_hz
        period = 2 * math.pi / w
        n_settle = int(3 * period / dt)
        n_meas = int(2 * period / dt)
        peak = 0.0
        for i in range(n_settle + n_meas):
            t = i * dt
            ap.setpoint = Setpoint("rates", rates_frd=(amplitude_rad_s * math.sin(w * t), 0.0,
                                                       0.0), thrust=hover)
            ap.step()
            if i >= n_settle:
                peak = max(peak, abs(ap.body.wx))
        return peak / amplitude_rad_s

    lo, hi = 1.0, 200.0
    for _ in range(12):
        mid = math.sqrt(lo * hi)
        if gain(mid) > 1 / math.sqrt(2):
            lo = mid
        else:
            hi = mid
    return math.sqrt(lo * hi)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=None, help="write the figure (PNG) here")
    args = ap.parse_args(argv)
    # the paper vehicle's motors are near their floor at hover (0.245 of full thrust), so its
    # linear range is small: step it by 0.01 rad/s (0.5 rad/s saturates the mixer)
    results = [step_response("sih_quadx", 0.5), step_response("paper", 0.01)]
    for r in results:
        bw = closed_loop_bandwidth(r.vehicle, r.step_rad_s)
        print(f"{r.vehicle:10s} -3 dB bandwidth {bw:5.1f} rad/s")  # noqa: T201
        print(f"{r.vehicle:10s} tau {r.tau_s * 1000:6.1f} ms  1/tau {r.bandwidth_rad_s:5.1f} "  # noqa: T201
              f"rad/s  rise 10-90 {r.rise_10_90_s * 1000:6.1f} ms  overshoot "
              f"{r.overshoot * 100:4.1f} %")
    if args.out:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(1, len(results), figsize=(10, 3.6))
        for ax, r in zip(axes, results, strict=True):
            ax.plot([0.0, *r.time_s], [0.0, *r.rate_sp_rad_s], "k--", label="roll-rate setpoint")
            ax.plot([0.0, *r.time_s], [0.0, *r.rate_rad_s], label="roll rate (emulator)")
            ax.axvline(r.tau_s, color="gray", lw=0.8)
            ax.set_title(f"{r.vehicle}: step {r.step_rad_s:g} rad/s, tau {r.tau_s * 1000:.0f} ms,"
                         f" overshoot {r.overshoot * 100:.0f} %", fontsize=9)
            ax.set_xlabel("time after step (s)")
            ax.set_ylabel("rad/s (FRD x)")
            ax.grid(True, alpha=0.3)
            ax.legend(loc="lower right", fontsize=8)
        fig.tight_layout()
        fig.savefig(args.out, dpi=110)
        print(f"wrote {args.out}")  # noqa: T201
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
