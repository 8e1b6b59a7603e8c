"""The strict-skip check (tests/strict_skips.py) on a throw-away suite, in a subprocess."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from strict_skips import SKIP_ALLOW_LIST, is_allowed

HERE = Path(__file__).resolve().parent

SUITE = '''
import sys
import pytest

def test_runs():
    assert True is not False

@pytest.mark.skipif(True, reason="MAVProxy is not installed")
def test_needs_mavproxy():
    pass

def test_platform():
    pytest.skip("needs Linux /dev/full")

@pytest.mark.xfail(reason="known", strict=True)
def test_known_bug():
    assert 1 == 2
'''
MODULE_SKIP = 'import pytest\npytest.importorskip("no_such_module_here", reason="MAVSDK missing")\n'


def _run(tmp_path: Path, files: dict[str, str], strict: bool) -> subprocess.CompletedProcess[str]:
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "QUADINV_STRICT_SKIPS")}
    if strict:
        env["QUADINV_STRICT_SKIPS"] = "1"
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "strict_skips", "-q", "-rA",
                           "-c", os.devnull, "--rootdir", str(tmp_path), str(tmp_path)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)


def test_a_skip_off_the_allow_list_fails_when_strict(tmp_path: Path) -> None:
    r = _run(tmp_path, {"test_suite.py": SUITE}, strict=True)
    assert r.returncode == 1, r.stdout
    assert "unexpected skip" in r.stdout and "MAVProxy is not installed" in r.stdout
    # a skipif skips at set-up: it becomes a set-up error; /dev/full still skips
    assert "1 passed, 1 skipped, 1 xfailed, 1 error" in r.stdout


def test_the_same_suite_passes_with_its_skips_when_not_strict(tmp_path: Path) -> None:
    r = _run(tmp_path, {"test_suite.py": SUITE}, strict=False)
    assert r.returncode == 0, r.stdout
    assert "1 passed, 2 skipped, 1 xfailed" in r.stdout


def test_a_module_skipped_at_collection_fails_the_run_when_strict(tmp_path: Path) -> None:
    files = {"test_suite.py": "def test_runs():\n    assert 2 > 1\n", "test_mod.py": MODULE_SKIP}
    r = _run(tmp_path, files, strict=True)
    assert r.returncode == 1, r.stdout
    assert "unexpected skips at collection" in r.stdout and "MAVSDK missing" in r.stdout
    assert "1 passed" in r.stdout  # the other modules still ran
    assert _run(tmp_path, files, strict=False).returncode == 0


@pytest.mark.parametrize(("reason", "allowed"), [
    ("needs /dev/full", True), ("needs Linux /dev/full", True),
    ("uvloop is not installed (not on Windows)", True),
    ("QUADINV_REQUIRE_NATIVE is not set (CI sets it)", True),
    ("the compiled quadinv_mav.control.controller is not built here", True),
    ("the emulator's compiled twins are not built here", True),
    ("shared test log ../shared/data/tlogs/x.tlog is absent (not redistributable)", True),
    ("MAVProxy is not installed", False), ("could not import 'mavsdk.asyncio'", False),
    ("MAVSDK (mavsdk.asyncio) is not installed", False), ("", False),
])
def test_the_allow_list_is_short_and_names_its_reasons(reason: str, allowed: bool) -> None:
    assert is_allowed(reason) is allowed
    assert len(SKIP_ALLOW_LIST) <= 5
