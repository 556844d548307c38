"""``twopoint train`` / ``twopoint eval`` as a user runs them: outputs, DDP, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from cli_helpers import error_line, twopoint

TINY = [
    "threads=1",
    "model.net.channels=4",
    "model.net.depth=3",
    "data.batch_size=4",
    "trainer.num_sanity_val_steps=0",
    "+trainer.enable_model_summary=false",
]


@pytest.fixture(scope="module")
def trained(lanecost_runs: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``twopoint train`` for 2 steps; its output directory."""
    out = tmp_path_factory.mktemp("cli_train")
    res = twopoint(
        out,
        "train",
        f"data.dirs=[{lanecost_runs}]",
        "trainer.max_steps=2",
        "trainer.val_check_interval=2",
        *TINY,
        f"out={out}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert "train: 24 frames of 1 runs" in res.stdout and "score" in res.stdout
    return out


def test_train_writes_checkpoints_logs_and_config(trained: Path) -> None:
    assert (trained / "checkpoints" / "last.ckpt").is_file()
    assert len(list((trained / "checkpoints").glob("best-step000002-score*.ckpt"))) == 1
    assert (trained / "csv" / "metrics.csv").is_file()
    assert (trained / ".hydra" / "config.yaml").is_file()
    summary = json.loads((trained / "train_summary.json").read_text())
    assert summary["global_step"] == 2 and summary["data"]["val"]["frames"] == 8


def test_eval_prints_a_table_and_writes_json_and_png(
    trained: Path, lanecost_runs: Path, tmp_path: Path
) -> None:
    ckpt = trained / "checkpoints" / "last.ckpt"
    res = twopoint(
        tmp_path,
        "eval",
        f"ckpt={ckpt}",
        f"data.dirs=[{lanecost_runs}]",
        "model.net.channels=4",
        "model.net.depth=3",
        "threads=1",
        f"out={tmp_path / 'ev'}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert "theta_far_deg" in res.stdout and "on 8 frames of 1 runs (test)" in res.stdout
    metrics = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert metrics["global_step"] == 2 and 0 < metrics["metrics"]["score"] <= 1
    assert (tmp_path / "ev" / "examples.png").stat().st_size > 10_000


def _note_conditions(run: Path, conditions: str) -> None:
    manifest = json.loads((run / "manifest.json").read_text())
    (run / "manifest.json").write_text(json.dumps({**manifest, "conditions": conditions}))


def test_eval_scores_each_set_of_conditions_on_its_own_runs(
    trained: Path, make_run, tmp_path: Path
) -> None:
    """Test runs noting two appearance families: each family's row is what an eval of its runs
    alone gives, and the whole split's score is their frame-weighted mean."""
    runs = tmp_path / "runs"
    for name, n, seed, cond in (("a", 6, 11, "train_worn"), ("b", 10, 12, "heldout_low_sun")):
        _note_conditions(make_run(runs / name, n, seed, "test"), cond)
    args = ["model.net.channels=4", "model.net.depth=3", "threads=1", "examples=0"]
    ckpt = f"ckpt={trained / 'checkpoints' / 'last.ckpt'}"
    res = twopoint(tmp_path, "eval", ckpt, f"data.dirs=[{runs}]", *args, f"out={tmp_path / 'all'}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "by the runs' conditions" in res.stdout and "heldout_low_sun" in res.stdout
    by = json.loads((tmp_path / "all" / "metrics.json").read_text())
    groups = by["by_conditions"]
    assert {k: v["runs"] for k, v in groups.items()} == {
        "heldout_low_sun": ["b"],
        "train_worn": ["a"],
    }
    for name, cond in (("a", "train_worn"), ("b", "heldout_low_sun")):
        one = twopoint(
            tmp_path, "eval", ckpt, f"data.dirs=[{runs / name}]", *args, f"out={tmp_path / name}"
        )
        assert one.returncode == 0, one.stderr[-3000:]
        alone = json.loads((tmp_path / name / "metrics.json").read_text())["metrics"]
        assert groups[cond]["metrics"]["score"] == pytest.approx(alone["score"], abs=1e-6)
        assert groups[cond]["metrics"]["theta_far_deg_median"] == pytest.approx(
            alone["theta_far_deg_median"], abs=1e-6
        )
    a, b = (groups[c]["metrics"]["score"] for c in ("train_worn", "heldout_low_sun"))
    assert a != pytest.approx(b, abs=1e-9)
    assert by["metrics"]["score"] == pytest.approx((6 * a + 10 * b) / 16, abs=1e-5)


def test_a_checkpoint_of_another_model_is_refused(lanecost_runs: Path, tmp_path: Path) -> None:
    other = tmp_path / "yolo.ckpt"
    torch.save(
        {"state_dict": {"w": torch.zeros(2)}, "hyper_parameters": {"model_name": "yolov2"}}, other
    )
    res = twopoint(
        tmp_path, "eval", f"ckpt={other}", f"data.dirs=[{lanecost_runs}]", f"out={tmp_path / 'ev'}"
    )
    assert "a checkpoint of model yolov2, not lanecost" in error_line(res, "eval")


@pytest.mark.parametrize(
    "args,message",
    [
        (["foo=1"], "unknown key foo"),
        ([], "data.dirs= is required"),
        (["trainer=tpu", "data.dirs=[x]"], "trainer=tpu: no such option"),
        (["data.dirs=[/nonexistent/runs]"], "data.dirs: /nonexistent/runs: no such directory"),
    ],
)
def test_train_mistakes_end_in_one_line(args: list[str], message: str, tmp_path: Path) -> None:
    res = twopoint(tmp_path, "train", *args, f"out={tmp_path / 'o'}")
    assert message in error_line(res, "train")


def test_ddp_on_two_cpu_processes(lanecost_runs: Path, tmp_path: Path) -> None:
    """strategy ddp (gloo), 2 processes: Lightning re-runs the command for rank 1."""
    res = twopoint(
        tmp_path,
        "train",
        f"data.dirs=[{lanecost_runs}]",
        "trainer=ddp",
        "trainer.accelerator=cpu",
        "trainer.devices=2",
        "trainer.max_steps=3",
        "trainer.val_check_interval=3",
        *TINY,
        f"out={tmp_path}",
        timeout=240,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    summary = json.loads((tmp_path / "train_summary.json").read_text())
    assert summary["world_size"] == 2 and summary["global_step"] == 3
    assert (tmp_path / "checkpoints" / "last.ckpt").is_file()
