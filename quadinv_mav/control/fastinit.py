"""Fast positional constructors for the frozen slotted dataclasses of the hot path.

A frozen dataclass's ``__init__`` sets each field through ``object.__setattr__``; calling the
slot descriptors' setters directly does the same in about a third of the time (measured 3.7 us
-> 1.8 us for ControlOutput). The generated function takes every field, positionally, in
declaration order, and performs no validation: use it only where the values are already typed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def fast_constructor(cls: type[T]) -> Callable[..., T]:
    """``make(v0, v1, ...)`` building ``cls`` from all of its fields in declaration order."""
    if not dataclasses.is_dataclass(cls) or not hasattr(cls, "__slots__"):
        raise TypeError(f"{cls!r} is not a slotted dataclass")
    names = [f.name for f in dataclasses.fields(cls)]
    setters = [getattr(cls, n).__set__ for n in names]
    params = ", ".join(f"s{i}" for i in range(len(names)))
    args = ", ".join(f"a{i}" for i in range(len(names)))
    body = "".join(f"        s{i}(o, a{i})\n" for i in range(len(names)))
    # setters and the class as closure cells (LOAD_DEREF), as a hand-written factory would have
    src = (f"def factory(new, cls, {params}):\n"
           f"    def make({args}):\n"
           f"        o = new(cls)\n{body}"
           f"        return o\n"
           f"    return make\n")
    ns: dict[str, object] = {}
    exec(src, ns)
    factory = ns["factory"]
    assert callable(factory)
    make = factory(object.__new__, cls, *setters)
    make.__doc__ = f"Positional {cls.__name__} constructor ({', '.join(names)})."
    return make
