"""Figures like the paper's Figs 4-12: positions, errors, velocities; attitudes; inputs."""

from __future__ import annotations

from pathlib import Path

from quadinv_mav.errors import QuadinvError
from quadinv_mav.paper.simulate import SimResult


def plot_case(result: SimResult, title: str, path: str | Path) -> Path:
    """Write a 3 x 3 figure (PNG) of one run; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = Path(path)
    r = result
    t = r.t_s
    fig, ax = plt.subplots(3, 3, figsize=(15, 10), sharex=True)
    names = ("x", "y", "z")
    for i, n in enumerate(names):
        ax[0, 0].plot(t, r.pos_nwu_m[:, i], label=f"{n}")
        ax[0, 0].plot(t, r.ref_pos_nwu_m[:, i], "--", label=f"{n}_d")
        ax[0, 1].plot(t, (r.pos_nwu_m[:, i] - r.ref_pos_nwu_m[:, i]) * 1e3, label=f"{n} - {n}_d")
        ax[0, 2].plot(t, r.vel_nwu_m_s[:, i], label=f"v_{n}")
    ax[0, 0].set_title("position (m, paper frame z up)")
    ax[0, 1].set_title("position error (mm)")
    ax[0, 2].set_title("velocity (m/s)")
    for i, n in enumerate(("phi", "theta")):
        ax[1, 0].plot(t, r.eta_rad[:, i], label=n)
        ax[1, 0].plot(t, r.eta_d_rad[:, i], "--", label=f"{n}_d")
        ax[1, 1].plot(t, r.eta_rad[:, i] - r.eta_d_rad[:, i], label=f"{n} - {n}_d")
    for i, n in enumerate(("phi", "theta", "psi")):
        ax[1, 2].plot(t, r.eta_dot_rad_s[:, i], label=f"d{n}/dt")
    ax[1, 0].set_title("attitude and demand (rad)")
    ax[1, 1].set_title("attitude error (rad)")
    ax[1, 2].set_title("angle rates (rad/s)")
    ax[2, 0].plot(t, r.thrust_n, label="u")
    ax[2, 0].set_title("thrust u (N)")
    for i, n in enumerate(("tau_phi", "tau_theta", "tau_psi")):
        ax[2, 1].plot(t, r.tau_nm[:, i], label=n)
    ax[2, 1].set_title("torques (N m)")
    ax[2, 2].plot(t, r.omega_rad_s, label="Omega")
    ax[2, 2].set_title("rotor speed sum Omega (rad/s)")
    for a in ax.flat:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7, loc="best")
    for a in ax[2]:
        a.set_xlabel("t (s)")
    fig.suptitle(title)
    fig.tight_layout()
    try:
        fig.savefig(p, dpi=80)
    except OSError as exc:
        raise QuadinvError(f"--plot {p}: cannot write: {exc.strerror}") from None
    finally:
        plt.close(fig)
    return p
