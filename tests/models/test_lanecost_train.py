"""Training the lane net for a few steps: the data module, the loss going down, seeding, resuming."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module
from omegaconf import DictConfig

from twopoint.errors import TwopointError
from twopoint.models.common.checkpoints import load_checkpoint
from twopoint.models.common.run import evaluate, train
from twopoint.models.lanecost.data import LaneCostDataModule, channel_gains

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# a small net and batch, so a step takes a few tens of milliseconds
TINY = [
    "model.net.channels=4",
    "model.net.depth=3",
    "model.optimizer.lr=0.01",
    "data.batch_size=4",
    "data.eval_batch_size=8",
    "trainer.log_every_n_steps=1",
    "trainer.num_sanity_val_steps=0",
    "+trainer.enable_progress_bar=false",
    "+trainer.enable_model_summary=false",
]
TRAIN_ONLY = ["~callbacks.progress_bar"]


def compose_train(runs: Path, out: Path, *overrides: str, name: str = "train") -> DictConfig:
    """configs/<name>.yaml composed as ``twopoint <name>`` would, writing to ``out``."""
    with initialize_config_module(config_module="twopoint.configs", version_base="1.3"):
        return compose(
            config_name=name,
            overrides=[
                f"data.dirs=[{runs}]",
                f"paths.output_dir={out}",
                *TINY,
                *(TRAIN_ONLY if name == "train" else []),
                *overrides,
            ],
        )


def train_steps(runs: Path, out: Path, steps: int, *overrides: str) -> dict[str, Any]:
    cfg = compose_train(
        runs, out, f"trainer.max_steps={steps}", f"trainer.val_check_interval={steps}", *overrides
    )
    return train(cfg)


def logged(out: Path, key: str) -> list[tuple[int, float]]:
    """(step, value) of a metric in the run's CSV log."""
    with open(out / "csv" / "metrics.csv") as f:
        return [(int(r["step"]), float(r[key])) for r in csv.DictReader(f) if r.get(key)]


def test_datamodule_splits_by_manifest_and_caches(lanecost_runs: Path) -> None:
    dm = LaneCostDataModule(dirs=[str(lanecost_runs)], cache_dir=None)
    dm.setup("fit")
    assert {s: d["runs"] for s, d in dm.summary().items() if s != "skipped"} == {
        "train": ["run_train"],
        "val": ["run_val"],
        "test": ["run_test"],
    }  # run_partial (no manifest) skipped
    assert dm.summary()["skipped"] == {"damaged_frames": 0, "missing_frames": 0, "runs": {}}
    assert len(dm.datasets["train"]) == 24 and len(dm.datasets["val"]) == 8
    s = dm.datasets["train"][3]
    assert s["image"].shape == (3, 128, 160) and s["image"].dtype == torch.float32
    assert s["cost"].shape == (1, 128, 160) and 0.0 <= float(s["cost"].min()) <= 1e-3
    assert float(s["cost"].max()) == 1.0
    (cache,) = (lanecost_runs / "run_train" / "cache").glob("lanecost_*.npz")
    again = LaneCostDataModule(
        dirs=[str(lanecost_runs / "run_train"), str(lanecost_runs / "run_val")]
    )
    again.setup("fit")  # read from the cache: the same arrays
    assert np.array_equal(again.datasets["train"].frames, dm.datasets["train"].frames)
    # config lists override the manifests
    swapped = LaneCostDataModule(
        dirs=[str(lanecost_runs)], val_runs=["run_test"], test_runs=["run_val"]
    )
    swapped.setup("fit")
    assert swapped.summary()["val"]["runs"] == ["run_test"]
    with pytest.raises(TwopointError, match="not among the runs"):
        LaneCostDataModule(dirs=[str(lanecost_runs)], val_runs=["nope"]).setup("fit")
    with pytest.raises(TwopointError, match="no such directory"):
        LaneCostDataModule(dirs=[str(lanecost_runs / "missing")]).setup("fit")
    assert cache.is_file()


def test_channel_gains_are_seeded_and_clipped() -> None:
    g = channel_gains(1000, 0, 5, 0, 1.0, 0.1, 0.8, 1.05)
    assert g.shape == (1000, 3, 1, 1)
    assert float(g.min()) >= 0.8 and float(g.max()) <= 1.05 and float(g.std()) > 0.03
    assert torch.equal(g, channel_gains(1000, 0, 5, 0, 1.0, 0.1, 0.8, 1.05))
    assert not torch.equal(g, channel_gains(1000, 0, 6, 0, 1.0, 0.1, 0.8, 1.05))


def test_hflip_mirrors_frame_and_cost_map_together() -> None:
    """hflip: a frame is mirrored exactly when its cost map is, about half of them at 0.5."""
    from types import SimpleNamespace

    dm = LaneCostDataModule(dirs=[], gain_std=0.0, hflip=0.5, seed=3)  # gains all 1
    dm.trainer = SimpleNamespace(training=True, global_step=7, global_rank=0)  # type: ignore[assignment]
    g = torch.Generator().manual_seed(0)
    img, cost = torch.rand(400, 3, 8, 10, generator=g), torch.rand(400, 1, 8, 10, generator=g)
    out = dm.on_after_batch_transfer({"image": img.clone(), "cost": cost.clone()}, 0)
    flipped_img = (out["image"] == img.flip(-1)).flatten(1).all(1)
    flipped_cost = (out["cost"] == cost.flip(-1)).flatten(1).all(1)
    same_img = (out["image"] == img).flatten(1).all(1)
    assert torch.equal(flipped_img, flipped_cost) and torch.equal(flipped_img, ~same_img)
    assert 150 < int(flipped_img.sum()) < 250
    with pytest.raises(TwopointError, match="hflip"):
        LaneCostDataModule(dirs=[], hflip=1.5)


def test_a_few_steps_decrease_the_loss(lanecost_runs: Path, tmp_path: Path) -> None:
    summary = train_steps(lanecost_runs, tmp_path, 20)
    l1 = [v for _, v in logged(tmp_path, "train/l1")]
    assert len(l1) == 20
    assert np.mean(l1[-5:]) < 0.7 * np.mean(l1[:3])
    assert summary["global_step"] == 20
    for key in ("score", "l1", "theta_far_deg_median", "theta_near_deg_mean", "far_col_px_median"):
        assert np.isfinite(summary["metrics"][f"val/{key}"])
    assert (tmp_path / "tensorboard").is_dir() and (tmp_path / "train_summary.json").is_file()


@pytest.fixture(scope="module")
def seeded_run(lanecost_runs: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("seeded_a")
    return out, train_steps(lanecost_runs, out, 4)


def test_the_same_seed_gives_the_same_metrics(
    lanecost_runs: Path, seeded_run: tuple[Path, dict], tmp_path: Path
) -> None:
    _, first = seeded_run
    second = train_steps(lanecost_runs, tmp_path, 4)
    assert second["metrics"] == first["metrics"]
    other = train_steps(lanecost_runs, tmp_path / "other", 4, "seed=1")
    assert other["metrics"]["val/l1"] != first["metrics"]["val/l1"]


def test_resume_from_last_continues_the_step_count(
    lanecost_runs: Path, seeded_run: tuple[Path, dict], tmp_path: Path
) -> None:
    out, first = seeded_run
    last = Path(first["checkpoints"]["last"])
    assert last.name == "last.ckpt" and load_checkpoint(last)["global_step"] == 4
    resumed = train_steps(lanecost_runs, tmp_path, 7, f"ckpt_path={last}")
    assert resumed["global_step"] == 7
    steps = [s for s, _ in logged(tmp_path, "train/l1")]
    assert len(steps) == 3 and steps[0] >= 3  # only the three new steps ran (the logger's step
    # count, Lightning's _batches_that_stepped, is restored one behind when saved mid-validation)


def test_evaluate_writes_metrics_and_refuses_other_shapes(
    lanecost_runs: Path, seeded_run: tuple[Path, dict], tmp_path: Path
) -> None:
    _, first = seeded_run
    last = first["checkpoints"]["last"]
    cfg = compose_train(lanecost_runs, tmp_path, f"ckpt={last}", "examples=2", name="eval")
    res = evaluate(cfg)
    assert res["data"]["test"] == {"runs": ["run_test"], "frames": 8}
    # the same weights on the validation run: eval must give the figure training logged for
    # them (two code paths, one answer), not merely a score in (0, 1]
    cfg = compose_train(
        lanecost_runs, tmp_path / "on_val", f"ckpt={last}", "split=val", name="eval"
    )
    on_val = evaluate(cfg)["metrics"]
    for key in ("score", "l1"):
        assert on_val[key] == pytest.approx(first["metrics"][f"val/{key}"], rel=1e-5), key
    assert (tmp_path / "metrics.json").is_file() and (tmp_path / "examples.png").is_file()
    wide = compose_train(
        lanecost_runs, tmp_path, f"ckpt={last}", "model.net.channels=8", name="eval"
    )
    with pytest.raises(TwopointError, match="another shape of lanecost"):
        evaluate(wide)
    other = tmp_path / "yolo.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"model_name": "yolov2"}}, other)
    resume_other = compose_train(lanecost_runs, tmp_path, f"ckpt_path={other}")
    with pytest.raises(TwopointError, match="a checkpoint of model yolov2, not lanecost"):
        train(resume_other)
    pickled = tmp_path / "pickled.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"x": Path("a")}}, pickled)
    with pytest.raises(TwopointError, match="not a weights-only checkpoint"):
        load_checkpoint(pickled)
