"""Compiled twins of the hot pure-Python modules (mypyc), chosen at import time.

A hot module such as ``quadinv_mav/control/controller.py`` is the only source: it is plain,
typed Python that runs as it is. The build (``setup.py``) copies it to
``quadinv_mav/control/_controller_native.py``, appends ``SOURCE_SHA256`` (the SHA-256 of the
pure source), compiles the copy with mypyc into the extension module
``quadinv_mav.control._controller_native`` and deletes the copy. At import the pure module
asks :func:`twin` for its compiled twin and, when there is one built from exactly its current
source, binds its public classes to the twin's. So

- an install without a C compiler (or with ``QUADINV_BUILD_NATIVE=0``) runs the pure module;
- a stale build (the source edited after ``pip install -e .``) is never used: the stamp does
  not match, a warning says so and the pure module runs;
- ``QUADINV_NATIVE=0`` in the environment forces the pure modules at run time (to compare).

The twin shares every other module (types, errors, parameters) with the pure one, so its
outputs, exceptions and isinstance checks are the pure module's; tests check that both give
bit-identical results.
"""

from __future__ import annotations

import hashlib
import importlib
import logging
import os
from pathlib import Path
from types import ModuleType

logger = logging.getLogger(__name__)

HOT_MODULES: tuple[str, ...] = (
    "quadinv_mav.control.controller",  # the control law
    "sim_bridge.physics",  # the emulator's rigid body
    "sim_bridge.autopilot",  # rate loop, mixer, the cascade per physics step
    "sim_bridge.rate_control",  # PX4's rate PID (its state is read by the fused step)
    "sim_bridge.telemetry",  # stream contents
    "sim_bridge.streams",  # due-stream scheduling and MAVLink 2 framing
    "sim_bridge.inbound",  # the lockstep client's setpoint datagram
    "sim_bridge.failsafe",  # PX4's failsafe framework, one pass per commander pass
    "sim_bridge.commander",  # modes, arming, failsafes per quantum
    "sim_bridge.lockstep",  # the quanta a lockstep client grants, its datagram fast path
)
"""The modules setup.py compiles (each ends with ``NATIVE = native.bind_twin(...)``)."""
TWIN_SUFFIX = "_native"
"""``pkg.mod`` has the twin ``pkg._mod_native``."""
DISABLE_ENV = "QUADINV_NATIVE"
"""Set to ``0`` to run the pure modules even where twins are built."""


def twin_name(module_name: str) -> str:
    """Dotted name of the compiled twin of ``module_name`` (``a.b.mod`` -> ``a.b._mod_native``)."""
    pkg, _, leaf = module_name.rpartition(".")
    return f"{pkg}._{leaf}{TWIN_SUFFIX}" if pkg else f"_{leaf}{TWIN_SUFFIX}"


def is_twin(module_name: str) -> bool:
    """True for the name of a compiled twin itself (its copy of the selection code no-ops)."""
    leaf = module_name.rpartition(".")[2]
    return leaf.startswith("_") and leaf.endswith(TWIN_SUFFIX)


def source_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 (hex) of a source file's bytes: the stamp a twin must carry."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


_ROOT = Path(__file__).resolve().parent.parent
"""The folder holding the ``quadinv_mav`` and ``sim_bridge`` packages (repo or site-packages)."""
_GROUP: list[str] = []
_GROUP_WARNED: list[str] = []


def group_sha256() -> str:
    """SHA-256 over the sources of every module in HOT_MODULES, in order (computed once).

    The twins import each other's compiled classes directly, so one stale source makes every
    twin stale: each twin carries this stamp of the build beside its own."""
    if not _GROUP:
        h = hashlib.sha256()
        for m in HOT_MODULES:
            h.update(source_sha256(_ROOT / (m.replace(".", "/") + ".py")).encode())
        _GROUP.append(h.hexdigest())
    return _GROUP[0]


def twin(module_name: str, source_file: str) -> ModuleType | None:
    """The compiled twin of the pure module ``module_name`` (whose file is ``source_file``),
    or None when it is not built, is disabled, or was built from another version of the source.
    """
    if is_twin(module_name) or os.environ.get(DISABLE_ENV, "1").strip() == "0":
        return None
    name = twin_name(module_name)
    try:
        mod = importlib.import_module(name)
    except ImportError as exc:
        logger.debug("no compiled %s (%s): running the pure module", name, exc)
        return None
    try:
        current, group = source_sha256(source_file), group_sha256()
    except OSError as exc:  # a zipped or source-less install: nothing to compare against
        logger.warning("cannot read the sources to check the compiled %s (%s): running the "
                       "pure module", name, exc)
        return None
    if getattr(mod, "SOURCE_SHA256", None) != current:
        logger.warning("compiled %s is stale (built from another version of %s): running the "
                       "pure module; `pip install -e .` rebuilds it", name, source_file)
        return None
    if getattr(mod, "GROUP_SHA256", None) != group:
        log = logger.warning if not _GROUP_WARNED else logger.debug
        _GROUP_WARNED.append(name)
        log("compiled %s was built with other versions of the hot modules (one of "
            "native.HOT_MODULES changed since the build): running the pure modules; "
            "`pip install -e .` rebuilds them", name)
        return None
    return mod


_PURE: dict[tuple[str, str], object] = {}
"""The pure definitions that bind_twin replaced, for side-by-side checks and benchmarks."""


def pure(module_name: str, name: str) -> object:
    """The pure-Python ``name`` of ``module_name`` even when its twin is bound."""
    mod = importlib.import_module(module_name)
    return _PURE.get((module_name, name), getattr(mod, name))


def bind_twin(namespace: dict[str, object], names: tuple[str, ...]) -> bool:
    """Rebind ``names`` in a pure module's ``namespace`` (its ``globals()``) to its twin's.

    Returns True when the twin is in use. Call once, at the end of the pure module, as
    ``NATIVE = native.bind_twin(globals(), ("ClassName",))``; mypy keeps seeing the pure
    definitions, which the twin's have the same signatures as (they are the same source).
    """
    module_name, source_file = namespace.get("__name__"), namespace.get("__file__")
    if not isinstance(module_name, str) or not isinstance(source_file, str):
        return False
    mod = twin(module_name, source_file)
    if mod is None:
        return False
    for n in names:
        _PURE[(module_name, n)] = namespace[n]
        namespace[n] = getattr(mod, n)
    return True


def status(module_names: tuple[str, ...]) -> dict[str, bool]:
    """{module: runs compiled} for already importable pure modules (for ``doctor``/bench)."""
    out: dict[str, bool] = {}
    for m in module_names:
        mod = importlib.import_module(m)
        out[m] = bool(getattr(mod, "NATIVE", False))
    return out
