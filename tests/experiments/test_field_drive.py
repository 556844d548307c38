"""Driving in the field world: the car-side stack is told none of the draws (the actuation delay,
trim, servo, terrain, RTK errors, wheel radii) and still holds the line; 2 laps a run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from cli_helpers import twopoint


def _drive(tmp_path: Path, extra_delay_s: float) -> dict:
    out = tmp_path / f"d{extra_delay_s}"
    r = twopoint(
        None,
        "drive",
        "world=field",
        "laps=2",
        "seed=1",
        f"actuation.extra_delay_s={extra_delay_s}",
        "write_bag=false",
        "progress=false",
        f"out={out}",
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads((out / "metrics.json").read_text())


@pytest.mark.parametrize(
    ("extra_delay_s", "limit_m", "lock_limit"), [(0.0, 0.10, 0.02), (0.05, 0.15, 0.05)]
)
def test_field_drive_holds_the_surveyed_line(
    tmp_path: Path, extra_delay_s: float, limit_m: float, lock_limit: float
) -> None:
    m = _drive(tmp_path, extra_delay_s)
    assert m["world"] == "field" and m["centerline"].endswith("survey/centerline.csv")
    assert m["laps_completed"] == 2 and m["boundary_contacts"] == 0
    assert m["mean_abs_lateral_error_surveyed_m"] <= limit_m
    assert m["full_lock_fraction"] < lock_limit
    # the car found out how late its commands act (the fit reads a little long: the servo's
    # deadband, backlash and lag fold into it) without being told the drawn delay
    assert m["actuation_delay_s"] > 0.02 + extra_delay_s - 1e-9
    assert m["actuation_delay_s"] - 0.005 <= m["estimated_actuation_delay_s"]
    assert m["estimated_actuation_delay_s"] <= m["actuation_delay_s"] + 0.06
