"""The flight figure: position and reference per NED axis, error, thrust and rate commands."""

from __future__ import annotations

from pathlib import Path

from quadinv_mav.offboard.record import COLUMNS, FlightRecord


def plot_flight(record: FlightRecord, path: str | Path, title: str) -> Path:
    """Write a PNG of the record; returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = record.array()
    col = {c: i for i, c in enumerate(COLUMNS)}
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    t = a[:, col["t_s"]]
    for k, axis in enumerate("ned"):
        if len(a):
            ax[0].plot(t, a[:, col[f"pos_{axis}_m"]], label=f"{axis.upper()}")
            ax[0].plot(t, a[:, col[f"ref_{axis}_m"]], "k--", lw=0.8)
            ax[1].plot(t, (a[:, col[f"ref_{axis}_m"]] - a[:, col[f"pos_{axis}_m"]]) * 100,
                       label=f"{axis.upper()}")
            ax[3].plot(t, a[:, col[f"omega_cmd_{'xyz'[k]}_frd_rad_s"]], label="pqr"[k])
    if len(a):
        ax[2].plot(t, a[:, col["thrust_norm"]], label="normalized")
        ax2 = ax[2].twinx()
        ax2.plot(t, a[:, col["thrust_n"]], "r", lw=0.6)
        ax2.set_ylabel("thrust (N)", color="r")
    ax[0].set_ylabel("position NED (m)")
    ax[1].set_ylabel("error (cm)")
    ax[2].set_ylabel("thrust (0..1)")
    ax[3].set_ylabel("rate cmd FRD (rad/s)")
    ax[3].set_xlabel("time (s)")
    for x in ax:
        x.grid(alpha=0.3)
        x.legend(loc="upper right", fontsize=8)
    ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p
