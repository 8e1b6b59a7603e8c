"""A campaign's summary per cell (pass rate, error percentiles) and its figures."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from quadinv_mav.campaign.spec import Campaign


def passed(row: dict[str, Any], pass_rms_m: float) -> bool:
    r = row.get("rms_3d_m")
    return (not row.get("error") and bool(row.get("completed")) and not row.get("diverged")
            and r is not None and math.isfinite(r) and r <= pass_rms_m)


def cell_summary(c: Campaign, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One dict per cell: its grid values, flights, pass rate, diverged, errors, RMS p50/p90/max."""
    axes = c.grid_axes
    out = []
    for cell in sorted({int(r["cell"]) for r in rows}):
        rs = [r for r in rows if int(r["cell"]) == cell]
        rms = np.array([r["rms_3d_m"] for r in rs
                        if r.get("rms_3d_m") is not None and math.isfinite(r["rms_3d_m"])])
        d: dict[str, Any] = {"cell": cell, "mission": rs[0]["mission"]}
        for k, _ in axes:
            d[k] = rs[0].get(f"p_{k}")
        d.update({
            "flights": len(rs),
            "pass_rate": sum(passed(r, c.header.pass_rms_m) for r in rs) / len(rs),
            "diverged": sum(bool(r.get("diverged")) for r in rs),
            "errors": sum(bool(r.get("error")) for r in rs),
            "rms_p50_m": float(np.percentile(rms, 50)) if len(rms) else math.nan,
            "rms_p90_m": float(np.percentile(rms, 90)) if len(rms) else math.nan,
            "rms_max_m": float(rms.max()) if len(rms) else math.nan,
        })
        out.append(d)
    return out


def format_table(cells: list[dict[str, Any]]) -> str:
    if not cells:
        return "no flights"
    keys = list(cells[0])

    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)
    widths = {k: max(len(k), *(len(fmt(c[k])) for c in cells)) for k in keys}
    lines = ["  ".join(k.rjust(widths[k]) for k in keys)]
    lines += ["  ".join(fmt(c[k]).rjust(widths[k]) for k in keys) for c in cells]
    return "\n".join(lines)


def write_figures(c: Campaign, rows: list[dict[str, Any]], out_dir: Path) -> list[Path]:
    """``errors.png`` (3D RMS per cell) and, with two or more grid axes, ``pass_map.png`` (the
    pass rate over the first two)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    cells = sorted({int(r["cell"]) for r in rows})
    data = [[r["rms_3d_m"] for r in rows if int(r["cell"]) == k and r.get("rms_3d_m") is not None
             and math.isfinite(r["rms_3d_m"])] for k in cells]
    fig, ax = plt.subplots(figsize=(max(4.0, 0.5 * len(cells) + 2), 3.5))
    ax.boxplot([d if d else [math.nan] for d in data], tick_labels=[str(k) for k in cells])
    ax.axhline(c.header.pass_rms_m, color="r", lw=0.8, ls="--", label="pass")
    ax.set_xlabel("cell")
    ax.set_ylabel("3D RMS error (m)")
    ax.set_yscale("log")
    ax.set_title(c.header.name)
    fig.tight_layout()
    p = out_dir / "errors.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(p)
    axes = c.grid_axes
    if len(axes) >= 2:
        (ka, va), (kb, vb) = axes[0], axes[1]
        grid = np.full((len(vb), len(va)), np.nan)
        for i, b in enumerate(vb):
            for j, a in enumerate(va):
                rs = [r for r in rows if r.get(f"p_{ka}") == a and r.get(f"p_{kb}") == b]
                if rs:
                    grid[i, j] = sum(passed(r, c.header.pass_rms_m) for r in rs) / len(rs)
        fig, ax = plt.subplots(figsize=(4.5, 3.5))
        im = ax.imshow(grid, origin="lower", vmin=0.0, vmax=1.0, cmap="RdYlGn", aspect="auto")
        ax.set_xticks(range(len(va)), [f"{v:g}" for v in va])
        ax.set_yticks(range(len(vb)), [f"{v:g}" for v in vb])
        ax.set_xlabel(ka)
        ax.set_ylabel(kb)
        fig.colorbar(im, label="pass rate")
        fig.tight_layout()
        p = out_dir / "pass_map.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)
    return paths
