"""Validation of a mission given as JSON: the controller's own mission schema, nothing else.

A ``mission`` command carries the ``[mission]`` table of the TOML mission schema
(docs/ARCHITECTURE.md). It is checked with ``quadinv_mav.control.mission.mission_from_mapping``
(the same code that loads mission files, so a mission valid on disk is valid over MQTT and
vice versa); its ConfigError names the field. The table is handed on unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from quadinv_mav.config.spec import ConfigError
from quadinv_mav.control.mission import mission_from_mapping


def validate_mission(table: Any) -> Mapping[str, Any]:
    """Check a ``[mission]`` table; return it, or raise ConfigError naming the field."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"mission: expected a table, got {type(table).__name__}")
    try:
        mission_from_mapping({"mission": table})
    except ConfigError:
        raise
    except (TypeError, ValueError, KeyError, ArithmeticError) as exc:
        # The controller's checks are meant to raise ConfigError; anything else is still a
        # rejection with a reason, never a crash of the intake.
        raise ConfigError(f"mission: {exc}") from None
    return table
