"""Where the test suite's time goes: worker-seconds per xdist group from a ``--durations=0`` log.

``python -m pytest -q --durations=0 > suite.log; python benchmarks/suite_durations.py suite.log
[--top 15] [--out benchmarks/results/suite_durations.json]``

Sums each test's setup, call and teardown per group (a module; the SLURM tests are one group, as
in tests/conftest.py), prints the slowest groups, the total and the run's wall time, and writes
JSON. ``tests/conftest.py``'s ``SLOW_GROUPS_S`` (the order the groups are handed to the workers)
is refreshed from this table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
from collections import Counter
from pathlib import Path

OUT = Path(__file__).parent / "results" / "suite_durations.json"
ROW = re.compile(r"^(\d+(?:\.\d+)?)s (setup|call|teardown)\s+(\S+)")
SUMMARY = re.compile(r"(\d+) passed.* in (\d+(?:\.\d+)?)s")


def group_of(nodeid: str) -> str:
    """The xdist group of a test id (its module; every SLURM test in one)."""
    module = nodeid.split("::", 1)[0]
    return "slurm" if module.startswith("tests/slurm/") else module


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", help="pytest output with --durations=0")
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args()
    groups: Counter[str] = Counter()
    passed, wall = 0, float("nan")
    for line in Path(a.log).read_text().splitlines():
        if m := ROW.match(line):
            groups[group_of(m.group(3))] += float(m.group(1))
        elif m := SUMMARY.search(line):
            passed, wall = int(m.group(1)), float(m.group(2))
    if not groups:
        raise SystemExit(f"suite_durations: {a.log}: no durations (run pytest with --durations=0)")
    total = sum(groups.values())
    print(f"{'group':<48} {'worker-s':>9} {'share':>6}")
    for g, s in groups.most_common(a.top):
        print(f"{g:<48} {s:9.1f} {s / total:6.1%}")
    print(f"{'all ' + str(len(groups)) + ' groups':<48} {total:9.1f}")
    print(f"{passed} passed, wall {wall:.0f} s ({total / wall:.2f} workers busy on average)")
    record = {
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "log": a.log,
        "passed": passed,
        "wall_s": wall,
        "worker_s": total,
        "groups_s": dict(groups.most_common()),
    }
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2))
    print(f"-> {out}")


if __name__ == "__main__":
    main()
