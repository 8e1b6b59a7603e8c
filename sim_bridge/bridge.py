"""SimBridge: the emulated PX4 autopilot on MAVLink 2 / UDP, in lockstep or real time.

``async with SimBridge(SimConfig(vehicle=...)) as sim:`` binds PX4 SITL's UDP layout for
instance N (API link on 14580+N sending to 127.0.0.1:14540+N; GCS link on 18570+N sending to
127.0.0.1:14550), answers whoever sends, and runs the clock (see docs/ARCHITECTURE.md,
"The lockstep protocol", and sim_bridge/README.md).

Inbound frames are split with the project codec (quadinv_mav/mavlink/codec.py); the hot
setpoint messages are decoded with its precompiled structs (a datagram holding just one
SET_ATTITUDE_TARGET, the lockstep client's, by sim_bridge/inbound.py), everything else goes
through pymavlink's generated ``MAVLink.parse_buffer``. Outbound frames are encoded by the codec
(telemetry streams: sim_bridge/streams.py). The quanta themselves (physics steps, due telemetry,
the tick acknowledgement, pipelining) and the lockstep client's usual datagram are
sim_bridge/lockstep.py, compiled; this module is the asyncio side and the general path.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import math
import os
import socket
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from quadinv_mav.config.spec import ConfigError, read_toml
from quadinv_mav.config.vehicle import VehicleParams, load_vehicle, vehicle_path
from quadinv_mav.errors import LinkError
from quadinv_mav.frames import frd_to_ned
from quadinv_mav.mavlink.codec import Codec, frame_length
from quadinv_mav.mavlink.signing import SigningKey
from quadinv_mav.mavlink.transport import os_error_text
from sim_bridge import param_file
from sim_bridge.autopilot import Autopilot, Setpoint, sih_params
from sim_bridge.commander import SEV_CRITICAL, SEV_INFO, Event
from sim_bridge.estimator import EstimateModel
from sim_bridge.faults import FaultInjector
from sim_bridge.inbound import attitude_target, single_frame_payload
from sim_bridge.lockstep import Lockstep, flush_link
from sim_bridge.mission_link import MissionLink
from sim_bridge.modes import Mode
from sim_bridge.params import ParamStore, decode_value
from sim_bridge.physics import TruthState
from sim_bridge.signing_gate import SigningGate
from sim_bridge.streams import Framer, Streams, send_due
from sim_bridge.telemetry import (
    API_RATES_HZ,
    GCS_RATES_HZ,
    STREAMABLE,
    TelemetryBuilder,
)

log = logging.getLogger(__name__)

# MAV_RESULT
ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
FORCE_MAGIC = 21196
SETPOINT_IDS = frozenset((82, 84, 86, 139))
MAX_STATUSTEXT = 126
_CAPABILITIES = 1 | 4 | 8 | 16 | 64 | 128 | 256 | 1024 | 8192  # no FTP: clients use PARAM_*


@dataclass(frozen=True)
class SimConfig:
    """How to run one emulated vehicle. Ports: None = PX4 SITL layout, 0 = a free port."""

    vehicle: VehicleParams
    instance: int = 0
    lockstep: bool = True
    speed: float = 1.0
    """Real-time mode only: simulated seconds per wall second."""
    lockstep_rate_hz: int = 250
    physics_rate_hz: int = 1000
    home: tuple[float, float, float] = (47.397742, 8.545594, 488.0)
    """Home latitude, longitude (deg) and altitude AMSL (m): PX4 SITL's default (Zurich)."""
    api_port: int | None = None
    api_target: tuple[str, int] | None = None
    gcs_port: int | None = None
    gcs_target: tuple[str, int] | None = ("127.0.0.1", 14550)
    gcs_link: bool = True
    bind_host: str = "127.0.0.1"
    px4_version: tuple[int, int, int] = (1, 14, 3)
    px4_params: tuple[tuple[str, float], ...] = ()
    """PX4 parameter overrides applied at boot, last (``sim --param``): they win over the
    parameter file."""
    airframe_params: tuple[tuple[str, float], ...] = ()
    """The vehicle file's [px4_params]: PX4's airframe ``param set-default``, applied before
    the parameter file (a saved value wins)."""
    param_file: Path | None = None
    """Saved parameters (PX4's parameter file): loaded at boot, written on PARAM_SET and on
    MAV_CMD_PREFLIGHT_STORAGE (sim_bridge/param_file.py). None: nothing persists."""
    idle_grant_s: float = 0.02
    lockstep_spin_us: int = 0
    """Lockstep only: after a quantum, wait this long (us of wall time) for the client's next
    datagram by polling the socket instead of sleeping in the event loop (0 = sleep at once).
    A bounded busy wait: it saves the wake-up of an idle CPU per quantum and costs that CPU."""
    lockstep_pipeline: bool = False
    """Lockstep only: compute the next quantum while the client computes its setpoint. Each
    setpoint then takes effect one quantum after the tick that it answers (a fixed,
    deterministic link delay of 1 / lockstep_rate_hz); see docs/ARCHITECTURE.md."""
    signing_key: SigningKey | None = None
    """MAVLink 2 signing key at boot (None: unsigned until a SETUP_SIGNING sets one); see
    sim_bridge/signing_gate.py and docs/SIGNING.md."""
    require_signing: bool = False
    """With a key: accept only signed frames (and unsigned HEARTBEAT / RADIO_STATUS, as PX4)."""

    def __post_init__(self) -> None:
        if not 0 <= self.instance <= 200:
            raise ConfigError(f"instance: {self.instance} must be in 0..200")
        if not (self.speed > 0 and math.isfinite(self.speed)) or self.speed > 1000:
            raise ConfigError(f"speed: {self.speed} must be in (0, 1000]")
        if self.lockstep_pipeline and not self.lockstep:
            raise ConfigError("lockstep_pipeline: needs lockstep (not real time)")
        if not 0 <= self.lockstep_spin_us <= 10_000:
            raise ConfigError(f"lockstep_spin_us: {self.lockstep_spin_us} us must be in 0..10000")
        if self.lockstep_spin_us and not self.lockstep:
            raise ConfigError("lockstep_spin_us: needs lockstep (not real time)")
        if self.physics_rate_hz <= 0 or self.lockstep_rate_hz <= 0 \
                or self.physics_rate_hz % self.lockstep_rate_hz:
            raise ConfigError(f"physics_rate_hz: {self.physics_rate_hz} Hz must be a multiple of "
                              f"lockstep_rate_hz {self.lockstep_rate_hz} Hz")
        if 1_000_000 % self.physics_rate_hz:
            raise ConfigError(f"physics_rate_hz: {self.physics_rate_hz} Hz must divide 1e6 us")
        lat, lon, _ = self.home
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise ConfigError(f"home: latitude/longitude {lat}, {lon} out of range")

    @classmethod
    def from_vehicle_file(cls, name_or_path: str | Path, **kwargs: Any) -> SimConfig:
        """Config for ``configs/vehicles/<name>.toml`` (or a path), with its [px4_params]."""
        path = vehicle_path(name_or_path)
        vehicle = load_vehicle(path)
        table = read_toml(path).get("px4_params", {})
        if not isinstance(table, Mapping):
            raise ConfigError(f"{path}: [px4_params] must be a table")
        probe = ParamStore()
        for k, _v in table.items():
            if k not in probe:
                raise ConfigError(f"{path}: px4_params.{k}: unknown parameter")
        return cls(vehicle=vehicle, airframe_params=tuple(table.items()), **kwargs)


class _Link(asyncio.DatagramProtocol):
    """One UDP socket: remembers who talks to it and replies there."""

    def __init__(self, bridge: SimBridge, name: str, target: tuple[str, int] | None,
                 rates_hz: Mapping[int, float]) -> None:
        self.bridge = bridge
        self.name = name
        self.target = target
        self.peers: dict[Any, float] = {}
        self.transport: asyncio.DatagramTransport | None = None
        self.seq = 0
        self.parser = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser.robust_parsing = True
        self.streams = Streams()
        for mid, hz in rates_hz.items():
            self.set_interval(mid, int(1e6 / hz), 0)
        self.rx_frames = 0
        self.statustext_id = 0
        """STATUSTEXT id of the next text on this link (PX4: one counter per mavlink instance)."""
        self.out: dict[Any, list[bytes]] = {}
        self._spinning = False
        self._spin_sock: socket.socket | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: Any) -> None:
        b = self.bridge
        try:
            # the lockstep client's datagram: one SET_ATTITUDE_TARGET (compiled fast path)
            if b.fast_path is not None and b.fast_path.datagram(b, self, data, addr):
                if b.spin_s > 0.0 and not self._spinning:
                    self._spin(b)
                return
            b._on_datagram(self, data, addr)
        except Exception:  # a bad packet must never kill the emulator
            log.exception("%s link: error handling a datagram from %s", self.name, addr)
        b.flush()

    def _spin(self, b: SimBridge) -> None:
        """Lockstep: poll the socket for the client's next datagrams for up to ``b.spin_s``
        after each, handling each as the event loop would (through ``datagram_received``, so
        a tap on it sees them), then go back to the event loop (see
        SimConfig.lockstep_spin_us)."""
        sock = self._spin_sock
        if sock is None:
            assert self.transport is not None
            fd = self.transport.get_extra_info("socket").fileno()
            sock = self._spin_sock = socket.socket(fileno=os.dup(fd))
            sock.setblocking(False)
        clock = time.perf_counter
        recv = sock.recvfrom
        wait_s = b.spin_s
        self._spinning = True
        try:
            end = clock() + wait_s
            while True:
                try:
                    data, addr = recv(65536)
                except BlockingIOError:
                    if clock() > end:
                        return
                    continue
                self.datagram_received(data, addr)
                end = clock() + wait_s
        finally:
            self._spinning = False

    def close(self) -> None:
        if self._spin_sock is not None:
            self._spin_sock.close()
            self._spin_sock = None
        if self.transport is not None:
            self.transport.close()

    def error_received(self, exc: Exception) -> None:
        log.debug("%s link: %s", self.name, exc)

    @property
    def port(self) -> int:
        assert self.transport is not None
        return int(self.transport.get_extra_info("sockname")[1])

    def set_interval(self, msgid: int, interval_us: int, now_us: int) -> None:
        """Stream ``msgid`` every ``interval_us`` from ``now_us`` on (< 0: stop it)."""
        self.streams.set_interval(msgid, interval_us, now_us)

    def prune(self, now_wall: float, max_age_s: float = 10.0) -> None:
        """Forget peers not heard for ``max_age_s`` of wall time (a client that left)."""
        for a in [a for a, t in self.peers.items() if now_wall - t > max_age_s]:
            del self.peers[a]

    def destinations(self) -> list[Any]:
        if self.peers:
            return list(self.peers)
        return [self.target] if self.target is not None else []

    def raw_send(self, data: bytes, addr: Any) -> None:
        """Queue one frame for ``addr``; :meth:`flush` sends the queue as few datagrams."""
        q = self.out.get(addr)
        if q is None:
            self.out[addr] = [data]
        else:
            q.append(data)

    def flush(self) -> None:
        """Send queued frames, several per datagram (as PX4 does): lockstep.flush_link."""
        flush_link(self)


class RealtimeSchedule:
    """Absolute wall-clock deadlines of the real-time quanta (pure: the caller passes times).

    Quantum k (counted from the anchor ``t0``) is due at ``t0 + (k + 1) quantum_wall_s``: the
    wall time at which simulated time reaches its end. Deadlines never drift (no accumulated
    sleep error). A host that falls more than ``max_backlog`` quanta behind runs
    ``max_backlog`` of them and drops the rest (re-anchored on now) instead of replaying it.
    """

    SPIN_S = 1.0e-3
    """How long before a deadline the clock stops asyncio-sleeping and sleeps precisely."""
    YIELD_S = 0.3e-3
    """How long before a deadline it stops sleeping and yields to the event loop until it."""

    def __init__(self, quantum_wall_s: float, t0: float, max_backlog: int = 200) -> None:
        self.quantum_wall_s = quantum_wall_s
        self.t0 = t0
        self.k = 0
        self.max_backlog = max_backlog
        self.dropped = 0
        """Quanta dropped by re-anchoring so far."""
        # the blocking last stretch holds incoming datagrams back for up to SPIN_S: only
        # worth it while a quantum is long against the timer error
        self.spin_s = self.SPIN_S if quantum_wall_s >= 3 * self.SPIN_S else 0.0

    @property
    def next_deadline(self) -> float:
        """Wall time (s, monotonic) at which the next quantum is due."""
        return self.t0 + (self.k + 1) * self.quantum_wall_s

    def due(self, now: float) -> int:
        """Number of quanta to run now (their deadlines have passed); marks them as run."""
        n = math.floor((now - self.t0) / self.quantum_wall_s) - self.k
        if n <= 0:
            return 0
        if n > self.max_backlog:
            self.dropped += n - self.max_backlog
            self.t0 = now
            self.k = 0
            return self.max_backlog
        self.k += n
        return n

class SimBridge:
    """The emulated PX4 (see module docstring). Use as an async context manager."""

    def __init__(self, config: SimConfig, *, on_event: Callable[[Event], None] | None = None
                 ) -> None:
        self.config = config
        n = config.instance
        self.sysid = n + 1
        self.params = ParamStore()
        # vehicle-derived values first, then the overrides (through the autopilot's listener)
        self.params.set("THR_MDL_FAC", config.vehicle.thrust_model_factor)
        for k, v in sih_params(config.vehicle).items():
            self.params.set(k, v)
        self.autopilot = Autopilot(config.vehicle, self.params, config.physics_rate_hz,
                                   config.lockstep_rate_hz, seed=int(self.params["SIM_FI_SEED"]))
        # boot order as PX4 SITL: defaults and the vehicle's own values, the airframe's
        # set-default (vehicle file), the saved file, then rcS's forced sets (--param, sysid)
        self.params.set("MPC_THR_HOVER", round(config.vehicle.hover_thrust_norm, 4))
        self._param_baseline = dict(self.params.live_values)
        """Defaults + vehicle-derived values: what the parameter file stores changes from."""
        self._apply_boot_params(config.airframe_params)
        if config.param_file is not None:
            n = param_file.load(config.param_file, self.params)
            if n:
                log.info("%d parameters loaded from %s", n, config.param_file)
        self._apply_boot_params((("MAV_SYS_ID", self.sysid), *config.px4_params))
        self.autopilot.setpoint_accepted_actuator = config.px4_version < (1, 14, 0)
        self.faults = FaultInjector(self.params, lambda: self.autopilot.time_us)
        self.estimate_model = EstimateModel(self.params)
        """What the telemetry reports as the estimate (SIM_EST_*, sim_bridge/estimator.py)."""
        self.codec = Codec("common")
        self.telemetry = TelemetryBuilder(self)
        # streamed messages: precompiled payload packers and CRC seeds (codec specs)
        self._framer = Framer(
            self.sysid, {mid: self.codec.spec(mid).pack for mid in self.telemetry.builders},
            {mid: bytes((self.codec.spec(mid).crc_extra,)) for mid in self.telemetry.builders})
        self.on_event = on_event
        self.boot_unix_us = int(time.time() * 1e6)
        self.steps_per_quantum = config.physics_rate_hz // config.lockstep_rate_hz
        self.links: list[_Link] = []
        self.api: _Link | None = None
        self.gcs: _Link | None = None
        self._last_setpoint_wall = -math.inf
        self._tasks: list[asyncio.Task[None]] = []
        self._closed = asyncio.Event()
        self.quanta = 0
        """Quanta run so far."""
        self.setpoints_received = 0
        """Setpoint messages received so far (lost ones included)."""
        for mid in (82, 84, 86, 139):
            self.codec.spec(mid)  # compile the hot setpoint decoders now, not mid-flight
        self._sysid_idx = {82: 1, 84: 1, 86: 1, 139: 2}
        self._att_crc_extra = bytes((self.codec.spec(82).crc_extra,))
        self._rejected: dict[str, float] = {}
        self.mission_link = MissionLink(self)
        """The mission microservice and its link to the navigator (sim_bridge/mission_link.py)."""
        self.lockstep = Lockstep(self.autopilot, self.links, self.telemetry.builders,
                                 self._framer, self.steps_per_quantum, self.sysid,
                                 self._att_crc_extra, self.boot_unix_us,
                                 config.lockstep_pipeline)
        """The quanta (sim_bridge/lockstep.py): run_quantum, the tick, pipelining."""
        self.lockstep.estimate_model = self.estimate_model
        self.signing = SigningGate(config.signing_key, config.require_signing,
                                   lambda text, sev: self.statustext(text, sev), self.codec.name)
        """MAVLink 2 signing: the key, what is signed and accepted (sim_bridge/signing_gate.py)."""
        self.fast_path: Lockstep | None = None
        """Lockstep, no signing key: the compiled path of the client's setpoint datagram."""
        self._signing_changed()
        self.spin_s = config.lockstep_spin_us * 1e-6

    def _signing_changed(self) -> None:
        """After the key changed: sign with it (or not), and take the unsigned fast path of
        the lockstep setpoint only while there is no key."""
        state = self.signing.state
        self._framer.signer = state
        self.fast_path = self.lockstep if self.config.lockstep and state is None else None
    def _apply_boot_params(self, items: tuple[tuple[str, float], ...]) -> None:
        for k, v in items:
            try:
                self.params.set(k, v)
            except ConfigError as exc:
                raise ConfigError(f"px4_params.{exc}") from None

    def save_params(self) -> int:
        """Write the parameter file (PX4's param save); 0 without one."""
        if self.config.param_file is None:
            return 0
        return param_file.save(self.config.param_file, self.params, self._param_baseline)

    # --- lifecycle -------------------------------------------------------------------------

    async def __aenter__(self) -> SimBridge:
        loop = asyncio.get_running_loop()
        c = self.config
        n = c.instance
        api_port = 14580 + n if c.api_port is None else c.api_port
        api_target = c.api_target or ("127.0.0.1", 14540 + n)
        specs: list[tuple[str, int, tuple[str, int] | None, Mapping[int, float]]] = [
            ("api", api_port, api_target, API_RATES_HZ)]
        if c.gcs_link:
            specs.append(("gcs", 18570 + n if c.gcs_port is None else c.gcs_port, c.gcs_target,
                          GCS_RATES_HZ))
        try:
            for name, port, target, rates in specs:
                link = _Link(self, name, target, rates)
                await loop.create_datagram_endpoint(lambda link=link: link,  # type: ignore[misc]
                                                    local_addr=(c.bind_host, port))
                self.links.append(link)
        except OSError as exc:
            self._close_links()
            raise LinkError(f"sim: cannot bind UDP port {port} on {c.bind_host}: "
                            f"{os_error_text(exc)}"
                            " (another simulator or PX4 SITL running? use --instance N)"
                            ) from None
        self.api = self.links[0]
        self.gcs = self.links[1] if len(self.links) > 1 else None
        if c.lockstep:
            # the tick acknowledgements are the SYSTEM_TIME stream: a streamed SYSTEM_TIME in
            # the middle of a quantum would look like a tick to a lockstep client
            for link in self.links:
                link.set_interval(2, -1, 0)
        self._announce(Event("text", f"sim_bridge: {c.vehicle.name}, instance {n}, "
                                     f"{'lockstep' if c.lockstep else f'real time x{c.speed:g}'}, "
                                     f"API udp {self.api.port}"
                                     + (f", GCS udp {self.gcs.port}" if self.gcs else "")))
        # Everything allocated so far (pymavlink's dialect, the codec, the vehicle) lives as
        # long as the process: move it out of the collector's reach, so that a full collection
        # (otherwise several ms over those objects) cannot stall the clock mid-flight
        gc.freeze()
        clock = self._lockstep_idle if c.lockstep else self._realtime
        self._tasks.append(asyncio.create_task(clock(), name=f"sim{n}-clock"))
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        self._tasks.clear()
        self.lockstep.release()
        self._close_links()
        self._closed.set()

    def _close_links(self) -> None:
        for link in self.links:
            link.close()

    async def wait_closed(self) -> None:
        await self._closed.wait()

    # --- public state ----------------------------------------------------------------------

    @property
    def api_port(self) -> int:
        assert self.api is not None, "SimBridge not started"
        return self.api.port

    @property
    def gcs_port(self) -> int | None:
        return self.gcs.port if self.gcs is not None else None

    @property
    def truth(self) -> TruthState:
        """Ground truth now (NED/FRD, simulated time)."""
        return self.autopilot.truth()

    @property
    def time_s(self) -> float:
        return self.autopilot.time_s

    @property
    def mode(self) -> Mode:
        return self.autopilot.commander.mode

    @property
    def armed(self) -> bool:
        return self.autopilot.commander.armed

    @property
    def landed(self) -> bool:
        return self.autopilot.commander.landed

    def prearm_failure(self) -> str | None:
        return self.autopilot.commander.prearm_failure(self.autopilot.time_s,
                                                       self.autopilot.tilt())

    def battery(self) -> tuple[int, int, int]:
        """(voltage mV, current cA, remaining %): PX4 SITL's simulated battery
        (sim_bridge/battery.py), current from the thrust."""
        ap = self.autopilot
        thr = ap.thrust_sp if ap.commander.armed else 0.0
        bat = ap.commander.battery
        return int(bat.voltage_v() * 1000), int(thr * 2500), round(100 * bat.remaining)

    # --- clocks ----------------------------------------------------------------------------

    def run_quantum(self) -> None:
        """Advance simulated time by one quantum (1 / lockstep_rate_hz), queueing telemetry."""
        self.lockstep.run_quantum(self)

    def flush(self) -> None:
        """Send every link's queued frames."""
        self.lockstep.flush()

    async def _lockstep_idle(self) -> None:
        """Lockstep: grant quanta ourselves at wall-clock pace while disarmed and idle."""
        q_s = 1.0 / self.config.lockstep_rate_hz
        next_prune = time.monotonic() + 1.0
        while True:
            await asyncio.sleep(q_s)
            now = time.monotonic()
            if now > next_prune:
                next_prune = now + 1.0
                for link in self.links:
                    link.prune(now)
            self.mission_link.tick()
            if self.armed:
                continue
            if time.monotonic() - self._last_setpoint_wall > self.config.idle_grant_s:
                self.lockstep.release()
                self.run_quantum()
                self.flush()

    async def _realtime(self) -> None:
        """Real time: run each quantum at its absolute wall-clock deadline (no drift)."""
        sched = RealtimeSchedule(1.0 / (self.config.lockstep_rate_hz * self.config.speed),
                                 time.monotonic())
        spin_s = sched.spin_s
        yield_s = sched.YIELD_S
        next_prune = time.monotonic() + 1.0
        mono = time.monotonic
        while True:
            now = mono()
            n = sched.due(now)
            if n:
                for _ in range(n):
                    self.run_quantum()
                self.mission_link.tick()
                self.flush()
                if now > next_prune:
                    next_prune = now + 1.0
                    for link in self.links:
                        link.prune(now)
                continue
            rem = sched.next_deadline - now
            if rem > spin_s:
                # asyncio's timers wake up to ~1 ms late (epoll rounds up to milliseconds)
                await asyncio.sleep(rem - spin_s)
                continue
            # the last stretch (< 1 ms): a blocking sleep is precise and costs no CPU, up to
            # YIELD_S before the deadline (datagrams arriving meanwhile wait in the socket);
            # then yield to the loop (datagrams handled at once) until the deadline
            if rem > yield_s:
                time.sleep(rem - yield_s)  # noqa: ASYNC251 (bounded: < SPIN_S, see above)
            await asyncio.sleep(0)

    # --- sending ---------------------------------------------------------------------------

    def _encode(self, link: _Link, msgid: int, values: list[Any]) -> bytes:
        link.seq = (link.seq + 1) & 0xFF
        return self.codec.encode(msgid, values, seq=link.seq, sysid=self.sysid, compid=1,
                                 signer=self.signing.state)

    def send(self, link: _Link, msgid: int, values: list[Any], addr: Any = None, *,
             telemetry: bool = False) -> None:
        data = self._encode(link, msgid, values)
        dests = [addr] if addr is not None else link.destinations()
        for d in dests:
            if self.faults.active:
                self.faults.send(data, d, link.raw_send, telemetry=telemetry)
            else:
                link.raw_send(data, d)

    def _send_due(self) -> None:
        """Encode and queue every stream that is due now (the hot telemetry path, in
        sim_bridge/streams.py: without active link faults, frames go straight to the link's
        queue)."""
        ap = self.autopilot
        self.lockstep.next_due_us = send_due(
            self.links, ap.time_us, ap.dt_us, self.telemetry.builders, self._framer,
            self._send_faulty if self.faults.active else None)

    def _send_faulty(self, link: _Link, msgid: int, values: list[Any]) -> None:
        self.send(link, msgid, values, telemetry=True)

    def _frame(self, link: _Link, msgid: int, values: list[Any]) -> bytes:
        """:meth:`_encode` for the emulator's own, well-formed telemetry values: the same
        bytes as ``Codec.encode`` without its argument checks (ODOMETRY precompiled)."""
        return self._framer.frame_on(link, msgid, values)

    def statustext(self, text: str, severity: int = SEV_INFO) -> None:
        """Send ``text`` on every link as PX4's STATUSTEXT stream does
        (src/modules/mavlink/streams/STATUSTEXT.hpp, MavlinkStreamStatustext::send): one id
        per text, counted per link from 0 (also for a single chunk), and texts over 50
        characters in 50-character chunks with chunk_seq 0, 1, ...; the text is at most
        126 characters (uORB mavlink_log_s.text is char[127])."""
        text = text[:MAX_STATUSTEXT]
        for link in self.links:
            tid = link.statustext_id
            link.statustext_id = (tid + 1) & 0xFFFF
            for seq, i in enumerate(range(0, len(text), 50)):
                self.send(link, 253, [severity, text[i:i + 50], tid, seq])

    def _drain_events(self) -> None:
        events = self.autopilot.commander.events
        self.autopilot.commander.events = []
        hb = False
        for ev in events:
            if ev.kind == "mission":  # the navigator's progress: MISSION_CURRENT / _REACHED
                self.mission_link.progress()
                continue
            self._announce(ev)
            if ev.kind in ("mode", "arm", "disarm"):
                hb = True
            if ev.text:
                self.statustext(ev.text, ev.severity)
        if hb:  # PX4 sends an extra heartbeat on arming and mode changes
            for link in self.links:
                self.send(link, 0, self.telemetry.heartbeat())

    def _announce(self, ev: Event) -> None:
        log.info("%s", ev.text)
        if self.on_event is not None:
            self.on_event(ev)

    # --- receiving -------------------------------------------------------------------------

    def _add_peer(self, link: _Link, addr: Any) -> None:
        link.peers[addr] = time.monotonic()
        if len(link.peers) > 8:  # forget the oldest talkers
            for a in sorted(link.peers, key=link.peers.__getitem__)[:-8]:
                del link.peers[a]

    def _on_datagram(self, link: _Link, data: bytes, addr: Any) -> None:
        gate = self.signing if self.signing.active else None
        if gate is None:
            self._add_peer(link, addr)
            # the lockstep client's datagram: one SET_ATTITUDE_TARGET (fast path, same result)
            payload = single_frame_payload(data, 82, self._att_crc_extra)
            if payload is not None:
                link.rx_frames += 1
                self._on_setpoint(link, 82, payload, addr)
                return
        # with a signing key, a sender becomes a peer (gets telemetry) with its first
        # accepted frame: rejected frames change nothing
        new_peer = gate is not None
        codec = self.codec
        off = 0
        n = len(data)
        while off < n:
            ln = frame_length(data, off)
            if ln is None or off + ln > n:
                if data[off] in (0xFD, 0xFE):
                    break
                off += 1  # resynchronise on garbage
                continue
            frame = codec.parse_frame(data, off)
            start = off
            off += ln
            if frame is None or frame.crc_ok is False:
                continue
            if gate is not None:
                if not gate.accept(data[start:off], frame.msgid, frame.sysid, frame.compid):
                    continue
                if new_peer:
                    new_peer = False
                    self._add_peer(link, addr)
            link.rx_frames += 1
            mid = frame.msgid
            if mid in SETPOINT_IDS:
                self._on_setpoint(link, mid, frame.payload, addr)
            else:
                try:
                    msgs = link.parser.parse_buffer(data[start:off]) or []
                except mavlink.MAVError as exc:
                    log.debug("undecodable frame %d from %s: %s", mid, addr, exc)
                    continue
                for m in msgs:
                    self._dispatch(link, m, addr)

    def _for_us(self, target_system: int) -> bool:
        return target_system in (0, self.sysid)

    def _on_setpoint(self, link: _Link, mid: int, payload: bytes, addr: Any) -> None:
        ap = self.autopilot
        cmd = ap.commander
        lost = self.faults.drop_incoming()
        if mid == 82:
            sp = attitude_target(payload, self.sysid)
            if sp is None:
                return
            if not lost:
                if isinstance(sp, str):
                    self._reject_setpoint(sp)
                else:
                    ap.setpoint = sp
        elif mid == 86:
            if not lost:
                self._apply_global_setpoint(payload)
        else:
            vals = self.codec.decode(mid, payload)
            if not self._for_us(vals[self._sysid_idx[mid]]):
                return
            if not lost:
                self._apply_setpoint(mid, vals, payload)
        if not lost:
            cmd.setpoint_received(ap.time_s)
        self.setpoints_received += 1
        if self.config.lockstep:
            self._last_setpoint_wall = time.monotonic()
            self.lockstep.grant(self, link, addr)

    def _apply_setpoint(self, mid: int, v: tuple[Any, ...], payload: bytes) -> None:
        ap = self.autopilot
        if mid == 84:  # SET_POSITION_TARGET_LOCAL_NED
            sp = self._position_target(v)
            if isinstance(sp, str):
                self._reject_setpoint(sp)
            else:
                ap.setpoint = sp
        elif mid == 139:  # SET_ACTUATOR_CONTROL_TARGET
            if not ap.setpoint_accepted_actuator:
                if not getattr(self, "_act_warned", False):
                    self._act_warned = True
                    v_ = ".".join(map(str, self.config.px4_version))
                    self.statustext(f"SET_ACTUATOR_CONTROL_TARGET ignored (PX4 {v_})",
                                    SEV_CRITICAL)
                return
            _, group, _, _, controls = v
            if group != 0:
                return
            c = [float(x) if math.isfinite(x) else 0.0 for x in controls[:4]]
            ap.setpoint = Setpoint("actuator", controls=(c[0], c[1], c[2], c[3]))

    def _position_target(self, v: tuple[Any, ...]) -> Setpoint | str:
        """SET_POSITION_TARGET_LOCAL_NED values -> a position/velocity/acceleration Setpoint,
        or why PX4 refuses it (MavlinkReceiver::handle_message_set_position_target_local_ned):
        a bit set in ``type_mask`` ignores that component (as does a non-finite value);
        MAV_FRAME_LOCAL_NED takes all three, MAV_FRAME_BODY_NED velocity and acceleration
        rotated by the vehicle's attitude (position ignored); FORCE_SET with an acceleration
        and a setpoint with no component at all are refused."""
        nan = math.nan
        _, _, _, frame, mask, x, y, z, vx, vy, vz, afx, afy, afz, yaw, yaw_rate = v

        def pick(bit: int, val: float) -> float:
            return nan if mask & bit or not math.isfinite(val) else float(val)
        pos = (pick(1, x), pick(2, y), pick(4, z))
        vel = (pick(8, vx), pick(16, vy), pick(32, vz))
        acc = (pick(64, afx), pick(128, afy), pick(256, afz))
        if frame == 8:  # BODY_NED: body-axis vectors, rotated to NED; a masked axis is 0
            b = self.autopilot.body
            q = (b.qw, b.qx, b.qy, b.qz)

            def body(vec: tuple[float, float, float], bits: int) -> tuple[float, float, float]:
                if mask & bits == bits or all(c != c for c in vec):
                    return (nan, nan, nan)
                return frd_to_ned(q, (0.0 if vec[0] != vec[0] else vec[0],
                                      0.0 if vec[1] != vec[1] else vec[1],
                                      0.0 if vec[2] != vec[2] else vec[2]))
            pos, vel, acc = (nan, nan, nan), body(vel, 56), body(acc, 448)
        elif frame != 1:
            return f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported"
        has_acc = any(c == c for c in acc)
        if has_acc and mask & 512:
            return "SET_POSITION_TARGET_LOCAL_NED force not supported"
        if not (has_acc or any(c == c for c in pos) or any(c == c for c in vel)):
            return "SET_POSITION_TARGET_LOCAL_NED invalid"
        return Setpoint("position", position_ned=pos, velocity_ned=vel, accel_ned=acc,
                        yaw_rad=pick(1024, yaw), yaw_rate_rad_s=pick(2048, yaw_rate))

    def _apply_global_setpoint(self, payload: bytes) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT (MavlinkReceiver::
        handle_message_set_position_target_global_int): the position only when none of x/y/z
        is ignored, altitude AMSL (GLOBAL_INT), above home (RELATIVE_ALT_INT) or above the
        terrain (TERRAIN_ALT_INT: the flat ground at home's altitude); other frames refused."""
        v = self.codec.decode_dict(86, payload)
        if not self._for_us(v["target_system"]):
            return
        lat0, lon0, alt0 = self.config.home
        north = math.radians(v["lat_int"] / 1e7 - lat0) * 6371000.0
        east = math.radians(v["lon_int"] / 1e7 - lon0) * 6371000.0 * math.cos(math.radians(lat0))
        frame = v["coordinate_frame"]
        mask = v["type_mask"]
        if not mask & 7:
            if frame not in (5, 6, 11):
                self._reject_setpoint(
                    f"SET_POSITION_TARGET_GLOBAL_INT invalid coordinate frame {frame}")
                return
            down = -(v["alt"] - alt0) if frame == 5 else -v["alt"]
        else:
            mask |= 7
            down = 0.0
        vals = (0, 0, 0, 1, mask, north, east, down, v["vx"], v["vy"], v["vz"],
                v["afx"], v["afy"], v["afz"], v["yaw"], v["yaw_rate"])
        self._apply_setpoint(84, vals, payload)

    def _reject_setpoint(self, text: str) -> None:
        """Warn about a bad setpoint at most once per simulated second per reason."""
        t = self.autopilot.time_s
        if t - self._rejected.get(text, -math.inf) < 1.0:
            return
        self._rejected[text] = t
        log.warning("%s", text)
        self.statustext(text, 4)

    def _dispatch(self, link: _Link, m: Any, addr: Any) -> None:
        t = m.get_type()
        h = _HANDLERS.get(t)
        if h is not None:
            h(self, link, m, addr)

    # --- handlers --------------------------------------------------------------------------

    def _h_heartbeat(self, link: _Link, m: Any, addr: Any) -> None:
        # mavlink_receiver.cpp MavlinkReceiver::handle_message_heartbeat: only MAV_TYPE_GCS
        # is the data link (telemetry_status.heartbeat_type_gcs, Commander::dataLinkCheck);
        # an onboard controller's (quadinv-mav's own, MAVSDK as a companion) is not
        if m.type == 6:
            self.autopilot.commander.last_gcs_heartbeat_s = self.autopilot.time_s

    def _h_manual_control(self, link: _Link, m: Any, addr: Any) -> None:
        # ManualControlSelector.cpp isInputValid: COM_RC_IN_MODE 0 (RC only) and 4 (disabled)
        # take no MAVLink manual control
        if self._for_us(m.target) and int(self.params["COM_RC_IN_MODE"]) not in (0, 4):
            self.autopilot.commander.manual_control_received(self.autopilot.time_s, m.x, m.y,
                                                             m.z, m.r)

    def _ack(self, link: _Link, m: Any, addr: Any, command: int, result: int,
             param2: int = 0) -> None:
        self.send(link, 77, [command, result, 0, param2, m.get_srcSystem(),
                             m.get_srcComponent()], addr)

    def _h_command_long(self, link: _Link, m: Any, addr: Any) -> None:
        if not self._for_us(m.target_system) or m.target_component not in (0, 1):
            return
        p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        self._command(link, m, addr, m.command, p)

    def _h_command_int(self, link: _Link, m: Any, addr: Any) -> None:
        if not self._for_us(m.target_system) or m.target_component not in (0, 1):
            return
        p = (m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z)
        self._command(link, m, addr, m.command, p)

    def _command(self, link: _Link, m: Any, addr: Any, command: int,
                 p: tuple[float, ...]) -> None:
        ap = self.autopilot
        cmd = ap.commander
        t = ap.time_s
        result = ACCEPTED
        # MAVSDK and others send NaN for unused params: read them as 0
        p = tuple(x if math.isfinite(x) else (x if i == 6 else 0.0) for i, x in enumerate(p))
        if command == 400:  # COMPONENT_ARM_DISARM
            force = round(p[1]) == FORCE_MAGIC
            if p[0] >= 0.5:
                ok, _ = cmd.arm(t, ap.tilt(), force)
                result = ACCEPTED if ok else TEMP_REJECTED
            else:
                ok, _ = cmd.disarm(t, force)
                result = ACCEPTED if ok else DENIED
        elif command == 176:  # DO_SET_MODE
            mode = Mode.from_main_sub(int(p[1]), int(p[2])) if int(p[0]) & 1 else None
            if mode is None:
                result = UNSUPPORTED
            else:
                ok, _ = cmd.set_mode(t, mode)
                result = ACCEPTED if ok else TEMP_REJECTED
        elif command == 22:  # NAV_TAKEOFF
            if math.isfinite(p[6]):
                rel = p[6] - self.config.home[2]
                if rel > 0.5:
                    self.params.set("MIS_TAKEOFF_ALT", min(rel, 200.0))
            ok, _ = cmd.set_mode(t, Mode.TAKEOFF)
            result = ACCEPTED if ok else TEMP_REJECTED
        elif command in (21, 20, 17):  # NAV_LAND, NAV_RETURN_TO_LAUNCH, NAV_LOITER_UNLIM
            mode = {21: Mode.LAND, 20: Mode.RTL, 17: Mode.HOLD}[command]
            ok, _ = cmd.set_mode(t, mode)
            result = ACCEPTED if ok else TEMP_REJECTED
        elif command == 300:  # MISSION_START: PX4's commander switches to Mission and arms
            result = self.mission_link.start(t, p[0])
        elif command == 224:  # DO_SET_MISSION_CURRENT
            result = self.mission_link.set_current(p[0])
        elif command == 185:  # DO_FLIGHTTERMINATION
            if p[0] >= 0.5:
                cmd.disarm(t, True, "Flight termination")
        elif command == 245:  # PREFLIGHT_STORAGE
            result = self._preflight_storage(int(p[0]))
        elif command == 511:  # SET_MESSAGE_INTERVAL
            result = self._set_interval(link, int(p[0]), p[1])
        elif command == 512:  # REQUEST_MESSAGE
            result = self._request_message(link, int(p[0]), addr)
        elif command == 520:  # REQUEST_AUTOPILOT_CAPABILITIES
            result = self._request_message(link, 148, addr)
        elif command == 410:  # GET_HOME_POSITION
            result = self._request_message(link, 242, addr)
        else:
            result = UNSUPPORTED
        self._ack(link, m, addr, command, result)
        if cmd.events:
            self._drain_events()

    def _preflight_storage(self, action: int) -> int:
        """MAV_CMD_PREFLIGHT_STORAGE param1: 0 read, 1 write, 2 reset to defaults (PX4's
        Commander::handle_command: param load / save / reset_all)."""
        path = self.config.param_file
        if action not in (0, 1, 2):
            return UNSUPPORTED
        if path is None:
            self.statustext("Parameter storage: none (sim --param-file)", 4)
            return DENIED
        try:
            if action == 0:
                param_file.load(path, self.params)
            elif action == 1:
                self.save_params()
            else:
                for name, value in self._param_baseline.items():
                    self.params.set(name, value)
                self._apply_boot_params(self.config.airframe_params)
                self.save_params()
        except (OSError, ConfigError) as exc:
            log.warning("PREFLIGHT_STORAGE %d: %s", action, exc)
            self.statustext(f"Parameter storage failed: {exc}", SEV_CRITICAL)
            return FAILED
        return ACCEPTED

    def _set_interval(self, link: _Link, msgid: int, interval_us: float) -> int:
        if msgid not in STREAMABLE:
            return DENIED
        if msgid == 2 and self.config.lockstep:
            return DENIED  # in lockstep every SYSTEM_TIME is a tick acknowledgement
        if interval_us == 0:  # default rate
            hz = (API_RATES_HZ if link is self.api else GCS_RATES_HZ).get(msgid)
            iv = int(1e6 / hz) if hz else -1
        elif interval_us < 0:
            iv = -1
        else:
            iv = max(int(interval_us), self.autopilot.dt_us)  # at most the physics rate
        link.set_interval(msgid, iv, self.autopilot.time_us)
        self.lockstep.next_due_us = self.autopilot.time_us
        return ACCEPTED

    def _request_message(self, link: _Link, msgid: int, addr: Any) -> int:
        if msgid == 148:
            self.send(link, 148, self._autopilot_version(), addr)
        elif msgid in self.telemetry.builders:
            self.send(link, msgid, self.telemetry.builders[msgid](), addr)
        else:
            return UNSUPPORTED
        return ACCEPTED

    def _autopilot_version(self) -> list[Any]:
        major, minor, patch = self.config.px4_version
        sw = major << 24 | minor << 16 | patch << 8 | 255
        return [_CAPABILITIES, sw, sw, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                0x5153494D00000000 + self.config.instance, [0] * 18]

    def _param_value(self, link: _Link, name: str, addr: Any) -> None:
        v, typ = self.params.wire(name)
        self.send(link, 22, [name, v, typ, len(self.params), self.params.index(name)], addr)

    def _h_param_request_list(self, link: _Link, m: Any, addr: Any) -> None:
        if not self._for_us(m.target_system):
            return
        for name in self.params:
            self._param_value(link, name, addr)

    def _h_param_request_read(self, link: _Link, m: Any, addr: Any) -> None:
        if not self._for_us(m.target_system):
            return
        name = m.param_id
        if m.param_index >= 0:
            if m.param_index < len(self.params):
                name = self.params.name_at(m.param_index)
            else:
                return
        if name in self.params:
            self._param_value(link, name, addr)

    def _h_param_set(self, link: _Link, m: Any, addr: Any) -> None:
        if not self._for_us(m.target_system):
            return
        name = m.param_id
        if name not in self.params:
            self.statustext(f"Parameter {name} unknown", 4)
            return
        d = self.params.definition(name)
        value = decode_value(m.param_value, m.param_type if d.is_int else 9)
        try:
            self.params.set(name, value)
            self._announce(Event("text", f"param set {name} = {value:g}"))
            self._autosave()
        except ConfigError as exc:
            self.statustext(str(exc), 4)
            log.warning("PARAM_SET rejected: %s", exc)
        self._param_value(link, name, addr)  # echo the value in force, as PX4 does

    def _autosave(self) -> None:
        """PX4 saves a changed parameter by itself (param autosave)."""
        try:
            self.save_params()
        except OSError as exc:
            log.warning("parameter file %s not written: %s", self.config.param_file, exc)

    def _h_mission(self, link: _Link, m: Any, addr: Any) -> None:
        """Every MISSION_* message: the mission microservice (sim_bridge/mission_link.py)."""
        self.mission_link.handle(m, (link, addr))

    def _h_ping(self, link: _Link, m: Any, addr: Any) -> None:
        if m.target_system == 0:
            self.send(link, 4, [m.time_usec, m.seq, m.get_srcSystem(), m.get_srcComponent()],
                      addr)

    def _h_setup_signing(self, link: _Link, m: Any, addr: Any) -> None:
        """SETUP_SIGNING for us: install (or, all zeros, remove) the key (signing_gate.py)."""
        if not self._for_us(m.target_system) or m.target_component not in (0, 1):
            return
        text = self.signing.setup(bytes(m.secret_key), int(m.initial_timestamp))
        self._signing_changed()
        self._announce(Event("text", text))
        self.statustext(text, SEV_INFO)

    def _h_timesync(self, link: _Link, m: Any, addr: Any) -> None:
        if m.tc1 == 0:
            self.send(link, 111, [self.autopilot.time_us * 1000, m.ts1], addr)


_HANDLERS: dict[str, Callable[[SimBridge, _Link, Any, Any], None]] = {
    "HEARTBEAT": SimBridge._h_heartbeat,
    "MANUAL_CONTROL": SimBridge._h_manual_control,
    "COMMAND_LONG": SimBridge._h_command_long,
    "COMMAND_INT": SimBridge._h_command_int,
    "PARAM_REQUEST_LIST": SimBridge._h_param_request_list,
    "PARAM_REQUEST_READ": SimBridge._h_param_request_read,
    "PARAM_SET": SimBridge._h_param_set,
    **{name: SimBridge._h_mission for name in (
        "MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_REQUEST",
        "MISSION_REQUEST_INT", "MISSION_REQUEST_LIST", "MISSION_ACK", "MISSION_SET_CURRENT",
        "MISSION_CLEAR_ALL")},
    "PING": SimBridge._h_ping,
    "TIMESYNC": SimBridge._h_timesync,
    "SETUP_SIGNING": SimBridge._h_setup_signing,
}

__all__ = ["RealtimeSchedule", "SimBridge", "SimConfig"]
