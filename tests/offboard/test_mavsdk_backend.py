"""`--backend mavsdk`: MAVSDK 4.1 (mavsdk.asyncio, Offboard.set_attitude_rate) flies hover.toml
against sim_bridge in real time (MAVSDK has no lockstep)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pytest
from offboard_sim import free_udp_port, mission

from quadinv_mav.cli.demo import emulator_params
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.errors import FlightError
from quadinv_mav.mavlink.connection import parse_connection
from quadinv_mav.offboard.flight import FlightConfig
from quadinv_mav.offboard.mavsdk_backend import fly_mavsdk
from quadinv_mav.offboard.params import OffboardParams
from quadinv_mav.offboard.preflight_link import PreflightRefused
from sim_bridge.bridge import SimBridge, SimConfig

pytestmark = [pytest.mark.io, pytest.mark.mavsdk, pytest.mark.slow]


def _config(output: str = "rates") -> FlightConfig:
    v = load_vehicle(vehicle_path("sih_quadx"))
    gp = gains_path("sih_quadx")
    return FlightConfig(vehicle=v, gains=load_gains(gp), limits=load_limits(gp),
                        mission=mission("hover"), params=OffboardParams(rate_hz=100.0),
                        output=output)


def _sih_quadx(lockstep: bool) -> tuple[int, SimConfig]:
    """A free port for the flight and the emulator's config sending to it (SIH quadx)."""
    port = free_udp_port()
    return port, SimConfig.from_vehicle_file(
        "sih_quadx", api_port=0, api_target=("127.0.0.1", port), gcs_link=False,
        lockstep=lockstep, px4_params=emulator_params("sih_quadx"))


async def test_mavsdk_backend_flies_hover_and_lands() -> None:
    port, cfg = _sih_quadx(False)
    frames: list[tuple[str, int, int]] = []  # direction, msgid low byte, source component
    async with SimBridge(cfg) as sim:
        res, record = await fly_mavsdk(parse_connection(f"udpin://127.0.0.1:{port}"), _config(),
                                       tap=lambda d, f: frames.append((d, f[7], f[6])))
        assert sim.truth.position_ned_m[2] == pytest.approx(0.0, abs=0.05)
    # the recording relay saw MAVSDK's setpoints (82, compid 195) and the telemetry (31)
    assert sum(1 for d, m, c in frames if d == "out" and m == 82 and c == 195) > 1000
    assert sum(1 for d, m, c in frames if d == "in" and m == 31) > 1000
    assert res.mission_completed and res.landed and res.disarmed and not res.failsafe
    # wall-clock flight through MAVSDK's thread hops: centimetres, not the lockstep microns
    assert all(e <= 0.05 for e in res.rms_pos_err_m), res.rms_pos_err_m
    assert res.loop_rate_hz == pytest.approx(100.0, rel=0.05)
    assert len(record.rows) > 1000
    # what MAVSDK's Info plugin and the subscriptions' arrivals say (set_rate asked 100 Hz)
    assert res.autopilot_version == "1.14.3"
    rates = res.telemetry_rates_hz
    assert set(rates) == {"LOCAL_POSITION_NED", "ATTITUDE_QUATERNION"}
    assert all(80.0 < r < 120.0 for r in rates.values()), rates


async def test_mavsdk_backend_refuses_the_actuator_output() -> None:
    with pytest.raises(FlightError, match="flies --output rates"):
        await fly_mavsdk(parse_connection("udpin://127.0.0.1:1"), _config("actuators"))


async def test_mavsdk_backend_holds_then_lands_on_telemetry_loss() -> None:
    port, cfg = _sih_quadx(False)
    cut: list[float] = []
    async with SimBridge(cfg) as sim:
        def progress(d: Mapping[str, Any]) -> None:  # every 0.5 s of the mission
            if not cut and d.get("phase") == "mission" and d["pos_ned_m"][2] < -1.0:
                cut.append(d["t_s"])
                sim.params.set("SIM_FI_TLM_OFF", 3.0)

        res, _record = await fly_mavsdk(parse_connection(f"udpin://127.0.0.1:{port}"),
                                        _config(), progress=progress)
        assert sim.truth.position_ned_m[2] == pytest.approx(0.0, abs=0.05)
        assert sim.armed is False
    ev = {what.split(":")[0]: t for t, what in res.events}
    assert cut and "hold" in ev and "land" in ev, res.events
    # 0.2 s timeout to the hold, 1 s on hold to the landing (wall clock, 100 Hz, thread hops)
    assert 0.18 <= ev["hold"] - cut[0] <= 0.35  # last sample was just before the cut
    assert ev["land"] - ev["hold"] == pytest.approx(1.0, abs=0.15)
    assert res.failsafe.startswith("telemetry stale") and not res.mission_completed
    assert res.landed and res.disarmed  # PX4 Hold and Land on its own estimate


async def test_mavsdk_backend_refuses_a_lockstep_emulator_before_arming() -> None:
    # MAVSDK has no lockstep: its setpoints would advance the emulator's time at their rate
    port, cfg = _sih_quadx(True)
    async with SimBridge(cfg) as sim:
        with pytest.raises(FlightError, match=r"clock ran 0\.\d\dx wall time.*no lockstep"):
            await fly_mavsdk(parse_connection(f"udpin://127.0.0.1:{port}"), _config())
        assert sim.armed is False


async def test_mavsdk_backend_lands_when_the_autopilot_leaves_offboard() -> None:
    from sim_bridge.modes import Mode

    port, cfg = _sih_quadx(False)
    switched: list[float] = []
    async with SimBridge(cfg) as sim:
        def progress(d: Mapping[str, Any]) -> None:  # every 0.5 s of the mission
            if not switched and d.get("phase") == "mission" and d["pos_ned_m"][2] < -1.0:
                switched.append(d["t_s"])
                sim.autopilot.commander.set_mode(sim.time_s, Mode.HOLD)  # a GCS's switch

        res, _record = await fly_mavsdk(parse_connection(f"udpin://127.0.0.1:{port}"),
                                        _config(), progress=progress)
        assert sim.armed is False
    assert switched and res.failsafe == "the autopilot left OFFBOARD (mode HOLD)"
    land = [t for t, what in res.events if what.startswith("land:")]
    assert land and 0.0 < land[0] - switched[0] <= 1.2  # the next 1 Hz heartbeat
    assert not res.mission_completed and res.landed and res.disarmed


async def test_mavsdk_backend_refuses_a_failsafe_finding_before_arming() -> None:
    """PX4 1.13 without the offboard RC exception: the same preflight as the pymavlink fly."""
    port = free_udp_port()
    cfg = SimConfig.from_vehicle_file("sih_quadx", api_port=0, api_target=("127.0.0.1", port),
                                      gcs_link=False, px4_version=(1, 13, 3))
    async with SimBridge(cfg) as sim:
        with pytest.raises(PreflightRefused, match="`param set COM_RCL_EXCEPT 6`"):
            await fly_mavsdk(parse_connection(f"udpin://127.0.0.1:{port}"), _config())
        assert not sim.autopilot.commander.armed
