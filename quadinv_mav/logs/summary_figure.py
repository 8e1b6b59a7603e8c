"""Overview figure of a log (``replay LOG --plot F.png``): height, attitude, armed spans and
message rate over time."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from quadinv_mav.errors import QuadinvError
from quadinv_mav.logs.telemetry import Telemetry
from quadinv_mav.logs.timeline import armed_spans


def summary_figure(path: Path, tel: Telemetry, summary: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for a in ax:
        for t0, t1 in armed_spans(tel):
            a.axvspan(t0, t1, color="C3", alpha=0.08)
    if tel.pos_ned_m is not None:
        t, p = tel.pos_ned_m
        ax[0].plot(t, -p[:, 2], label="height (-z NED)")
        ax[0].plot(t, p[:, 0], label="x north", alpha=0.6)
        ax[0].plot(t, p[:, 1], label="y east", alpha=0.6)
    ax[0].set_ylabel("position (m)")
    if tel.euler_rad is not None:
        t, e = tel.euler_rad
        for i, name in enumerate(("roll", "pitch")):
            ax[1].plot(t, np.degrees(e[:, i]), label=name)
    ax[1].set_ylabel("attitude (deg)")
    for g in summary.get("gaps", []):
        ax[2].axvspan(g["t_s"], g["t_s"] + g["length_s"], color="k", alpha=0.15)
    if tel.euler_rad is not None and len(tel.euler_rad[0]) > 1:
        t = tel.euler_rad[0]
        bins = np.arange(0.0, t[-1] + 1.0, 1.0)
        ax[2].hist(t, bins=bins, histtype="step", label="attitude messages / s")
    if tel.pos_ned_m is not None and len(tel.pos_ned_m[0]) > 1:
        t = tel.pos_ned_m[0]
        ax[2].hist(t, bins=np.arange(0.0, t[-1] + 1.0, 1.0), histtype="step",
                   label="position messages / s")
    ax[2].set_ylabel("rate (1/s)")
    ax[2].set_xlabel("time from log start (s); red: armed, grey: gaps")
    for a in ax:
        a.grid(True, alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7, loc="upper right")
    fig.suptitle(f"{Path(tel.source).name}: {summary.get('messages')} messages, "
                 f"{summary.get('duration_s')} s", fontsize=10)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=90)
    except OSError as exc:
        raise QuadinvError(f"cannot write figure {path}: {exc}") from None
    finally:
        plt.close(fig)
