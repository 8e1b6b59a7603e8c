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
