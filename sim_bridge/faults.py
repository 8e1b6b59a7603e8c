"""Fault injection on the emulator's links and sensors, driven by SIM_FI_* parameters.

All randomness comes from one seeded ``random.Random`` (SIM_FI_SEED) and all delays are in
simulated time, so a lockstep run with faults is still deterministic. The tick acknowledgement
(lockstep SYSTEM_TIME) never goes through here.

Outgoing packets: loss (SIM_FI_LOSS), duplication (SIM_FI_DUP), reordering (SIM_FI_REORD: the
packet is held back and sent after the next one), latency (SIM_FI_LAT_MS) and a telemetry
dropout window (SIM_FI_TLM_OFF seconds from the moment it is set: streamed telemetry, heartbeats
included, is not sent). Incoming: loss (SIM_FI_IN_LOSS; a lost setpoint still grants lockstep
time but is not applied). Sensors: Gaussian noise on the estimate the telemetry reports
(SIM_FI_NOISE_P/V/A/G); the physics and ``sim.truth`` are never noisy.
"""

from __future__ import annotations

import collections
import random
from collections.abc import Callable
from typing import Any

from sim_bridge.params import ParamStore

Send = Callable[[bytes, Any], None]

_ATTRS = {
    "loss": "SIM_FI_LOSS", "in_loss": "SIM_FI_IN_LOSS", "latency_ms": "SIM_FI_LAT_MS",
    "duplication": "SIM_FI_DUP", "reordering": "SIM_FI_REORD",
    "telemetry_off_s": "SIM_FI_TLM_OFF", "noise_position_m": "SIM_FI_NOISE_P",
    "noise_velocity_m_s": "SIM_FI_NOISE_V", "noise_attitude_rad": "SIM_FI_NOISE_A",
    "noise_gyro_rad_s": "SIM_FI_NOISE_G", "seed": "SIM_FI_SEED",
}


class FaultInjector:
    """Attribute view of the SIM_FI_* parameters plus the machinery that applies them.

    ``sim.faults.loss = 0.2`` is the same as PARAM_SET SIM_FI_LOSS 0.2 (validated; a bad value
    raises ConfigError naming the parameter).
    """

    def __init__(self, params: ParamStore, now_us: Callable[[], int]) -> None:
        object.__setattr__(self, "_params", params)
        object.__setattr__(self, "_now_us", now_us)
        object.__setattr__(self, "rng", random.Random(int(params["SIM_FI_SEED"])))
        object.__setattr__(self, "_queue", collections.deque())
        object.__setattr__(self, "_held", None)
        object.__setattr__(self, "_tlm_off_until_us", 0)
        object.__setattr__(self, "dropped", 0)
        params.on_change(self._changed)

    def __getattr__(self, name: str) -> float:
        p = _ATTRS.get(name)
        if p is None:
            raise AttributeError(name)
        return self._params[p]

    def __setattr__(self, name: str, value: Any) -> None:
        p = _ATTRS.get(name)
        if p is None:
            object.__setattr__(self, name, value)
            return
        self._params.set(p, value)

    def _changed(self, name: str, value: float) -> None:
        if name == "SIM_FI_TLM_OFF":
            object.__setattr__(self, "_tlm_off_until_us", self._now_us() + int(value * 1e6))
        elif name == "SIM_FI_SEED":
            self.rng.seed(int(value))

    @property
    def active(self) -> bool:
        p = self._params
        return bool(p["SIM_FI_LOSS"] or p["SIM_FI_LAT_MS"] or p["SIM_FI_DUP"]
                    or p["SIM_FI_REORD"] or self._tlm_off_until_us > self._now_us()
                    or self._queue or self._held)

    def telemetry_off(self) -> bool:
        return self._now_us() < self._tlm_off_until_us

    def drop_incoming(self) -> bool:
        p = self._params["SIM_FI_IN_LOSS"]
        return p > 0.0 and self.rng.random() < p

    def send(self, data: bytes, addr: Any, send: Send, *, telemetry: bool) -> None:
        """Send one packet through the configured faults."""
        p = self._params
        rng = self.rng
        if telemetry and self.telemetry_off():
            object.__setattr__(self, "dropped", self.dropped + 1)
            return
        if p["SIM_FI_LOSS"] > 0.0 and rng.random() < p["SIM_FI_LOSS"]:
            object.__setattr__(self, "dropped", self.dropped + 1)
            return
        copies = 2 if p["SIM_FI_DUP"] > 0.0 and rng.random() < p["SIM_FI_DUP"] else 1
        for _ in range(copies):
            if p["SIM_FI_REORD"] > 0.0 and self._held is None and rng.random() < p["SIM_FI_REORD"]:
                object.__setattr__(self, "_held", (data, addr, send))
                continue
            self._out(data, addr, send)
            held = self._held
            if held is not None:
                object.__setattr__(self, "_held", None)
                self._out(*held)

    def _out(self, data: bytes, addr: Any, send: Send) -> None:
        lat_us = int(self._params["SIM_FI_LAT_MS"] * 1000)
        if lat_us > 0 or self._queue:
            self._queue.append((self._now_us() + lat_us, data, addr, send))
            self.flush()
        else:
            send(data, addr)

    def flush(self) -> None:
        """Release delayed packets that are due (called every physics step)."""
        q = self._queue
        if not q:
            return
        now = self._now_us()
        while q and q[0][0] <= now:
            _, data, addr, send = q.popleft()
            send(data, addr)

    def noise(self, std: float) -> float:
        return self.rng.gauss(0.0, std) if std > 0.0 else 0.0
