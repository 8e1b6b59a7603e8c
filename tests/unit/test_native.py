"""Compiled twins (mypyc): used only when current, and bit-identical to the pure modules."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import pytest

from quadinv_mav import native
from quadinv_mav.config.vehicle import load_vehicle, vehicle_path
from quadinv_mav.control import controller
from quadinv_mav.control.gains import gains_path, load_gains
from quadinv_mav.control.limits import load_limits
from quadinv_mav.control.types import Reference, State
from quadinv_mav.errors import ControlInputError
from quadinv_mav.paper.cases import CASES, case_trajectory, run_case

REQUIRE = os.environ.get("QUADINV_REQUIRE_NATIVE") == "1"
needs_twin = pytest.mark.skipif(
    not controller.NATIVE and not REQUIRE,
    reason="the compiled controller is not built here (no C compiler, or QUADINV_BUILD_NATIVE=0)")


def test_twin_names_follow_the_module_name() -> None:
    assert native.twin_name("quadinv_mav.control.controller") == \
        "quadinv_mav.control._controller_native"
    assert native.is_twin("quadinv_mav.control._controller_native")
    assert not native.is_twin("quadinv_mav.control.controller")


def test_the_compiled_controller_is_in_use_where_the_build_requires_it() -> None:
    if not REQUIRE:
        pytest.skip("QUADINV_REQUIRE_NATIVE is not set (CI sets it)")
    assert controller.NATIVE, "the mypyc build of quadinv_mav/control/controller.py is missing"
    assert controller.DynamicInversionController.__module__.endswith("_controller_native")


def test_a_twin_built_from_another_source_is_refused_with_a_warning(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    edited = tmp_path / "controller.py"
    edited.write_bytes(Path(controller.__file__).read_bytes() + b"\n# edited after the build\n")
    caplog.set_level(logging.DEBUG, logger="quadinv_mav.native")
    assert native.twin("quadinv_mav.control.controller", str(edited)) is None
    if controller.NATIVE:  # a built twin exists: it must be called stale
        assert any("stale" in r.message for r in caplog.records)


def test_twins_built_beside_another_version_of_any_hot_module_are_refused(
        monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    # the twins import each other's compiled classes: one edited hot source (here: a changed
    # group stamp) must retire every twin, even those whose own source is unchanged
    monkeypatch.setattr(native, "_GROUP", ["0" * 64])
    caplog.set_level(logging.WARNING, logger="quadinv_mav.native")
    assert native.twin("quadinv_mav.control.controller", controller.__file__) is None
    if controller.NATIVE:
        assert any("other versions of the hot modules" in r.message for r in caplog.records)


def test_the_group_stamp_covers_every_hot_module_source() -> None:
    assert len(native.group_sha256()) == 64
    for m in native.HOT_MODULES:
        assert (native._ROOT / (m.replace(".", "/") + ".py")).is_file(), m


def test_a_module_without_a_twin_runs_pure() -> None:
    assert native.twin("quadinv_mav.frames", native.__file__) is None


def test_the_twin_is_disabled_by_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(native.DISABLE_ENV, "0")
    assert native.twin("quadinv_mav.control.controller", controller.__file__) is None


@needs_twin
def test_compiled_and_pure_controllers_give_bit_identical_outputs_on_case_3() -> None:
    pure_cls = native.pure("quadinv_mav.control.controller", "DynamicInversionController")
    assert pure_cls is not controller.DynamicInversionController
    n = 3000
    sim = run_case(3, duration_s=n / 1000.0, keep_states=True)
    traj = case_trajectory(CASES[3], n / 1000.0)
    v, gp = load_vehicle(vehicle_path("paper")), gains_path("paper")
    fast = controller.DynamicInversionController(v, load_gains(gp), load_limits(gp))
    slow = pure_cls(v, load_gains(gp), load_limits(gp))  # type: ignore[operator]
    for i, s in enumerate(sim.states):
        t = i * 1e-3
        r = traj.reference_at(t)
        a, b = fast.update(t, s, r), slow.update(t, s, r)
        assert a == b, f"step {i}: {a} != {b}"
    assert fast.integrals == slow.integrals
    assert fast.disturbance_estimate_nwu_m_s2 == slow.disturbance_estimate_nwu_m_s2


@needs_twin
def test_the_compiled_controller_raises_the_shared_input_error() -> None:
    v, gp = load_vehicle(vehicle_path("sih_quadx")), gains_path("sih_quadx")
    ctl = controller.DynamicInversionController(v, load_gains(gp), load_limits(gp))
    bad = State((float("nan"), 0.0, 1.0), (0.0, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)
    with pytest.raises(ControlInputError, match="not finite"):
        ctl.update(0.0, bad, Reference((0.0, 0.0, 1.0)))


class _QueueLink:
    """The duck-typed link of sim_bridge.streams: a sequence number, streams and a queue."""

    def __init__(self, streams: object, dests: list[object]) -> None:
        self.seq = 0
        self.streams = streams
        self.out: dict[object, list[bytes]] = {}
        self._dests = dests

    def destinations(self) -> list[object]:
        return list(self._dests)


def _pure_and_compiled(module: str, name: str) -> tuple[object, object]:
    import importlib

    mod = importlib.import_module(module)
    pure_obj, fast_obj = native.pure(module, name), getattr(mod, name)
    if mod.NATIVE or REQUIRE:
        assert pure_obj is not fast_obj, f"{module}.{name} is not compiled"
    else:
        pytest.skip(f"the compiled {module} is not built here")
    return pure_obj, fast_obj


async def test_compiled_and_pure_streams_queue_bit_identical_frames_in_flight() -> None:
    from sim_bridge import SimBridge, SimConfig, streams
    from sim_bridge.autopilot import Setpoint
    from sim_bridge.modes import Mode
    from sim_bridge.telemetry import API_RATES_HZ, GCS_RATES_HZ

    pure_send_due, fast_send_due = _pure_and_compiled("sim_bridge.streams", "send_due")
    pure_framer_cls, fast_framer_cls = _pure_and_compiled("sim_bridge.streams", "Framer")
    pure_streams_cls = native.pure("sim_bridge.streams", "Streams")
    cfg = SimConfig.from_vehicle_file("sih_quadx", api_port=0, api_target=("127.0.0.1", 9),
                                      gcs_link=False, px4_params=(("NAV_RCL_ACT", 0),))
    async with SimBridge(cfg) as sim:
        ap = sim.autopilot
        ap.body.reset((0.5, -1.0, -5.0), yaw_rad=2.5)
        ap.commander.landed = False
        ap.commander.arm(0.0, 0.0, True)
        ap.commander.mode = Mode.OFFBOARD
        ap.setpoint = Setpoint("rates", rates_frd=(0.3, -0.2, 0.5), thrust=0.55)
        fw = sim._framer
        frames = [cls(fw.sysid, fw.packers, fw.crc_extra)
                  for cls in (pure_framer_cls, fast_framer_cls)]
        sets = []
        for streams_cls in (pure_streams_cls, streams.Streams):
            links = []
            for rates, dests in ((API_RATES_HZ, [("127.0.0.1", 9)]),
                                 (GCS_RATES_HZ, [("127.0.0.1", 7), ("10.0.0.2", 8)])):
                s = streams_cls()  # type: ignore[operator]
                for mid, hz in rates.items():
                    s.set_interval(mid, int(1e6 / hz), 0)
                s.set_interval(331, 0, 0)  # every physics step
                s.set_interval(115, 2000, 0)
                links.append(_QueueLink(s, dests))
            sets.append(links)
        queued = 0
        for _ in range(3000):  # 3 s of flight, both versions on the same state at every step
            ap.step()
            nxt = [f(links, ap.time_us, ap.dt_us, sim.telemetry.builders, framer, None)
                   for f, links, framer in zip((pure_send_due, fast_send_due), sets, frames,
                                               strict=True)]
            assert nxt[0] == nxt[1]
            for a, b in zip(*sets, strict=True):
                assert a.out == b.out and a.seq == b.seq, f"t = {ap.time_us} us"
                queued += sum(len(q) for q in a.out.values())
                a.out.clear()
                b.out.clear()
        assert queued > 3000 * 3  # ODOMETRY on both links (three destinations) every step
        assert not ap.body.on_ground


async def test_compiled_and_pure_telemetry_give_bit_identical_frames_with_noise() -> None:
    from sim_bridge import SimBridge, SimConfig
    from sim_bridge.autopilot import Setpoint
    from sim_bridge.modes import Mode

    pure_cls, fast_cls = _pure_and_compiled("sim_bridge.telemetry", "TelemetryBuilder")
    noise = (("SIM_FI_NOISE_P", 0.05), ("SIM_FI_NOISE_V", 0.02), ("SIM_FI_NOISE_A", 0.01),
             ("SIM_FI_NOISE_G", 0.003), ("SIM_FI_SEED", 7.0), ("NAV_RCL_ACT", 0))
    frames: list[list[bytes]] = [[], []]
    for cls, out in zip((pure_cls, fast_cls), frames, strict=True):
        for version in ((1, 14, 3), (1, 13, 0)):  # ODOMETRY's two velocity frames
            cfg = SimConfig.from_vehicle_file("sih_quadx", api_port=0,
                                              api_target=("127.0.0.1", 9), gcs_link=False,
                                              px4_version=version, px4_params=noise)
            async with SimBridge(cfg) as sim:
                ap = sim.autopilot
                ap.body.reset((3.0, -4.0, -5.0), yaw_rad=-2.0)
                ap.commander.landed = False
                ap.commander.arm(0.0, 0.0, True)
                ap.commander.mode = Mode.OFFBOARD
                ap.setpoint = Setpoint("rates", rates_frd=(0.4, -0.3, 0.8), thrust=0.6)
                sim.boot_unix_us = 1_765_000_000_000_000  # SYSTEM_TIME: not the wall clock
                tb = cls(sim)  # type: ignore[operator]
                for _ in range(400):
                    ap.step()
                    for mid, build in tb.builders.items():
                        out.append(sim._framer.frame(0, mid, build()))
    assert len(frames[0]) == 2 * 400 * 19
    for i, (a, b) in enumerate(zip(*frames, strict=True)):
        assert a == b, f"frame {i}: {a.hex()} != {b.hex()}"
    odometry = frames[0][list(sim.telemetry.builders).index(331)::19]
    assert len(set(odometry)) == len(odometry)  # the values move (noise and flight)


def _attitude_target_payloads() -> list[bytes]:
    """SET_ATTITUDE_TARGET payloads over the type mask, thrust_body, bad values, trimming."""
    import random
    import struct

    rng = random.Random(3)
    specials = (0.0, -0.0, 1.0, 0.3, -2.5, float("nan"), float("inf"), 1e-30, 0.2)
    out = []
    for k in range(3000):
        def f() -> float:
            return rng.choice(specials) if rng.random() < 0.2 else rng.uniform(-3.0, 3.0)
        q = (f(), f(), f(), f()) if k % 3 else (0.9, 0.1, -0.2, 0.3)
        mask = rng.choice((0, 1, 4, 7, 32, 64, 128, 128 | 32, 128 | 64, 128 | 5, 255))
        target = rng.choice((0, 1, 1, 1, 2))
        full = struct.pack("<I4fffffBBB3f", k, *q, f(), f(), f(), f(), target, 1, mask,
                           f(), f(), f())
        cut = rng.choice((51, 51, 39, 40, 45, 20, 60))
        payload = (full + bytes(10))[:cut].rstrip(b"\x00") or b"\x00"
        out.append(payload)
    return out


def test_compiled_and_pure_attitude_target_decoding_are_identical() -> None:
    from sim_bridge.autopilot import Setpoint

    pure_fn, fast_fn = _pure_and_compiled("sim_bridge.inbound", "attitude_target")
    kinds = set()
    for p in _attitude_target_payloads():
        a, b = pure_fn(p, 1), fast_fn(p, 1)  # type: ignore[operator]
        kinds.add(type(a).__name__ if not isinstance(a, Setpoint) else a.kind)
        # NaN-aware: the same kind, text or floats bit for bit (repr shows nan and -0.0)
        assert type(a) is type(b) and repr(a) == repr(b), p.hex()
    assert kinds == {"NoneType", "str", "rates", "attitude"}


def test_compiled_and_pure_single_frame_recognition_are_identical() -> None:
    from quadinv_mav.mavlink.codec import Codec

    pure_fn, fast_fn = _pure_and_compiled("sim_bridge.inbound", "single_frame_payload")
    codec = Codec("common")
    extra = bytes((codec.spec(82).crc_extra,))
    good = codec.encode(82, [1, 1, 1, 128, [1.0, 0.0, 0.0, 0.0], 0.1, 0.0, 0.0, 0.5], seq=4,
                        sysid=255, compid=190)
    cases = [good, good + b"\x00", good[:-1], good[:5], b"", good + good,
             codec.encode(0, [6, 8, 0, 0, 0, 3], seq=1, sysid=255, compid=190),
             bytes((good[0], good[1], 1)) + good[3:]]  # signed flag
    cases += [good[:i] + bytes((good[i] ^ 0x10,)) + good[i + 1:] for i in range(len(good))]
    found = 0
    for data in cases:
        a, b = pure_fn(data, 82, extra), fast_fn(data, 82, extra)  # type: ignore[operator]
        assert a == b, data.hex()
        found += a is not None
    assert pure_fn(good, 82, extra) == codec.parse_frame(good).payload  # type: ignore[operator]
    assert found == 1  # only the intact single frame (a flipped bit fails the CRC or header)


def _commander_trace(cls: object) -> list[object]:
    """A scripted flight of a Commander: stream, arm, offboard, loss, landing, auto-disarm."""
    from sim_bridge.modes import Mode
    from sim_bridge.params import ParamStore

    params = ParamStore()
    params.set("COM_DISARM_LAND", 1.0)
    params.set("NAV_RCL_ACT", 0)  # no RC failsafe: the offboard loss one
    cmd = cls(params)  # type: ignore[operator]
    trace: list[object] = []
    t = 0.0
    for k in range(4000):  # 16 s at 250 Hz
        t = k * 0.004
        if 20 <= k < 1500 or 1600 <= k < 2500:
            cmd.setpoint_received(t)
        if k == 10:
            trace.append(cmd.set_mode(t, Mode.OFFBOARD))  # refused: no setpoint yet
        if k == 400:
            trace.append(cmd.arm(t, 0.0, False))
            trace.append(cmd.set_mode(t, Mode.OFFBOARD))
        on_ground = k < 700 or k > 3000
        cmd.update(t, on_ground, k > 3000)
        trace.append((cmd.mode, cmd.armed, cmd.landed, cmd.failsafe, cmd.took_off,
                      cmd.offboard_available(t), cmd.prearm_failure(t, 0.1)))
        trace.extend(cmd.events)
        cmd.events = []
    return trace


def test_compiled_and_pure_commanders_make_the_same_decisions() -> None:
    pure_cls, fast_cls = _pure_and_compiled("sim_bridge.commander", "Commander")
    a, b = _commander_trace(pure_cls), _commander_trace(fast_cls)
    assert a == b
    from sim_bridge.commander import Event

    texts = [e.text for e in a if isinstance(e, Event)]  # one Event class for both builds
    assert "Switching to Offboard is currently not available" in texts
    assert "Armed by external command" in texts and "Mode: Offboard" in texts
    assert "Failsafe activated" in texts, texts
    assert any(isinstance(x, tuple) and len(x) == 7 and x[3] == "Offboard signal lost" for x in a)
    assert "Landing detected" in texts and "Disarmed by landing" in texts, texts


def test_every_hot_module_runs_compiled_where_the_build_requires_it() -> None:
    if not REQUIRE:
        pytest.skip("QUADINV_REQUIRE_NATIVE is not set (CI sets it)")
    status = native.status(native.HOT_MODULES)
    assert all(status.values()), f"modules running pure Python: {status}"
