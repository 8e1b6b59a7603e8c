"""Build the compiled twins of the hot modules with mypyc (everything else is pyproject.toml).

Each module in NATIVE_MODULES stays pure Python and is the only source. For the build it is
copied to ``_<name>_native.py`` beside itself, stamped with the SHA-256 of the source, compiled
by mypyc, and the copy is removed; ``quadinv_mav/native.py`` uses the twin only when its stamp
matches the installed source. The extensions are optional: without a C compiler, or with
``QUADINV_BUILD_NATIVE=0``, the install is pure Python and works the same, only slower
(docs/BENCHMARKS.md).
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

from setuptools import setup

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from quadinv_mav.native import HOT_MODULES  # noqa: E402 - the one list (stdlib-only module)

NATIVE_MODULES = [m.replace(".", "/") + ".py" for m in HOT_MODULES]


def _twin_copy(rel: str) -> Path:
    src = HERE / rel
    data = src.read_bytes()
    dst = src.with_name(f"_{src.stem}_native.py")
    stamp = hashlib.sha256(data).hexdigest()
    dst.write_bytes(data + f'\n\nSOURCE_SHA256 = "{stamp}"\n'.encode())
    return dst


def _native_extensions() -> list[object]:
    if os.environ.get("QUADINV_BUILD_NATIVE", "1").strip() == "0":
        return []
    if not any(a.startswith(("build", "bdist", "editable", "develop", "install"))
               for a in sys.argv[1:]):
        return []  # metadata queries (egg_info, dist_info) need no compile
    try:
        from mypyc.build import mypycify
    except ImportError:
        sys.stderr.write("quadinv-mav: mypyc not available, installing the pure-Python "
                         "modules only\n")
        return []
    old = os.getcwd()
    os.chdir(HERE)
    copies: list[Path] = []
    try:
        copies = [_twin_copy(m) for m in NATIVE_MODULES]
        # mypyc type-checks the copies; the build environment has none of the runtime
        # dependencies, so imports outside them are not followed into errors
        exts = mypycify(["--ignore-missing-imports", "--follow-imports=silent",
                         *(str(c.relative_to(HERE)) for c in copies)],
                        opt_level="3", group_name="quadinv_mav_native")
    except Exception as exc:  # a failed compile must not fail the install
        sys.stderr.write(f"quadinv-mav: mypyc failed ({exc}); installing the pure-Python "
                         "modules only\n")
        return []
    finally:
        for c in copies:  # the C code is generated: the copies must not reach the wheel
            c.unlink(missing_ok=True)
        os.chdir(old)
    for ext in exts:
        ext.optional = True  # a compiler error leaves the pure module in use, not a failed install
    return list(exts)


setup(ext_modules=_native_extensions())
