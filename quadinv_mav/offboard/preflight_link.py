"""The preflight findings over MAVLink: read what the rules need, refuse a flight, apply fixes.

``read_preflight(link, target, version, rc_present)`` reads the parameters the version's rules
need (PARAM_REQUEST_READ) and returns the findings; whether a radio is connected comes from a
SYS_STATUS (``read_rc_present``, or a tracker's health map: PX4 sets the RC_RECEIVER bit from
its remote_control health component, ``src/modules/mavlink/streams/SYS_STATUS.hpp``).
``gate(findings, force=...)`` raises :class:`PreflightRefused` with the one-line fix when one
would end the flight in a failsafe.
``apply_fixes`` sets the recommended parameters with PARAM_SET and reports each as confirmed
only when the autopilot's PARAM_VALUE echoes the new value.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass

from quadinv_mav.control.mission import Mission
from quadinv_mav.errors import FlightError
from quadinv_mav.mavlink.dialect import mavlink2
from quadinv_mav.mavlink.discovery import Target
from quadinv_mav.mavlink.link import MavLink
from quadinv_mav.mavlink.params import read_param, set_param
from quadinv_mav.offboard.preflight import (
    Finding,
    MissionExtent,
    Version,
    blocking,
    check_params,
    mission_extent_of,
    params_for,
)

log = logging.getLogger(__name__)

_RC_BIT = mavlink2.MAV_SYS_STATUS_SENSOR_RC_RECEIVER


class PreflightRefused(FlightError):
    """A preflight finding would end the flight in a failsafe (``fly --force`` flies anyway)."""


async def read_preflight_params(link: MavLink, target: Target, version: Version | None = None
                                ) -> dict[str, float | int | None]:
    return {name: await read_param(link, target, name) for name in params_for(version)}


async def read_rc_present(link: MavLink, target: Target, timeout_s: float = 1.5) -> bool | None:
    """A radio connected and valid now (SYS_STATUS RC_RECEIVER present and healthy); None when
    no SYS_STATUS arrives in ``timeout_s``."""
    try:
        m = await link.wait_for(lambda m: m.get_type() == "SYS_STATUS"
                                and m.get_srcSystem() == target.sysid, timeout_s)
    except TimeoutError:
        return None
    return bool(m.onboard_control_sensors_present & _RC_BIT
                and m.onboard_control_sensors_health & _RC_BIT)


def rc_present_from_health(health: Mapping[str, bool] | None) -> bool | None:
    """The same from a tracker's SYS_STATUS health map (None: no SYS_STATUS yet)."""
    return None if health is None else bool(health.get("rc_receiver", False))


async def read_preflight(link: MavLink, target: Target, version: Version | None,
                         rc_present: bool | None, extent: MissionExtent | None = None
                         ) -> list[Finding]:
    return check_params(await read_preflight_params(link, target, version), version,
                        rc_present=rc_present, extent=extent)


async def flight_preflight(link: MavLink, target: Target, version: Version | None,
                           health: Mapping[str, bool] | None, mission: Mission, *,
                           force: bool) -> list[Finding]:
    """What a flight runs before it arms: the findings (the geofence against ``mission``),
    logged, and the gate."""
    findings = await read_preflight(link, target, version, rc_present_from_health(health),
                                    mission_extent_of(mission))
    gate(findings, force=force)
    return findings


def refusal_text(found: list[Finding]) -> str:
    first = found[0]
    return (f"refusing to fly: {first.name} = {first.value}: {first.explanation}. Fix: "
            f"`{first.fix_command}` (or `quadinv-mav doctor --fix`), or fly with --force"
            + (f" ({len(found) - 1} more finding(s): `quadinv-mav doctor`)"
               if len(found) > 1 else ""))


def gate(findings: list[Finding], *, force: bool) -> None:
    """Raise PreflightRefused on a failing finding unless ``force``; log the warnings (and,
    forced, the failures)."""
    for f in findings:
        if f.verdict == "warn" or (f.verdict == "fail" and force):
            log.warning("%s = %s: %s%s (see `quadinv-mav doctor`)", f.name, f.value,
                        f.explanation, f"; fix: `{f.fix_command}`" if f.fix else "")
    found = blocking(findings)
    if not found:
        return
    if force:
        log.warning("--force: flying despite %s (it ends the flight in a failsafe)",
                    ", ".join(f.name for f in found))
        return
    raise PreflightRefused(refusal_text(found))


@dataclass(frozen=True)
class ParamChange:
    name: str
    old: float | int | None
    new: float | int
    confirmed: float | int | None
    """The value the autopilot's PARAM_VALUE echoed (None: no answer)."""

    @property
    def ok(self) -> bool:
        return self.confirmed is not None and math.isclose(float(self.confirmed),
                                                           float(self.new), abs_tol=1e-6)

    def text(self) -> str:
        if self.ok:
            return f"set {self.name} {self.old} -> {self.new} (confirmed by PARAM_VALUE)"
        if self.confirmed is None:
            return f"{self.name}: no PARAM_VALUE answered PARAM_SET {self.new}: not changed"
        return (f"{self.name}: PARAM_SET {self.new} answered with {self.confirmed}: "
                "the autopilot did not take it")


async def apply_fixes(link: MavLink, target: Target, findings: list[Finding]
                      ) -> list[ParamChange]:
    """PARAM_SET every parameter a warn/fail finding recommends (each name once)."""
    wanted: dict[str, float | int] = {}
    for f in findings:
        if f.verdict in ("warn", "fail"):
            for name, value in f.fix:
                wanted.setdefault(name, value)
    out: list[ParamChange] = []
    for name, value in wanted.items():
        old = await read_param(link, target, name)
        echoed = await set_param(link, target, name, value)
        change = ParamChange(name, old, value, echoed)
        (log.info if change.ok else log.error)("%s", change.text())
        out.append(change)
    return out
