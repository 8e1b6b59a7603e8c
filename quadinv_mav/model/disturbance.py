"""Named input disturbances (mission ``disturbance = ...``) as functions of time.

``paper_case3`` (paper section 6.4, PITFALLS 17): sin(5 t) N on the collective force channel
and 0.01 sin(5 t) N m on each of the three torque channels (tau_phi, tau_theta, tau_psi). Units
read as N and N m because eq 16's tau is a torque here (PITFALLS 4).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from types import MappingProxyType

from quadinv_mav.config.spec import ConfigError

Wrench = tuple[float, float, float, float]
Disturbance = Callable[[float], Wrench]


def no_disturbance(t_s: float) -> Wrench:
    return (0.0, 0.0, 0.0, 0.0)


def paper_case3(t_s: float) -> Wrench:
    """(du N, dtau_phi, dtau_theta, dtau_psi N m) at time t_s."""
    s = math.sin(5.0 * t_s)
    return (s, 0.01 * s, 0.01 * s, 0.01 * s)


DISTURBANCES: Mapping[str, Disturbance] = MappingProxyType(
    {"none": no_disturbance, "paper_case3": paper_case3})


def disturbance(name: str | None) -> Disturbance:
    """The disturbance called ``name`` (None = none); ConfigError for an unknown name."""
    if name is None:
        return no_disturbance
    try:
        return DISTURBANCES[name]
    except KeyError:
        known = ", ".join(DISTURBANCES)
        raise ConfigError(f"disturbance: {name!r} is not one of {known}") from None
