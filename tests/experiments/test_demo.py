"""``twopoint demo`` end to end, shortened (1 drive lap, no baselines), through the CLI."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from cli_helpers import twopoint


def _demo(tmp_path: Path, *overrides: str) -> subprocess.CompletedProcess[str]:
    return twopoint(None, "demo", f"out={tmp_path}", "progress=false", *overrides, timeout=300)


def test_demo_runs_every_stage_and_writes_the_report(tmp_path: Path) -> None:
    r = _demo(tmp_path / "d", "laps=1", "baselines=[]")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    last = r.stdout.strip().splitlines()[-1]
    assert last.startswith("twopoint demo: ok") and "0.2429" in last
    report = (tmp_path / "d" / "report.md").read_text()
    assert "0.2429" in report and "0.1532" in report  # the paper's figure...
    metrics = json.loads((tmp_path / "d" / "drive_tpvdcm" / "metrics.json").read_text())
    assert f"{metrics['mean_abs_lateral_error_m']:.4f}" in report  # ...beside ours
    assert metrics["centerline"].endswith("survey/centerline.csv")  # the surveyed one was used
    assert metrics["laps_completed"] == 1 and metrics["boundary_contacts"] == 0
    assert metrics["mean_abs_lateral_error_m"] < 0.3
    for png in ("trajectory.png", "signals.png"):
        assert (tmp_path / "d" / "drive_tpvdcm" / png).stat().st_size > 1000
        assert f"drive_tpvdcm/{png}" in report
    assert "camera is off" in report and "World `field`" in report  # the default world
    assert "FAILED" not in report


def test_demo_reports_a_failed_stage_and_exits_nonzero(tmp_path: Path) -> None:
    r = _demo(tmp_path / "bad", f"track={tmp_path / 'missing.csv'}", "baselines=[]")
    assert r.returncode != 0
    assert "FAILED" in r.stdout.strip().splitlines()[-1]
    report = (tmp_path / "bad" / "report.md").read_text()
    assert "| simulate survey | FAILED |" in report and "skipped" in report
