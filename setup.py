"""Build the compiled twins of the hot modules with mypyc (everything else is pyproject.toml).

Each module in ``quadinv_mav.native.HOT_MODULES`` stays pure Python and is the only source. For
the build it is copied to ``_<name>_native.py`` beside itself, with its imports of the other hot
modules pointed at their twins, stamped with the SHA-256 of its source and of the whole group,
compiled by mypyc, and the copy is removed; ``quadinv_mav/native.py`` uses a twin only when both
stamps match the installed sources. The extensions are optional: without a C compiler, or with
``QUADINV_BUILD_NATIVE=0``, the install is pure Python and works the same, only slower
(docs/BENCHMARKS.md).
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
from pathlib import Path

from setuptools import setup

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
# the one list and the group stamp (a stdlib-only module)
from quadinv_mav.native import HOT_MODULES, group_sha256  # noqa: E402


def _twin_name(module: str) -> str:
    pkg, _, leaf = module.rpartition(".")
    return f"{pkg}._{leaf}_native"


def _twin_copy(module: str, group: str) -> Path:
    src = HERE / (module.replace(".", "/") + ".py")
    data = src.read_bytes()
    dst = src.with_name(f"_{src.stem}_native.py")
    stamp = hashlib.sha256(data).hexdigest()
    text = data.decode()
    # twins import each other's compiled classes directly: mypyc then reads and writes their
    # attributes as C struct fields instead of Python attribute lookups
    for other in HOT_MODULES:
        text = re.sub(rf"^from {re.escape(other)} import ", f"from {_twin_name(other)} import ",
                      text, flags=re.M)
    dst.write_text(text + f'\n\nSOURCE_SHA256 = "{stamp}"\nGROUP_SHA256 = "{group}"\n')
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
        group = group_sha256()
        copies = [_twin_copy(m, group) for m in HOT_MODULES]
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
