"""Suite-wide settings.

Hypothesis runs derandomized by default, so a CI run is reproducible and a red run is red for
everyone: examples come from a fixed seed per test. ``HYPOTHESIS_PROFILE=explore`` draws fresh
random examples (and more of them) when hunting for new failures locally; anything it finds
belongs in the test as an ``@example``. ``QUADINV_MUTATION_EXAMPLES=N`` (set by tools/mutation,
which runs each selected test once per mutant) caps every property test at N examples.

Strict skips (``CI=true`` or ``QUADINV_STRICT_SKIPS=1``, set by .ci/run): a test that skips for
a reason not on ``SKIP_ALLOW_LIST`` fails instead (tests/strict_skips.py, docs/TESTING.md), so
a CI machine without MAVProxy or MAVSDK goes red rather than quietly testing less.
"""

import os

import pytest
from hypothesis import settings

# the strict-skip check's hooks (tests/strict_skips.py), active under CI or QUADINV_STRICT_SKIPS=1
from strict_skips import (  # noqa: F401
    pytest_configure,
    pytest_make_collect_report,
    pytest_runtest_makereport,
    pytest_sessionfinish,
    pytest_terminal_summary,
)

settings.register_profile("deterministic", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True, max_examples=1000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    cap = os.environ.get("QUADINV_MUTATION_EXAMPLES")
    if not cap:
        return
    # a mutant's run stops at its first failure (-x): plain tests first, property tests next,
    # then the ones on real sockets (``io``: the emulator's lockstep flights), slow ones last,
    # so most mutants are killed within a fraction of a second
    def cost(item: pytest.Item) -> int:
        if item.get_closest_marker("slow"):
            return 3
        if item.get_closest_marker("io"):
            return 2
        own = getattr(getattr(item, "obj", None), "_hypothesis_internal_use_settings", None)
        return 1 if own is not None else 0

    items.sort(key=cost)
    for item in items:
        fn = getattr(item, "obj", None)
        own = getattr(fn, "_hypothesis_internal_use_settings", None)
        if own is not None and own.max_examples > int(cap):
            fn._hypothesis_internal_use_settings = settings(own, max_examples=int(cap))
