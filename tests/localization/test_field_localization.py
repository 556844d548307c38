"""Localization in the field world: terrain, correlated RTK with float episodes and latency,
Hall-quantised wheels with radius errors, IMU errors — the estimator is told none of the draws."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from cli_helpers import twopoint

from twopoint.bags import read_messages


@pytest.fixture(scope="module")
def field_run(sim_bag, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 60 s field solo run (seed 6 has a 15 s RTK float episode) localised in batch mode."""
    bag = sim_bag("solo", 60.0, 6, world="field", camera__enabled=False)  # one float episode
    out = tmp_path_factory.mktemp("field_loc") / "est"
    for args in (
        ["localize", f"bag={bag}", f"out={out}", "estimator.progress=false"],
        ["localize", "evaluate", f"est={out}.tum", f"gt={bag}", f"json_out={out}_eval.json"],
    ):
        r = twopoint(None, *args, timeout=600)
        assert r.returncode == 0, r.stderr
    return bag, out


def test_field_batch_accuracy(field_run: tuple[Path, Path]) -> None:
    _, out = field_run
    ev = json.loads(Path(f"{out}_eval.json").read_text())
    assert ev["coverage"] > 0.95
    assert ev["horizontal_rmse_m"] <= 0.03
    assert ev["roll_rmse_deg"] <= 0.3 and ev["pitch_rmse_deg"] <= 0.3
    assert ev["heading_rmse_deg"] <= 0.3


def test_float_episodes_and_latency_are_counted(field_run: tuple[Path, Path]) -> None:
    bag, out = field_run
    rep = json.loads(Path(f"{out}.json").read_text())
    fixes = list(read_messages(bag, ["/gpsRoverStatus"]))
    floats = sum(1 for m in fixes if m.msg.status.status == 1)
    assert floats > 0  # the forced episodes are in the bag ...
    assert rep["gps_fixes_by_status"].get("1", 0) == floats  # ... and counted by the localizer
    assert rep["gps_fixes_not_rtk_fixed"] == floats
    assert rep["gps_latency_ms"]["median"] == pytest.approx(50.0, abs=0.5)  # the receiver's 50 ms
