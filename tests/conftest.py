"""Suite-wide settings.

Hypothesis runs derandomized by default, so a CI run is reproducible and a red run is red for
everyone: examples come from a fixed seed per test. ``HYPOTHESIS_PROFILE=explore`` draws fresh
random examples (and more of them) when hunting for new failures locally; anything it finds
belongs in the test as an ``@example``.
"""

import os

from hypothesis import settings

settings.register_profile("deterministic", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True, max_examples=1000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))
