"""`quadinv-mav paper --case N [--json] [--plot FILE.png]`: reproduce the paper's cases."""

from __future__ import annotations

import argparse
import json
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser("paper", help="simulate the paper's Case 1, 2 or 3 (eqs 15-16, RK4)")
    p.add_argument("--case", type=int, choices=(1, 2, 3), required=True)
    p.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    p.add_argument("--plot", metavar="FILE.png", help="write a figure like the paper's Figs 4-12")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ",
                   help="controller and RK4 rate (>= 1000 Hz, default 1000)")
    p.add_argument("--duration", type=float, default=25.0, metavar="S",
                   help="simulated time (default 25 s)")
    p.add_argument("--gains", default="paper", help="gains name or TOML path (default paper)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from quadinv_mav.paper.cases import CASES, metrics, run_case

    result = run_case(args.case, rate_hz=args.rate, duration_s=args.duration, gains=args.gains)
    m = metrics(args.case, result)
    if args.plot:
        from quadinv_mav.paper.figures import plot_case

        m["plot"] = str(plot_case(result, CASES[args.case].title, args.plot))
    if args.json:
        print(json.dumps(m))
        return 0
    print(CASES[args.case].title)
    print(f"{'':22s}{'x':>12s}{'y':>12s}{'z':>12s}")
    for key in ("rms_pos_err_m", "max_pos_err_m", "final_pos_err_m"):
        print(f"{key:22s}" + "".join(f"{v * 1e3:10.4f}mm" for v in m[key]))
    print(f"{'max_att_err_rad':22s}" + "".join(f"{v:12.3e}" for v in m["max_att_err_rad"])
          + "   (phi, theta)")
    print(f"{'max_abs_tau_nm':22s}" + "".join(f"{v:12.4f}" for v in m["max_abs_tau_nm"])
          + "   (phi, theta, psi)")
    print(f"max |u| {m['max_abs_u_n']:.4f} N, max |phi| {m['max_abs_phi_rad']:.3e} rad, "
          f"max |tau_phi| {m['max_abs_tau_phi_nm']:.4f} N m")
    if args.plot:
        print(f"figure: {m['plot']}")
    return 0
