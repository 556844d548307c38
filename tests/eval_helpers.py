"""Train a tiny net and score it in-process, as ``twopoint train`` / ``twopoint eval`` compose them
(configs/train.yaml, configs/eval.yaml): shared by the eval tests of both models."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_module
from omegaconf import DictConfig

from twopoint.models.common.run import evaluate, train


def composed(name: str, runs: Path, out: Path, *overrides: str) -> DictConfig:
    """Config ``name`` (train or eval) over autolabel runs ``runs``, writing to ``out``."""
    with initialize_config_module(config_module="twopoint.configs", version_base="1.3"):
        extra = ["~callbacks.progress_bar"] if name == "train" else []
        return compose(
            config_name=name,
            overrides=[f"data.dirs=[{runs}]", f"paths.output_dir={out}", *extra, *overrides],
        )


def trained_ckpt(runs: Path, out: Path, steps: int, model: list[str]) -> str:
    """The best (else last) checkpoint of ``steps`` training steps."""
    s = [f"trainer.max_steps={steps}", f"trainer.val_check_interval={steps}"]
    summary = train(composed("train", runs, out, *model, *s))
    return str(summary["checkpoints"].get("best") or out / "checkpoints" / "last.ckpt")


def scored(runs: Path, out: Path, ckpt: str, model: list[str], *extra: str) -> dict[str, Any]:
    """``evaluate`` of ``ckpt`` on ``runs`` (no examples figure)."""
    return evaluate(composed("eval", runs, out, f"ckpt={ckpt}", "examples=0", *model, *extra))
