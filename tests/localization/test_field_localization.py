"""Localization in the field world: terrain, correlated RTK with float episodes and latency,
Hall-quantised wheels with radius errors, IMU errors — the estimator is told none of the draws."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from autolabel_helpers import FollowRun
from cli_helpers import twopoint

from twopoint.bags import read_messages, slice_bag
from twopoint.config import compose
from twopoint.localization.dead_reckoning import dead_reckon
from twopoint.localization.evaluate import errors, first_pose_drift
from twopoint.localization.mounting import resolve_mounting
from twopoint.localization.pipeline import localize_samples, read_samples
from twopoint.poses import read_ground_truth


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


@pytest.mark.parametrize("mode, rmse_m, max_2s_m", [("batch", 0.03, 0.05), ("online", 0.05, 0.10)])
def test_field_bag_sliced_in_motion_localises_from_its_first_second(
    field_follow: FollowRun, tmp_path: Path, mode: str, rmse_m: float, max_2s_m: float
) -> None:
    """The follower's field bag cut 8 s in (at speed, in a curve's approach): horizontal RMSE over
    the slice and the max in its first 2 s, with GPS (issue 17's lines; the estimate starts from
    what the slice's first second says, not from rest)."""
    cut = tmp_path / "sliced.bag"
    slice_bag(field_follow.bag, cut, 8.0)
    gt = read_ground_truth(cut)
    speed0_mps = float(np.hypot(*gt.velocity_world[0, :2]))
    assert speed0_mps > 2.0  # the slice starts in motion
    cfg = compose("localize", ["bag=x", "out=y", "estimator.progress=false"])
    samples, parser = read_samples(cut, cfg.sensors, progress=False)
    tr = localize_samples(samples, parser, cfg.sensors, cfg.estimator, mode).trajectory
    t_est, t_gt = tr.t_ns * 1e-9, gt.t_ns * 1e-9
    whole = errors(t_est, tr.world_T_base, t_gt, gt.world_T_base)
    t0 = t_est[0] - t_gt[0]
    first = errors(t_est, tr.world_T_base, t_gt, gt.world_T_base, window_s=(t0, t0 + 2.0))
    print(
        f"\n{mode}: RMSE {whole['horizontal_rmse_m']:.3f} m, first 2 s max "
        f"{first['horizontal_max_m']:.3f} m (start at {speed0_mps:.2f} m/s)"
    )
    assert whole["coverage"] > 0.95
    assert whole["horizontal_rmse_m"] <= rmse_m
    assert first["horizontal_max_m"] <= max_2s_m


def _no_gps_and_dead_reckoning(bag: Path) -> tuple[float, float, float]:
    """(fused no-GPS final error m, dead reckoning's m, path m) against the bag's ground truth."""
    cfg = compose(
        "localize",
        ["bag=x", "out=y", "estimator.progress=false", "sensors.topics.gps=null"],
    )
    samples, parser = read_samples(bag, cfg.sensors, progress=False)
    res = localize_samples(samples, parser, cfg.sensors, cfg.estimator, "batch")
    sensors, m = resolve_mounting(samples, copy.deepcopy(cfg.sensors))
    dr = dead_reckon(samples, sensors, m).trajectory
    gt = read_ground_truth(bag)
    f_fu, path = first_pose_drift(res.trajectory, gt)
    f_dr, _ = first_pose_drift(dr, gt)
    return f_fu, f_dr, path


def test_field_follow_without_gps_is_never_worse_than_dead_reckoning(
    field_follow: FollowRun, tmp_path: Path
) -> None:
    """Both cars of a field following run, whole and sliced to start in motion 8 s in: the fused
    no-GPS estimate ends within dead reckoning's error + 10 % + 0.05 m. Before the noise floor
    without GPS and the gravity start with the motion removed, the sliced follower ended 0.50 m
    off on tight_peanut where dead reckoning ended 0.22 m (benchmarks/bench_field_slices.py)."""
    for bag in (field_follow.bag, field_follow.lead_bag):
        cut = tmp_path / f"sliced_{bag.name}"
        slice_bag(bag, cut, 8.0)
        for b in (bag, cut):
            f_fu, f_dr, path = _no_gps_and_dead_reckoning(b)
            print(f"\n{b.name}: fused {f_fu:.3f} m, dead reckoning {f_dr:.3f} m of {path:.1f} m")
            assert f_fu <= 1.1 * f_dr + 0.05, (b.name, f_fu, f_dr)
            assert 100 * f_fu / path <= 3.0, (b.name, f_fu, path)
