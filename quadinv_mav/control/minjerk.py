"""Minimum-jerk (quintic) rest-to-rest profile of the paper's eqs 62-68.

``x(t) = x0 + a3 t^3 + a4 t^4 + a5 t^5`` with zero velocity and acceleration at both ends: the
solution of eq 65 is ``a3 = 10 d / T^3, a4 = -15 d / T^4, a5 = 6 d / T^5`` (d = x_f - x0).
Eq 69 (0 -> 10 m in 10 s: ``0.1 t^3 - 0.015 t^4 + 0.0006 t^5``) is a unit test. Jerk jumps
at both ends (PITFALLS 16).
"""

from __future__ import annotations

Derivs = tuple[float, float, float, float, float]


def coefficients(x0: float, xf: float, duration_s: float) -> tuple[float, float, float]:
    """(a3, a4, a5) of eq 66 for a move from x0 to xf in duration_s (> 0)."""
    d = xf - x0
    t = duration_s
    return (10.0 * d / t**3, -15.0 * d / t**4, 6.0 * d / t**5)


def evaluate(x0: float, a3: float, a4: float, a5: float, t: float) -> Derivs:
    """(x, x', x'', x''', x'''') at time t in [0, T] (callers clamp t)."""
    t2 = t * t
    return (
        x0 + t2 * t * (a3 + t * (a4 + t * a5)),
        t2 * (3.0 * a3 + t * (4.0 * a4 + t * 5.0 * a5)),
        t * (6.0 * a3 + t * (12.0 * a4 + t * 20.0 * a5)),
        6.0 * a3 + t * (24.0 * a4 + t * 60.0 * a5),
        24.0 * a4 + t * 120.0 * a5,
    )
