"""`quadinv-mav sim --mqtt`: the emulator process publishes its ground truth on a real broker."""

from __future__ import annotations

import asyncio
import math
import signal
import sys
from pathlib import Path

import pytest
from mqtt_testkit import Broker, observer
from testkit import free_udp_port

pytestmark = [pytest.mark.io, pytest.mark.mqtt, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]


async def test_sim_publishes_ground_truth_under_sys_of_its_sysid(broker: Broker) -> None:
    # instance 1 is sysid 2: the default id is sys2 (what `fly` against it uses by default);
    # the prefix comes from the URL, as it would for `fly` given the same URL
    sim = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "quadinv_mav.cli.main", "sim", "--lockstep", "--instance", "1",
        "--no-gcs", "--api-port", str(free_udp_port()),
        "--api-target", f"127.0.0.1:{free_udp_port()}", "--mqtt", f"{broker.url}?prefix=lab/sim",
        "--mqtt-rate", "20", cwd=REPO, stdout=asyncio.subprocess.DEVNULL,
        stderr=asyncio.subprocess.PIPE)
    try:
        async with observer(broker, "+/+/+/ground_truth") as (_client, obs):
            first = await obs.wait_for(lambda m: m[0] == "lab/sim/sys2/ground_truth"
                                       and isinstance(m[1], dict), timeout_s=30)
            later = await obs.wait_for(lambda m: m[0] == "lab/sim/sys2/ground_truth"
                                       and m[1]["t_s"] > first[1]["t_s"] + 0.2, timeout_s=30)
    finally:
        sim.send_signal(signal.SIGINT)
        async with asyncio.timeout(30):
            _, err = await sim.communicate()
    assert sim.returncode == 0, err.decode()[-2000:]
    for _topic, body, *_ in (first, later):
        assert body["vehicle_id"] == "sys2"
        # disarmed on the ground at home: real values from sim.truth, not placeholders
        assert math.dist(body["position_ned_m"], (0.0, 0.0, 0.0)) < 0.05
        assert max(map(abs, body["velocity_ned_m_s"])) < 0.01
        assert abs(math.hypot(*body["q_ned_frd"]) - 1.0) < 1e-4
        assert len(body["euler_deg"]) == 3 and len(body["omega_frd_rad_s"]) == 3
        # simulated time: 0.0 is the real boot instant (uvloop may publish before the first
        # quantum), and the later message is 0.2 s of simulated time on
        assert body["t_s"] >= 0.0
    assert later[1]["t_s"] > 0.2
