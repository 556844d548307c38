"""One ``twopoint drive`` of a benchmark sweep, cached by its ``metrics.json`` (shared by
steering_sweep.py and appearance_drives.py, run as ``python benchmarks/<script>.py``)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


def cached_drive(
    name: str, out: Path, args: list[str], describe: Callable[[dict[str, Any]], str]
) -> dict[str, Any]:
    """The metrics of ``twopoint <args>`` (a drive writing to ``out``): read from
    ``out/metrics.json`` when there, else run now and printed as ``describe`` says; a failed
    drive is ``{"failed": <its last stderr line>}``."""
    metrics = out / "metrics.json"
    if metrics.is_file():
        return json.loads(metrics.read_text())
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "twopoint.cli", *args], capture_output=True, text=True, check=False
    )
    wall = time.perf_counter() - t0
    if r.returncode != 0 or not metrics.is_file():
        line = (r.stderr.strip().splitlines() or ["(no output)"])[-1]
        print(f"  {name}: FAILED ({line})", flush=True)
        return {"failed": line}
    m = json.loads(metrics.read_text())
    print(f"  {name}: {wall:.0f} s, {describe(m)}", flush=True)
    return m
