"""``twopoint sensitivity``: a real (small) study through the CLI, multirun on joblib."""

from __future__ import annotations

import json
import re
from pathlib import Path

from cli_helpers import twopoint


def test_delay_study_runs_both_arms_and_reports(tmp_path: Path) -> None:
    out = tmp_path / "sens"
    r = twopoint(
        tmp_path, "sensitivity", f"out={out}", "laps=1", "quick=true", "only=[delay]", timeout=900
    )
    assert r.returncode == 0, r.stderr[-2000:]
    jobs = sorted((out / "delay").glob("job*/metrics.json"))
    assert len(jobs) == 4  # 2 delays x compensation on/off, one multirun
    runs = [json.loads(p.read_text()) for p in jobs]
    labels = sorted(m["label"] for m in runs)
    assert labels == sorted(
        ["0.0/compensated", "0.0/no_compensation", "0.15/compensated", "0.15/no_compensation"]
    )
    by = {m["label"]: m for m in runs}
    # the arms really differ: without compensation the delay fit is off and nothing is predicted
    assert by["0.0/no_compensation"]["delay_estimation"] is False
    assert by["0.0/no_compensation"]["predict_s"] == 0.0
    assert by["0.0/compensated"]["predict_s"] > 0.0
    # more unmodelled delay hurts, with or without
    for arm in ("compensated", "no_compensation"):
        assert (
            by[f"0.15/{arm}"]["mean_abs_lateral_error_m"]
            > by[f"0.0/{arm}"]["mean_abs_lateral_error_m"]
        )
    report = (out / "report.md").read_text()
    assert "ideal world" in report and "without any compensation" in report
    for m in runs:  # every arm's own figure in its cell (not the paper's constant)
        cell = rf"{m['mean_abs_lateral_error_m']:.4f}( \(\d+ contacts?\))?, lock"
        assert re.search(cell, report), m["label"]
    assert (out / "delay.png").stat().st_size > 5000
