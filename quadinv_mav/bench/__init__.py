"""Benchmarks behind `quadinv-mav bench`: one module per measured part.

Each section module defines ``run(quick: bool) -> dict[str, object]`` returning the JSON keys
it owns (for example ``controller_step_us``); the command merges them into one object.
"""

SECTIONS: tuple[str, ...] = ("controller", "sim", "loop", "replay", "mqtt", "campaign",
                             "faults")
