"""Helpers of the CLI tests: run ``twopoint`` as a user would and read its one error line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest


def twopoint(
    cwd: Path | None, *args: str, timeout: float = 120
) -> subprocess.CompletedProcess[str]:
    """Run ``twopoint <args>`` as a user would, in ``cwd`` (None: here), capturing its output."""
    return subprocess.run(
        [sys.executable, "-m", "twopoint.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
    )


def error_line(res: subprocess.CompletedProcess[str], command: str) -> str:
    """The single stderr line of a failed command, checked for the error format and exit code 2."""
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(f"twopoint {command}: error: "), lines[0]
    return lines[0]


def files_under(root: Path) -> list[Path]:
    """Every file under ``root`` (empty if it does not exist)."""
    return sorted(p for p in root.rglob("*") if p.is_file()) if root.exists() else []


def make_good_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real 5 s simulated bag without camera."""
    out = tmp_path_factory.mktemp("good")
    res = twopoint(
        out,
        "simulate",
        "scenario=solo",
        "duration_s=5",
        "seed=0",
        "camera.enabled=false",
        "progress=false",
        f"out={out}",
    )
    assert res.returncode == 0, res.stderr
    (bag,) = out.glob("*.bag")
    return bag
