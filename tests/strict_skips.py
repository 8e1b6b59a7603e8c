"""Strict skips: in CI a test may only skip for a reason on ``SKIP_ALLOW_LIST``.

A pytest plugin (tests/conftest.py takes its hooks; ``-p strict_skips`` loads it alone), active
when ``CI=true`` or ``QUADINV_STRICT_SKIPS=1`` (.ci/run sets it). A test that skips for any other
reason fails in its place; a module skipped at collection (``importorskip``) cannot be turned
into a failure without aborting the collection of every other module, so it is listed at the end
of the run and the run's exit status is set to failed. xfail is not a skip and is left alone.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

import pytest

SKIP_ALLOW_LIST: tuple[tuple[str, str], ...] = (
    # platform: not Linux (tests/logs/test_tlog_writer.py, tests/sim_bridge/test_sim_cli_log.py)
    (r"needs (Linux )?/dev/full", "platform"),
    # platform: Windows, where libuv is not built (tests/unit/test_eventloop.py)
    (r"uvloop is not installed \(not on Windows\)", "platform"),
    # build: the compiled twins; these skip only without QUADINV_REQUIRE_NATIVE=1, which CI sets
    # and under which the same tests fail instead (tests/unit/test_native*.py)
    (r"QUADINV_REQUIRE_NATIVE is not set|compiled .* (is|are) not built here", "build"),
    # data: third-party logs; skip only without QUADINV_REQUIRE_SHARED_DATA=1, which CI sets and
    # under which they fail instead (tests/logs/conftest.py)
    (r"shared test log .* is absent", "data"),
    # fuzz: the Hypothesis run of each target stands in only where atheris is missing; with
    # atheris (CI) the coverage-guided run of the same targets runs (tests/fuzz/test_fuzz.py)
    (r"atheris installed: the coverage-guided run covers", "fuzz"),
)
_ALLOWED = re.compile("|".join(f"(?:{p})" for p, _ in SKIP_ALLOW_LIST))
_KEY = pytest.StashKey[list[str]]()


def strict_skips_enabled(env: Mapping[str, str]) -> bool:
    return env.get("CI", "").lower() in ("1", "true") or env.get("QUADINV_STRICT_SKIPS") == "1"


def skip_reason(rep: pytest.TestReport | pytest.CollectReport) -> str:
    """The reason a skipped report gives ("" when it is not a skip)."""
    if not rep.skipped or hasattr(rep, "wasxfail"):
        return ""
    lr = rep.longrepr
    text = lr[2] if isinstance(lr, tuple) and len(lr) == 3 else str(lr)
    return text.removeprefix("Skipped: ")


def is_allowed(reason: str) -> bool:
    return bool(_ALLOWED.search(reason))


def unexpected_skip(rep: pytest.TestReport | pytest.CollectReport) -> str:
    """Turn ``rep`` into a failure (a test) or note it (a collected module) when it skips for a
    reason not on the allow-list; return that reason ("" when the report is fine)."""
    reason = skip_reason(rep)
    if not reason or is_allowed(reason):
        return ""
    message = (f"unexpected skip (strict skips: CI=true or QUADINV_STRICT_SKIPS=1; allowed "
               f"reasons: tests/strict_skips.py SKIP_ALLOW_LIST): {reason}")
    if isinstance(rep, pytest.TestReport):
        rep.outcome = "failed"
        rep.longrepr = message
    else:
        _UNEXPECTED.append(f"{rep.nodeid}: {message}")
    return reason


_UNEXPECTED: list[str] = []


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]):
    rep = yield
    if item.config.stash.get(_KEY, None) is not None:
        unexpected_skip(rep)
    return rep


@pytest.hookimpl(wrapper=True)
def pytest_make_collect_report(collector: pytest.Collector):
    rep = yield
    if collector.config.stash.get(_KEY, None) is not None:
        unexpected_skip(rep)  # a module-level importorskip skips at collection
    return rep


def pytest_configure(config: pytest.Config) -> None:
    import os

    if strict_skips_enabled(os.environ):
        config.stash[_KEY] = _UNEXPECTED
        _UNEXPECTED.clear()


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    if config.stash.get(_KEY, None):
        terminalreporter.section("unexpected skips at collection", sep="=", red=True)
        for line in _UNEXPECTED:
            terminalreporter.line(line, red=True)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if session.config.stash.get(_KEY, None) and exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
