"""Everything identified from one log, and the vehicle TOML it makes (``fly --vehicle``)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quadinv_mav.config.vehicle import VehicleParams
from quadinv_mav.identify.drag import identify_drag
from quadinv_mav.identify.rate_loop import AXES, RateLoopAxis, identify_rate_loop
from quadinv_mav.identify.series import Estimate
from quadinv_mav.identify.thrust import identify_thrust
from quadinv_mav.logs.telemetry import Telemetry


@dataclass(frozen=True)
class Identification:
    source: str
    hover_thrust: Estimate | None
    thrust_model_factor: Estimate | None
    drag_per_mass_1_s: Estimate | None
    rate_loop: dict[str, RateLoopAxis]
    px4_hover_thrust: float | None
    """PX4's own estimate in the log (ulog ``hover_thrust_estimate``), for comparison."""

    def to_json(self) -> dict[str, Any]:
        def est(e: Estimate | None) -> dict[str, Any] | None:
            if e is None:
                return None
            return {"value": _finite(e.value), "std": _finite(e.std), "samples": e.samples,
                    "note": e.note}
        return {
            "source": self.source, "hover_thrust": est(self.hover_thrust),
            "thrust_model_factor": est(self.thrust_model_factor),
            "drag_per_mass_1_s": est(self.drag_per_mass_1_s),
            "rate_loop": {a: {"bandwidth_rad_s": est(r.bandwidth_rad_s),
                              "delay_s": est(r.delay_s)} for a, r in self.rate_loop.items()},
            "px4_hover_thrust": self.px4_hover_thrust,
        }


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def identify(tel: Telemetry) -> Identification:
    drag = identify_drag(tel)
    c = drag.value if drag is not None and drag.ok(0.3) and drag.value > 0.0 else 0.0
    thrust = identify_thrust(tel, drag_per_mass_1_s=c)
    px4 = None
    if tel.hover_thrust_px4 is not None and len(tel.hover_thrust_px4[0]):
        px4 = float(tel.hover_thrust_px4[1][-1, 0])
    return Identification(
        source=tel.source,
        hover_thrust=thrust[0] if thrust else None,
        thrust_model_factor=(thrust[1] if thrust and math.isfinite(thrust[1].std) else None),
        drag_per_mass_1_s=drag,
        rate_loop=identify_rate_loop(tel) or {},
        px4_hover_thrust=px4,
    )


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else str(v)


def identified_vehicle(ident: Identification, base: VehicleParams, name: str
                       ) -> tuple[VehicleParams, dict[str, str]]:
    """``base`` with the identified values put in; the comment of each changed field."""
    changes: dict[str, Any] = {"name": name}
    notes: dict[str, str] = {}
    h = ident.hover_thrust
    if h is not None and h.ok(0.2) and 0.05 < h.value < 0.95:
        fac = ident.thrust_model_factor
        f = min(max(fac.value, 0.0), 1.0) if fac is not None and fac.ok(0.5) else (
            base.thrust_model_factor)
        # thrust per rotor at a normalized command c: t_max ((1 - f) c + f c^2); hover at h
        per_rotor_hover = base.mass_kg * base.gravity_m_s2 / 4.0
        changes["motor_max_thrust_n"] = per_rotor_hover / ((1.0 - f) * h.value + f * h.value ** 2)
        notes["motor_max_thrust_n"] = (f"hover thrust {h.value:.4f} +- {h.std:.4f} with "
                                       f"mass_kg {base.mass_kg:g} ({h.note})")
        if fac is not None and fac.ok(0.5):
            changes["thrust_model_factor"] = f
            notes["thrust_model_factor"] = f"{fac.value:.3f} +- {fac.std:.3f} ({fac.note})"
    d = ident.drag_per_mass_1_s
    if d is not None and d.ok(0.3) and d.value >= 0.0:
        changes["linear_drag_n_s_m"] = d.value * base.mass_kg
        notes["linear_drag_n_s_m"] = (f"{d.value * base.mass_kg:.3f} +- "
                                      f"{d.std * base.mass_kg:.3f} N s/m ({d.note})")
    return dataclasses.replace(base, **changes), notes


def vehicle_toml(ident: Identification, base: VehicleParams, base_label: str, name: str) -> str:
    """The vehicle file: [vehicle] (identified values with their uncertainty in a comment, the
    rest from ``base``), [px4_params] MPC_THR_HOVER, and the rate loop as comments."""
    veh, notes = identified_vehicle(ident, base, name)
    lines = [f"# Identified by `quadinv-mav identify` from {Path(ident.source).name}.",
             f"# Values without an 'identified' comment come from the base vehicle {base_label}:",
             "# a log cannot tell the mass from the thrust, nor the inertia from the torque;",
             "# thrust and drag are identified per unit mass and scaled by mass_kg.",
             f"# `fly --vehicle THIS_FILE` takes the gains of configs/gains/{name}.toml.",
             "[vehicle]"]
    for f in dataclasses.fields(VehicleParams):
        v = getattr(veh, f.name)
        note = notes.get(f.name)
        lines.append(f"{f.name} = {_toml_value(v)}" + (f"  # identified: {note}" if note else ""))
    h = ident.hover_thrust
    if h is not None and "motor_max_thrust_n" in notes:
        lines += ["", "[px4_params]", f"MPC_THR_HOVER = {h.value:.4f}  # identified"]
    if ident.rate_loop:
        lines += ["", "# The autopilot's rate loop (first-order lag + dead time per axis):"]
        for axis in AXES:
            r = ident.rate_loop.get(axis)
            if r is None:
                lines.append(f"#   {axis}: not excited enough to identify")
                continue
            b, dl = r.bandwidth_rad_s, r.delay_s
            lines.append(f"#   {axis}: bandwidth {b.value:.2f} +- {b.std:.2f} rad/s, dead time "
                         f"{dl.value * 1000:.0f} +- {dl.std * 1000:.0f} ms ({b.note})")
        bw = [ident.rate_loop[a].bandwidth_rad_s.value for a in ("roll", "pitch")
              if a in ident.rate_loop]
        if bw:
            lines.append(f"# fly's rates mapping: [offboard] rate_loop_bandwidth_rad_s = "
                         f"{min(bw):.2f} (an --offboard file)")
    if ident.px4_hover_thrust is not None:
        lines.append(f"# PX4's own hover-thrust estimate in the log: {ident.px4_hover_thrust:.4f}")
    return "\n".join(lines) + "\n"
