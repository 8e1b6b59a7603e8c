"""Attitude demand from a desired thrust vector, with its first and second time derivatives.

The thrust direction of eq 15 is ``b3 = (-sin theta, cos theta sin phi, cos theta cos phi)``
(NWU), so a desired specific thrust ``F = (Fx, Fy, Fz)`` (m/s^2, NWU, ``F = a_des + g e_z``)
gives the angles ``phi_d = atan2(Fy, Fz)`` and ``theta_d = atan2(-Fx, sqrt(Fy^2 + Fz^2))``:
the angles whose sines the paper's eqs 37-38 define (PITFALLS 12). With F' and F'' (from the
reference jerk and snap plus the feedback terms' derivatives) this gives phi_d', theta_d' and
their second derivatives, which eqs 24 and 29 use but the paper never defines (PITFALLS 10).
"""

from __future__ import annotations

import math


def attitude_from_thrust(fx: float, fy: float, fz: float, dfx: float, dfy: float, dfz: float,
                         ddfx: float, ddfy: float, ddfz: float
                         ) -> tuple[float, float, float, float, float, float]:
    """(phi_d, theta_d, phi_d', theta_d', phi_d'', theta_d'') in rad, rad/s, rad/s^2.

    Needs ``fy^2 + fz^2 > 0`` (callers keep ``fz > 0``).
    """
    rho2 = fy * fy + fz * fz
    rho = math.sqrt(rho2)
    n2 = rho2 + fx * fx
    # phi = atan2(fy, fz)
    a = fz * dfy - fy * dfz
    b = fy * dfy + fz * dfz
    dphi = a / rho2
    ddphi = ((fz * ddfy - fy * ddfz) * rho2 - 2.0 * a * b) / (rho2 * rho2)
    # theta = atan2(-fx, rho)
    drho = b / rho
    ddrho = (dfy * dfy + fy * ddfy + dfz * dfz + fz * ddfz) / rho - b * b / (rho2 * rho)
    num = fx * drho - rho * dfx
    dtheta = num / n2
    dnum = fx * ddrho - rho * ddfx
    dn2 = 2.0 * (fx * dfx + b)
    ddtheta = (dnum * n2 - num * dn2) / (n2 * n2)
    return (math.atan2(fy, fz), math.atan2(-fx, rho), dphi, dtheta, ddphi, ddtheta)
