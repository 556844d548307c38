"""Record a simulated AutoRally run as ROS1 bags (``twopoint simulate``).

``twopoint simulate scenario=solo laps=2 seed=0 track=paper_oval out=runs/`` writes
``runs/solo.bag``; ``scenario=follow`` writes ``follow.bag`` (trailing car, its camera sees the
lead) and ``follow_lead.bag`` (the leading car's sensors and ground truth, same clock). Both bags
appear only when both are complete, then ``truth.json`` (the recorded car as drawn,
sim/car_identity.py: for evaluation only). ``duration_s=20`` overrides ``laps`` for short runs.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from twopoint.atomic import write_json
from twopoint.bags import AtomicBagWriter
from twopoint.errors import TwopointError
from twopoint.sim import scenario as sc
from twopoint.sim.actuation import DrawnActuation
from twopoint.sim.calibration_scene import BOARD_FILE, CalibrationSceneConfig, simulate_calibration
from twopoint.sim.car_identity import (
    TRUTH_FILE,
    DrawnCar,
    add_distractors,
    truth_record,
    world_car,
)
from twopoint.sim.sensors import parse_outages
from twopoint.sim.tracks import load_track
from twopoint.sim.world import WorldConfig
from twopoint.track import Track


@dataclass
class SimulateConfig(WorldConfig):
    """``twopoint simulate``: the run (scenario, length, seed, track, output) in a world."""

    scenario: str = "solo"  # survey | solo | follow
    laps: float = 2.0
    duration_s: float | None = None  # overrides laps when set
    seed: int = 0
    track: str = "paper_oval"  # built-in name or path.csv
    out: str = "sim_out"  # output directory
    start_s_m: float = 0.0  # start arc length of the (trailing) car
    follow_start_gap_m: float = 3.5
    command_period_s: float = 0.025  # 40 Hz chassis commands
    progress: bool = True
    calibration: CalibrationSceneConfig = field(default_factory=CalibrationSceneConfig)


def output_paths(cfg: SimulateConfig) -> list[Path]:
    """Bags the scenario writes, the recorded (ego) car last."""
    out = Path(cfg.out)
    if cfg.scenario == CALIBRATION:
        return [out / "calibration.bag"]
    if cfg.scenario == "follow":
        return [out / "follow_lead.bag", out / "follow.bag"]
    return [out / f"{cfg.scenario}.bag"]


CALIBRATION = "calibration"  # the parked car's camera calibrated (sim/calibration_scene.py)


_NO_ACTUATION = DrawnActuation(delay_s=0.0, trim_rad=0.0, servo_tau_scale=1.0)


def _check(cfg: SimulateConfig) -> None:
    if cfg.scenario not in (*sc.SCENARIOS, CALIBRATION):
        raise TwopointError(
            f"scenario={cfg.scenario}: unknown; choose one of "
            f"{', '.join((*sc.SCENARIOS, CALIBRATION))}"
        )
    if cfg.duration_s is None and not cfg.laps > 0:
        raise TwopointError(f"laps={cfg.laps}: must be positive (or set duration_s)")
    if cfg.duration_s is not None and not cfg.duration_s > 0:
        raise TwopointError(f"duration_s={cfg.duration_s}: must be positive")
    if not cfg.command_period_s > 0:
        raise TwopointError(f"command_period_s={cfg.command_period_s}: must be positive")
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise TwopointError(f"out={out}: exists and is not a directory")
    for p in output_paths(cfg):
        if p.exists():
            raise TwopointError(f"{p}: output exists; remove it or choose another out=")
    parse_outages(cfg.gps.outages)


def write_truth(
    out: Path,
    car: DrawnCar,
    world: WorldConfig,
    actuation: DrawnActuation,
    bags: list[Path],
    camera: object = None,
) -> None:
    """``<out>/truth.json``: the recorded car as drawn (sim/car_identity.py) and, where the
    family has any, the distractors ``camera`` placed (sim/distractors.py), for evaluation
    only; the car side, autolabel and training never read it. One per directory: the last run's."""
    record = truth_record(car, world, actuation)
    add_distractors(record, world, camera)
    record["bags"] = [p.name for p in bags]
    write_json(out / TRUTH_FILE, record)


@contextlib.contextmanager
def _all_or_nothing(out: Path, paths: list[Path]) -> Iterator[None]:
    """On any failure in the body: remove ``paths`` (those that exist) and the directories above
    ``out`` that this run made, if nothing else is in them; then re-raise."""
    made = [d for d in [out, *out.parents] if not d.exists()]
    try:
        yield
    except BaseException:
        for p in paths:
            if p.exists():
                os.remove(p)
        for d in made:
            with contextlib.suppress(OSError):
                d.rmdir()
        raise


def simulate(cfg: SimulateConfig) -> list[Path]:
    """Run the scenario and write its bag(s); returns their paths (ego car last)."""
    _check(cfg)
    track = load_track(cfg.track)
    if cfg.scenario == CALIBRATION:
        return _simulate_calibration(cfg, track)
    cars = sc.build_cars(cfg.scenario, track, cfg, cfg.seed, cfg.start_s_m, cfg.follow_start_gap_m)
    paths = output_paths(cfg)  # _check made sure that none of them exists
    # ExitStack renames the bags one after the other: if a later one failed, none may stay
    with _all_or_nothing(Path(cfg.out), paths):
        with ExitStack() as stack:
            writers = {}
            for car, path in zip(cars, paths, strict=True):
                writers[car.name] = stack.enter_context(AtomicBagWriter(path))
            total = cfg.duration_s if cfg.duration_s is not None else cfg.laps
            unit = "s" if cfg.duration_s is not None else "lap"
            with tqdm(
                total=total, unit=unit, desc=f"simulate {cfg.scenario}", disable=not cfg.progress
            ) as bar:
                shown = 0.0
                for progress, batch in sc.run(
                    cars, track, cfg.command_period_s, cfg.duration_s, cfg.laps
                ):
                    for car, msgs in batch:
                        w = writers[car.name]
                        for topic, t_ns, m in msgs:
                            w.write(topic, t_ns, m)
                    progress = min(progress, total)  # the last tick passes the goal
                    if progress - shown >= 0.01 * total:
                        bar.update(progress - shown)
                        shown = progress
                bar.update(max(total - shown, 0.0))
        ego = cars[-1]
        assert ego.identity is not None
        write_truth(
            Path(cfg.out), ego.identity, cfg, ego.rig.drawn_actuation, paths, ego.rig.camera
        )
    return paths


def _simulate_calibration(cfg: SimulateConfig, track: Track) -> list[Path]:
    """``scenario=calibration``: calibration.bag, board_on_ground.yaml and truth.json, all or none."""
    out = Path(cfg.out)
    cam = cfg.camera
    car = world_car(cfg)
    with _all_or_nothing(out, [*output_paths(cfg), out / BOARD_FILE]):
        out.mkdir(parents=True, exist_ok=True)
        bags = simulate_calibration(
            cfg.calibration,
            car,
            track,
            cfg.seed,
            cam.width,
            cam.height,
            cam.rate_hz,
            cam.jpeg_quality,
            out,
            cfg.progress,
        )
        # the parked car's actuation is never used: the car's own draw, or a nominal zero
        write_truth(out, car, cfg, car.actuation or _NO_ACTUATION, bags)
    return bags
