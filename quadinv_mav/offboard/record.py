"""The flight record: reference, position and both physical and normalized outputs per step.

Rows are appended by the control loop (plain lists, ~1 us per row); :meth:`errors` gives the
per-axis RMS and max position error over the mission samples, :meth:`write_csv` the log file.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from quadinv_mav.control.types import ControlOutput
from quadinv_mav.offboard.output import Setpoint

Vec3 = tuple[float, float, float]

COLUMNS = (
    "t_s", "in_mission",
    "ref_n_m", "ref_e_m", "ref_d_m", "pos_n_m", "pos_e_m", "pos_d_m",
    "thrust_n", "thrust_norm",
    "tau_phi_nm", "tau_theta_nm", "tau_psi_nm",
    "torque_x_frd_nm", "torque_y_frd_nm", "torque_z_frd_nm",
    "omega_cmd_x_frd_rad_s", "omega_cmd_y_frd_rad_s", "omega_cmd_z_frd_rad_s",
    "ctl_roll", "ctl_pitch", "ctl_yaw", "ctl_thrust", "saturated",
    "sample_age_s", "horizon_s",
)
"""``pos_*``: the position the controller used (predicted over ``horizon_s``, the telemetry's
age ``sample_age_s`` in the autopilot's time, offboard/predict.py; NaN: not measured)."""


class FlightRecord:
    def __init__(self) -> None:
        self.rows: list[tuple[float, ...]] = []

    def add(self, t_s: float, ref_ned: Vec3, pos_ned: Vec3, sp: Setpoint, out: ControlOutput,
            in_mission: bool, sample_age_s: float = math.nan, horizon_s: float = 0.0) -> None:
        self.rows.append((t_s, float(in_mission), *ref_ned, *pos_ned, sp.thrust_n,
                          sp.thrust_norm, *out.tau_nm, *sp.torque_frd_nm,
                          *sp.omega_cmd_frd_rad_s, *sp.controls, float(sp.saturated),
                          sample_age_s, horizon_s))

    def array(self) -> np.ndarray:
        if not self.rows:
            return np.zeros((0, len(COLUMNS)))
        return np.asarray(self.rows, dtype=float)

    def errors(self) -> tuple[Vec3, Vec3]:
        """(RMS, max) |reference - position| per NED axis over the mission samples, m."""
        a = self.array()
        if not len(a):
            nan = (math.nan, math.nan, math.nan)
            return nan, nan
        m = a[a[:, 1] > 0.5]
        if not len(m):
            m = a
        err = m[:, 2:5] - m[:, 5:8]
        rms = np.sqrt(np.mean(err * err, axis=0))
        mx = np.max(np.abs(err), axis=0)
        return ((float(rms[0]), float(rms[1]), float(rms[2])),
                (float(mx[0]), float(mx[1]), float(mx[2])))

    def write_csv(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        with p.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(COLUMNS)
            for row in self.rows:
                w.writerow([f"{v:.6g}" for v in row])
        return p
