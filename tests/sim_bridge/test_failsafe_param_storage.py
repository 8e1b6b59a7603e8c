"""Parameters persist as on PX4 SITL: a parameter file, PARAM_SET autosave,
MAV_CMD_PREFLIGHT_STORAGE (245) read / write / reset; `sim --param` still wins at boot."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from simclient import mavlink, start

from quadinv_mav.config.spec import ConfigError
from sim_bridge import SimBridge, SimConfig

pytestmark = pytest.mark.io



async def _set(client, name: str, value: float, typ: int = 9) -> None:
    fut = client.expect("PARAM_VALUE", lambda m: m.param_id == name)
    client.send(mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, typ))
    await fut


async def test_param_set_survives_a_restart_and_sim_param_still_wins(tmp_path: Path) -> None:
    path = tmp_path / "params_0.json"
    sim, client, tr = await start(param_file=path, px4_params=())
    try:
        await _set(client, "COM_OF_LOSS_T", 0.5)
        await _set(client, "MPC_XY_P", 1.5)
    finally:
        await sim.aclose()
        tr.close()
    assert json.loads(path.read_text())["params"] == {"COM_OF_LOSS_T": 0.5, "MPC_XY_P": 1.5}
    sim, client, tr = await start(param_file=path, px4_params=(("MPC_XY_P", 0.8),))
    try:
        assert sim.params["COM_OF_LOSS_T"] == 0.5  # saved
        assert sim.params["MPC_XY_P"] == 0.8  # the boot override wins, as `sim --param`
    finally:
        await sim.aclose()
        tr.close()


async def test_preflight_storage_writes_reads_and_resets(tmp_path: Path) -> None:
    path = tmp_path / "p.json"
    sim, client, tr = await start(param_file=path, px4_params=())
    try:
        sim.params.set("COM_RC_LOSS_T", 2.0)  # in process: not autosaved
        assert not path.exists()
        assert (await client.command(245, 1)).result == 0  # write
        assert json.loads(path.read_text())["params"] == {"COM_RC_LOSS_T": 2.0}
        sim.params.set("COM_RC_LOSS_T", 3.0)
        assert (await client.command(245, 0)).result == 0  # read back
        assert sim.params["COM_RC_LOSS_T"] == 2.0
        assert (await client.command(245, 2)).result == 0  # reset to defaults
        assert sim.params["COM_RC_LOSS_T"] == 0.5
        assert json.loads(path.read_text())["params"] == {}
    finally:
        await sim.aclose()
        tr.close()


async def test_preflight_storage_without_a_file_is_denied_with_a_reason(lockstep) -> None:
    _sim, client = lockstep
    assert (await client.command(245, 1)).result == mavlink.MAV_RESULT_DENIED
    assert any("sim --param-file" in m.text for m in client.log if m.get_type() == "STATUSTEXT")


def test_a_damaged_parameter_file_is_refused_clearly(tmp_path: Path) -> None:
    path = tmp_path / "bad.json"
    path.write_text("{not json")
    cfg = SimConfig.from_vehicle_file("sih_quadx", param_file=path)
    with pytest.raises(ConfigError, match="not a parameter file"):
        SimBridge(cfg)


def test_an_invalid_saved_value_is_skipped(tmp_path: Path) -> None:
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"format": "quadinv-mav sim parameters 1",
                                "params": {"COM_OF_LOSS_T": 99.0, "NO_SUCH": 1, "MPC_XY_P": 1.2}}))
    sim = SimBridge(SimConfig.from_vehicle_file("sih_quadx", param_file=path))
    assert sim.params["COM_OF_LOSS_T"] == 1.0 and sim.params["MPC_XY_P"] == 1.2
