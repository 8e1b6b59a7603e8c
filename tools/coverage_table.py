"""Per-package line and branch coverage from a coverage data file (tools/run-tests --coverage).

    COVERAGE_FILE=build/coverage/.coverage python tools/coverage_table.py

Prints the markdown table of docs/TESTING.md: one row per package (quadinv_mav/<sub>/,
sim_bridge/, the top-level modules of quadinv_mav), statements, branches and the covered
percentages, and the total.
"""

from __future__ import annotations

import json
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

import coverage
from coverage.exceptions import NoDataError

REPO = Path(__file__).resolve().parents[1]


def package_of(path: Path) -> str:
    rel = path.resolve().relative_to(REPO).parts
    if rel[0] == "quadinv_mav" and len(rel) > 2:
        return f"quadinv_mav/{rel[1]}"
    if rel[0] == "quadinv_mav":
        return "quadinv_mav (top-level modules)"
    return rel[0]


def main() -> int:
    cov = coverage.Coverage()
    cov.load()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "coverage.json"
        try:
            cov.json_report(outfile=str(out), ignore_errors=True)
        except NoDataError:
            print("no coverage data", file=sys.stderr)
            return 1
        report = json.loads(out.read_text())
    # statements, covered lines, branches, covered branches
    acc: dict[str, list[int]] = defaultdict(lambda: [0, 0, 0, 0])
    for f, info in report["files"].items():
        p = Path(f) if Path(f).is_absolute() else REPO / f
        if not p.resolve().is_relative_to(REPO):
            continue
        s = info["summary"]
        row = acc[package_of(p)]
        row[0] += s["num_statements"]
        row[1] += s["covered_lines"]
        row[2] += s.get("num_branches", 0)
        row[3] += s.get("covered_branches", 0)
    print("| package | statements | lines covered | branches | branches covered |")
    print("|---|---|---|---|---|")
    total = [0, 0, 0, 0]
    for name, (st, cl, br, cb) in sorted(acc.items()):
        total = [total[0] + st, total[1] + cl, total[2] + br, total[3] + cb]
        print(f"| {name} | {st} | {pct(cl, st)} | {br} | {pct(cb, br)} |")
    st, cl, br, cb = total
    print(f"| **total** | {st} | {pct(cl, st)} | {br} | {pct(cb, br)} |")
    return 0


def pct(part: int, whole: int) -> str:
    return f"{100.0 * part / whole:.1f} %" if whole else "-"


if __name__ == "__main__":
    sys.exit(main())
