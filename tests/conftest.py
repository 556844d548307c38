"""Shared fixtures: simulated bags, cached for the whole test session."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from autolabel_helpers import FollowRun

from twopoint.config import compose
from twopoint.poses import read_ground_truth, write_tum
from twopoint.sim.simulate import SimulateConfig, simulate
from twopoint.sim.tracks import paper_oval


def make_sim_config(
    scenario: str, duration_s: float | None, seed: int, out: Path, **overrides: Any
) -> SimulateConfig:
    """configs/simulate.yaml composed with keyword overrides, as the CLI would; ``__`` separates nesting levels
    (``camera__enabled=False`` is ``camera.enabled=false``, ``gps__outages=[[5.0, 8.0]]``)."""
    overrides.setdefault("world", "ideal")  # the tests of the ideal world's figures; opt into field
    dotted = [f"{k.replace('__', '.')}={_yaml(v)}" for k, v in overrides.items()]
    fixed = {
        "scenario": scenario,
        "duration_s": duration_s,
        "seed": seed,
        "out": str(out),
        "progress": False,
    }
    dotted += [f"{k}={_yaml(v)}" for k, v in fixed.items()]
    return compose("simulate", dotted)  # type: ignore[no-any-return]


def _yaml(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "null"
    return str(v)


@pytest.fixture(scope="session")
def sim_config() -> Callable[..., SimulateConfig]:
    """``make_sim_config`` as a fixture, for tests that simulate themselves."""
    return make_sim_config


@pytest.fixture(scope="session")
def sim_bag(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Path]:
    """Factory ``sim_bag(scenario="solo", duration_s=20.0, seed=0, **overrides) -> Path``.

    Simulates once per distinct argument set and session (bags cached in a tmp dir). Overrides use
    ``__`` for nesting, e.g. ``sim_bag("solo", 20.0, 0, camera__enabled=False)``. For ``follow``
    the trailing car's bag is returned; the lead's is ``path.with_name("follow_lead.bag")``.
    """
    root = tmp_path_factory.mktemp("sim_bags")
    cache: dict[tuple[Any, ...], Path] = {}

    def make(
        scenario: str = "solo", duration_s: float | None = 20.0, seed: int = 0, **overrides: Any
    ) -> Path:
        key = (
            scenario,
            duration_s,
            seed,
            tuple(sorted((k, repr(v)) for k, v in overrides.items())),
        )
        if key not in cache:
            out = root / f"bag{len(cache):03d}"
            cfg = make_sim_config(scenario, duration_s, seed, out, **overrides)
            cache[key] = simulate(cfg)[-1]
        return cache[key]

    return make


@pytest.fixture(scope="session")
def field_follow(
    sim_bag: Callable[..., Path], tmp_path_factory: pytest.TempPathFactory
) -> FollowRun:
    """A 20 s field-world following run on paper_oval (seed 5), with ground-truth TUM files and
    the true centerline as CSV (the labels' geometry, not the survey's accuracy, is under test)."""
    bag = sim_bag("follow", 20.0, 5, world="field")
    lead = bag.with_name("follow_lead.bag")
    d = tmp_path_factory.mktemp("labelled")
    gt, lead_gt = d / "follow_gt.tum", d / "lead_gt.tum"
    write_tum(gt, read_ground_truth(bag))
    write_tum(lead_gt, read_ground_truth(lead))
    centerline = d / "paper_oval.csv"
    paper_oval().to_csv(centerline)
    return FollowRun(bag, lead, gt, lead_gt, centerline)


def pytest_configure(config: pytest.Config) -> None:
    """Two xdist workers share CI's two cores, so each of them and every command a test starts
    (they inherit the environment, SLURM jobs too) computes on one thread: torch's and OpenBLAS's
    default of one per core put four busy threads on two cores. Set here, before the workers
    start and before any test imports torch; a test that wants threads asks for them."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")


# The slowest groups, worker-seconds of a 2-core run (2026-12-24; `benchmarks/suite_durations.py`).
# They are handed out first (pyproject's ``--no-loadscope-reorder`` keeps this order; xdist's own
# orders by the number of tests), so the two workers finish together instead of one running the
# SLURM tests alone at the end. A stale figure only costs balance, never a test.
SLOW_GROUPS_S = {
    "tests/experiments/test_demo.py": 230.0,
    "slurm": 167.0,
    "tests/deploy/test_runtime.py": 132.0,
    "tests/localization/test_without_gps.py": 74.0,
    "tests/experiments/test_corpus.py": 72.0,
    "tests/models/test_train_outputs.py": 65.0,
    "tests/ros/test_open_loop.py": 56.0,
    "tests/autolabel/test_dataset.py": 52.0,
    "tests/experiments/test_sensitivity.py": 40.0,
    "tests/deploy/test_car_install.py": 39.0,
    "tests/calibration/test_camera.py": 37.0,
    "tests/experiments/test_drive.py": 36.0,
    "tests/ros/test_car_node.py": 33.0,
    "tests/calibration/test_vehicle.py": 30.0,
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``-n 2 --dist loadgroup``, pyproject's addopts) a module's tests stay
    on one worker, so its module fixtures are made once; the SLURM tests share one group, so one
    worker starts the one-node cluster (two slurmd of the same node name would fight), and the
    tests of the real localization bag share one, so its session fixtures are computed once.
    The groups are ordered slowest first (``SLOW_GROUPS_S``), each group's tests in their order."""
    root = Path(str(config.rootpath))
    weight: dict[str, float] = {}
    for item in items:
        path = Path(str(item.fspath))
        group = "slurm" if path.parent.name == "slurm" else str(path)
        if {"real_all_gps", "real_no_gps"} & set(getattr(item, "fixturenames", ())):
            group = "real_localization_bag"
        item.add_marker(pytest.mark.xdist_group(group))
        rel = path.relative_to(root).as_posix() if path.is_relative_to(root) else str(path)
        weight[item.nodeid] = SLOW_GROUPS_S.get("slurm" if group == "slurm" else rel, 0.0)
    items.sort(key=lambda it: -weight[it.nodeid])  # stable: the rest keep the collection's order
