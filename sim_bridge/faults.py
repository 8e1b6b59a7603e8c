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
import math
import random
from collections.abc import Callable
from typing import Any

from sim_bridge.params import ParamStore

Send = Callable[[bytes, Any], None]

def _setting(param: str, doc: str) -> property:
    def get(self: FaultInjector) -> float:
        return self._params[param]

    def set_(self: FaultInjector, value: float) -> None:
        self._params.set(param, value)

    return property(get, set_, doc=f"{doc} (parameter {param})")


class FaultInjector:
    """Typed view of the SIM_FI_* parameters plus the machinery that applies them.

    ``sim.faults.loss = 0.2`` is the same as PARAM_SET SIM_FI_LOSS 0.2 (validated; a bad value
    raises ConfigError naming the parameter).
    """

    loss = _setting("SIM_FI_LOSS", "outgoing packet loss probability")
    in_loss = _setting("SIM_FI_IN_LOSS", "incoming packet loss probability")
    latency_ms = _setting("SIM_FI_LAT_MS", "outgoing latency, simulated ms")
    duplication = _setting("SIM_FI_DUP", "outgoing duplication probability")
    reordering = _setting("SIM_FI_REORD", "outgoing reordering probability")
    telemetry_off_s = _setting("SIM_FI_TLM_OFF", "telemetry dropout from now for this long, s")
    noise_position_m = _setting("SIM_FI_NOISE_P", "position noise std, m")
    noise_velocity_m_s = _setting("SIM_FI_NOISE_V", "velocity noise std, m/s")
    noise_attitude_rad = _setting("SIM_FI_NOISE_A", "attitude noise std, rad")
    noise_gyro_rad_s = _setting("SIM_FI_NOISE_G", "gyro noise std, rad/s")
    seed = _setting("SIM_FI_SEED", "random seed")

    def __init__(self, params: ParamStore, now_us: Callable[[], int]) -> None:
        self._params = params
        self._now_us = now_us
        self.rng = random.Random(int(params["SIM_FI_SEED"]))
        self._queue: collections.deque[tuple[int, bytes, Any, Send]] = collections.deque()
        self._held: tuple[bytes, Any, Send] | None = None
        self._tlm_off_until_us = 0
        self.dropped = 0
        """Packets dropped by loss or dropout so far."""
        self.bad_left = 0
        """Position / attitude samples still to corrupt (SIM_FI_BAD_N from the moment set)."""
        self._any = False
        params.on_change(self._changed)
        self._changed("", 0.0)

    def _changed(self, name: str, value: float) -> None:
        if name == "SIM_FI_TLM_OFF":
            self._tlm_off_until_us = self._now_us() + int(value * 1e6)
        elif name == "SIM_FI_SEED":
            self.rng.seed(int(value))
        elif name == "SIM_FI_BAD_N":
            self.bad_left = int(value)
        p = self._params
        self._any = bool(p["SIM_FI_LOSS"] or p["SIM_FI_LAT_MS"] or p["SIM_FI_DUP"]
                         or p["SIM_FI_REORD"] or self._tlm_off_until_us)
        self.noisy = bool(p["SIM_FI_NOISE_P"] or p["SIM_FI_NOISE_V"] or p["SIM_FI_NOISE_A"]
                          or p["SIM_FI_NOISE_G"])
        self._quiet_config = not self._any and p["SIM_FI_IN_LOSS"] <= 0.0
        """Whether any sensor noise is on (checked once per reported estimate)."""

    @property
    def active(self) -> bool:
        """Whether outgoing packets must go through :meth:`send` (cheap: checked per packet)."""
        return self._any or bool(self._queue) or self._held is not None

    def quiet(self) -> bool:
        """No fault acts on packets now: no loss, latency, duplication, reordering or dropout
        configured (either direction) and nothing delayed or held (one call on the hot path)."""
        return self._quiet_config and not self._queue and self._held is None

    @property
    def pending(self) -> bool:
        """Delayed packets are waiting for :meth:`flush`."""
        return bool(self._queue)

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
            self.dropped += 1
            return
        if p["SIM_FI_LOSS"] > 0.0 and rng.random() < p["SIM_FI_LOSS"]:
            self.dropped += 1
            return
        copies = 2 if p["SIM_FI_DUP"] > 0.0 and rng.random() < p["SIM_FI_DUP"] else 1
        for _ in range(copies):
            if p["SIM_FI_REORD"] > 0.0 and self._held is None and rng.random() < p["SIM_FI_REORD"]:
                self._held = (data, addr, send)
                continue
            self._out(data, addr, send)
            held = self._held
            if held is not None:
                self._held = None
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

    def corrupt(self, values: tuple[float, ...], kind: str) -> tuple[float, ...]:
        """One corrupted sample (SIM_FI_BAD_KIND): all NaN, or wild: ``kind`` "position"
        (x, y, z, vx, vy, vz) jumps randomly by up to 50 m per axis, "attitude" (q, rates)
        becomes a random unit quaternion. Counts down ``bad_left``."""
        self.bad_left -= 1
        if self._params["SIM_FI_BAD_KIND"] == 0:
            return tuple(math.nan for _ in values)
        rng = self.rng
        if kind == "position":  # a random jump of up to 50 m per axis, each sample its own
            return (*(v + rng.uniform(-50.0, 50.0) for v in values[:3]), *values[3:])
        q = [rng.gauss(0.0, 1.0) for _ in range(4)]
        n = math.sqrt(sum(x * x for x in q)) or 1.0
        return (*(x / n for x in q), *values[4:])

    def noise(self, std: float) -> float:
        return self.rng.gauss(0.0, std) if std > 0.0 else 0.0
