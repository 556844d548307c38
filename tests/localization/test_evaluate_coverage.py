"""``twopoint localize evaluate`` says how much of the ground truth the estimate covers."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import twopoint

import twopoint.localization.localize as localize_cmd
from twopoint.config import compose


def _evaluate(*args: str) -> subprocess.CompletedProcess[str]:
    return twopoint(None, "localize", "evaluate", *args)


@pytest.fixture(scope="module")
def estimate(sim_bag, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:  # type: ignore[no-untyped-def]
    """(TUM file of a real ``twopoint localize`` run, its bag with ground truth)."""
    bag = sim_bag("solo", 25.0, 0, camera__enabled=False)
    stem = tmp_path_factory.mktemp("coverage") / "run"
    localize_cmd.run(compose("localize", [f"bag={bag}", f"out={stem}", "estimator.progress=false"]))
    return stem.with_name("run.tum"), bag


def test_full_estimate_covers_the_run(estimate: tuple[Path, Path]) -> None:
    tum, bag = estimate
    r = _evaluate(f"est={tum}", f"gt={bag}")
    assert r.returncode == 0, r.stderr
    j = json.loads(tum.with_name("run_eval.json").read_text())
    assert j["ground_truth_s"] == pytest.approx(25.0, abs=0.05)
    assert j["coverage"] >= 0.99 and j["covered_s"] <= j["ground_truth_s"]
    line = r.stdout.strip().splitlines()[-1]
    assert line.startswith("covers ") and line.endswith("of the ground truth")
    assert f"of {j['ground_truth_s']:.2f} s ({100 * j['coverage']:.1f}%)" in line


def test_five_poses_print_the_figures_and_fail(estimate: tuple[Path, Path], tmp_path: Path) -> None:
    tum, bag = estimate
    lines = tum.read_text().splitlines()
    short = tmp_path / "short.tum"
    short.write_text("\n".join(lines[:5]) + "\n")
    stamps = np.array([float(ln.split()[0]) for ln in lines[:5]])
    r = _evaluate(f"est={short}", f"gt={bag}")
    assert r.returncode == 2, r.stdout + r.stderr
    # the figures are still printed and written
    assert "position RMSE (m)" in r.stdout and "heading RMSE (deg)" in r.stdout
    j = json.loads((tmp_path / "short_eval.json").read_text())
    assert j["pairs"] == 5 and j["min_coverage"] == 0.5
    assert j["covered_s"] == pytest.approx(np.ptp(stamps), abs=1e-6)
    assert j["coverage"] == pytest.approx(j["covered_s"] / j["ground_truth_s"])
    assert j["coverage"] < 0.01
    pct = f"{100 * j['coverage']:.1f}%"
    assert f"covers {j['covered_s']:.2f} s of {j['ground_truth_s']:.2f} s ({pct})" in r.stdout
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in r.stderr, r.stderr
    assert f"covers only {pct} of the ground truth" in err[0] and str(short) in err[0]
    assert "min_coverage" in err[0]
    # the threshold is a setting: allowed down to zero, the same estimate passes
    assert _evaluate(f"est={short}", f"gt={bag}", "min_coverage=0").returncode == 0


def test_no_pair_at_all_names_both_files(estimate: tuple[Path, Path], tmp_path: Path) -> None:
    tum, bag = estimate
    far = tmp_path / "far.tum"
    rows = [ln.split() for ln in tum.read_text().splitlines()[:50]]
    far.write_text("".join(f"{float(r[0]) + 1000.0:.9f} {' '.join(r[1:])}\n" for r in rows))
    r = _evaluate(f"est={far}", f"gt={bag}")
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in r.stderr, r.stderr
    assert str(far) in err[0] and str(bag) in err[0] and "max_diff_s" in err[0]
    assert not (tmp_path / "far_eval.json").exists()
