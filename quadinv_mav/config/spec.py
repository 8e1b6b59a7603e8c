"""Declarative, validated parameters for frozen dataclasses (modelled on PX4's parameter YAML).

Each dataclass field that comes from a TOML file is declared with :func:`param`, giving a
description, a unit and a range. :func:`load_dataclass` builds an instance from a mapping,
checking types, ranges and unknown keys, and raises :class:`ConfigError` naming the offending
field (``vehicle.mass_kg``) and the file it came from.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from quadinv_mav.errors import QuadinvError

T = TypeVar("T")

_MISSING = dataclasses.MISSING


class ConfigError(QuadinvError, ValueError):
    """A configuration value is missing, of the wrong type, out of range or unknown."""


@dataclasses.dataclass(frozen=True)
class ParamInfo:
    description: str
    unit: str = ""
    min: float | None = None
    max: float | None = None
    # Open bounds: ``min_exclusive`` makes ``min`` itself invalid (e.g. mass > 0).
    min_exclusive: bool = False
    choices: tuple[Any, ...] | None = None


def param(
    description: str,
    *,
    unit: str = "",
    default: Any = _MISSING,
    min: float | None = None,
    max: float | None = None,
    min_exclusive: bool = False,
    choices: tuple[Any, ...] | None = None,
) -> Any:
    """A dataclass field carrying its description, unit and valid range."""
    info = ParamInfo(description, unit, min, max, min_exclusive, choices)
    if default is _MISSING:
        return dataclasses.field(metadata={"param": info})
    if isinstance(default, list | dict):
        raise TypeError("use tuples for defaults: no global mutable defaults")
    return dataclasses.field(default=default, metadata={"param": info})


def param_info(cls: type, name: str) -> ParamInfo | None:
    for f in dataclasses.fields(cls):
        if f.name == name:
            info = f.metadata.get("param")
            return info if isinstance(info, ParamInfo) else None
    raise KeyError(name)


def _check_number(path: str, value: Any, info: ParamInfo | None, want_int: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{path}: expected a number, got {type(value).__name__} {value!r}")
    if want_int and not isinstance(value, int):
        if float(value).is_integer():
            value = int(value)
        else:
            raise ConfigError(f"{path}: expected an integer, got {value!r}")
    if isinstance(value, int):
        if abs(value) > sys.float_info.max:  # math.isfinite would raise OverflowError
            raise ConfigError(f"{path}: out of range, an integer of {value.bit_length()} bits")
    elif not math.isfinite(value):
        raise ConfigError(f"{path}: must be finite, got {value!r}")
    if info is not None:
        unit = f" {info.unit}" if info.unit else ""
        if info.min is not None:
            if info.min_exclusive and value <= info.min:
                raise ConfigError(f"{path}: {value!r}{unit} must be > {info.min}{unit}")
            if not info.min_exclusive and value < info.min:
                raise ConfigError(f"{path}: {value!r}{unit} must be >= {info.min}{unit}")
        if info.max is not None and value > info.max:
            raise ConfigError(f"{path}: {value!r}{unit} must be <= {info.max}{unit}")
    return value


def _convert(path: str, tp: Any, value: Any, info: ParamInfo | None) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        errors = []
        for a in non_none:
            try:
                return _convert(path, a, value, info)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{path}: {'; '.join(errors)}")
    if tp is float:
        return float(_check_number(path, value, info, want_int=False))
    if tp is int:
        return int(_check_number(path, value, info, want_int=True))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {value!r}")
        if info is not None and info.choices is not None and value not in info.choices:
            raise ConfigError(
                f"{path}: {value!r} is not one of {', '.join(map(str, info.choices))}"
            )
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{path}: expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(f"{path}[{i}]", args[0], v, info) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{path}: expected {len(args)} values, got {len(value)}")
        return tuple(
            _convert(f"{path}[{i}]", a, v, info)
            for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{path}: expected a table, got {type(value).__name__}")
        return load_dataclass(tp, value, path=path)
    if isinstance(tp, type) and isinstance(value, tp):
        return value
    raise ConfigError(f"{path}: unsupported value {value!r} for type {tp!r}")


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    """``typing.get_type_hints`` once per class: it evaluates the string annotations
    (``compile`` per field) and was 3/4 of the time of loading a mission segment."""
    return typing.get_type_hints(cls)


def load_dataclass(cls: type[T], data: Mapping[str, Any], *, path: str = "") -> T:
    """Build a frozen dataclass from a TOML-like mapping, validating every field.

    Unknown keys are an error (a typo must not silently fall back to a default).
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = _type_hints(cls)
    prefix = f"{path}." if path else ""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{prefix}{unknown[0]}: unknown key (known: {', '.join(sorted(fields))})")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        fpath = f"{prefix}{name}"
        if name not in data:
            if f.default is _MISSING and f.default_factory is _MISSING:
                info = f.metadata.get("param")
                what = f" ({info.description}, {info.unit})" if isinstance(info, ParamInfo) else ""
                raise ConfigError(f"{fpath}: missing{what}")
            continue
        info = f.metadata.get("param")
        kwargs[name] = _convert(
            fpath, hints[name], data[name], info if isinstance(info, ParamInfo) else None
        )
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(
            f"{prefix}{exc}" if prefix and not str(exc).startswith(prefix) else str(exc)
        ) from None


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning syntax errors and missing files into ConfigError."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from None
    except UnicodeDecodeError as exc:  # tomllib decodes the whole file first
        raise ConfigError(f"{p}: invalid TOML: not UTF-8 text (byte {exc.start}: "
                          f"{exc.reason})") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror}") from None


def load_toml_dataclass(cls: type[T], path: str | Path, *, table: str | None = None) -> T:
    """Load ``cls`` from a TOML file (optionally one top-level table of it)."""
    data: Any = read_toml(path)
    if table is not None:
        if table not in data:
            raise ConfigError(f"{path}: missing table [{table}]")
        data = data[table]
    try:
        return load_dataclass(cls, data, path=table or "")
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def describe(cls: type) -> list[tuple[str, str, str, str]]:
    """(name, unit, range, description) rows for documentation."""
    rows = []
    for f in dataclasses.fields(cls):
        info = f.metadata.get("param")
        if not isinstance(info, ParamInfo):
            continue
        lo = (
            ""
            if info.min is None
            else (f"> {info.min}" if info.min_exclusive else f">= {info.min}")
        )
        hi = "" if info.max is None else f"<= {info.max}"
        rows.append((f.name, info.unit, " ".join(x for x in (lo, hi) if x), info.description))
    return rows
