"""Survey a track as the lab would: drive a slow survey lap, localise it, keep its centerline.

Used by ``twopoint drive`` when no ``centerline=`` is given, and by ``twopoint demo``.
"""

from __future__ import annotations

import copy
from dataclasses import fields
from pathlib import Path

from twopoint.errors import TwopointError
from twopoint.sim.world import WorldConfig


def simulate_bag(
    scenario: str,
    track: str,
    seed: int,
    out_dir: Path,
    laps: float,
    progress: bool = True,
    world: WorldConfig | None = None,
) -> Path:
    """Record ``<out_dir>/<scenario>.bag`` in ``world`` (default: ideal), camera off."""
    from twopoint.sim.simulate import SimulateConfig, simulate

    physical = (
        {f.name: copy.deepcopy(getattr(world, f.name)) for f in fields(WorldConfig)}
        if world
        else {}
    )
    cfg = SimulateConfig(
        scenario=scenario,
        laps=laps,
        seed=seed,
        track=track,
        out=str(out_dir),
        progress=progress,
        **physical,
    )
    cfg.camera.enabled = False
    bag = out_dir / f"{scenario}.bag"
    if bag.exists():
        bag.unlink()
    paths = simulate(cfg)
    return Path(paths[-1])


def survey_bag_to_csv(bag: Path, csv_path: Path) -> Path:
    """Localise the survey bag and write its centerline CSV (x_m,y_m,width_m)."""
    from twopoint.localization.config import SurveyConfig
    from twopoint.localization.survey import survey_centerline

    cfg = SurveyConfig(bag=str(bag), out=str(csv_path))
    cfg.estimator.progress = False
    track = survey_centerline(bag, cfg)
    if track is None:
        raise TwopointError(f"{bag}: survey gave no centerline")
    track.to_csv(csv_path)
    return csv_path


def survey_track(
    track: str, seed: int, out_dir: Path, progress: bool = True, world: WorldConfig | None = None
) -> Path:
    """Simulate one survey lap of ``track`` in ``world`` and survey it; the centerline CSV path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    bag = simulate_bag("survey", track, seed, out_dir, 1.0, progress, world)
    return survey_bag_to_csv(bag, out_dir / "centerline.csv")
