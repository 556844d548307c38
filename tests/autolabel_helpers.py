"""Helpers of the autolabel tests and the model tests that train on labelled runs."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twopoint.autolabel.config import AutolabelConfig
from twopoint.autolabel.dataset import label_run
from twopoint.config import compose
from twopoint.localization.localize import run as localize


@dataclass(frozen=True)
class FollowRun:
    """A field-world following run: both bags, ground-truth and estimated TUM poses, centerline."""

    bag: Path
    lead_bag: Path
    gt: Path
    lead_gt: Path
    centerline: Path

    def estimated(self, which: str) -> Path:
        """Batch localization of ``bag`` or ``lead_bag`` (cached beside the bag)."""
        bag = self.bag if which == "trail" else self.lead_bag
        stem = bag.with_name(f"{bag.stem}_est")
        if not stem.with_suffix(".tum").is_file():
            cfg = compose(
                "localize", [f"bag={bag}", f"out={stem}", "mode=batch", "estimator.progress=false"]
            )
            localize(cfg)
        return stem.with_suffix(".tum")


def label(
    run: Any,
    out: Path,
    poses: Path,
    lead_poses: Path | None = None,
    split: str = "train",
    **extra: Any,
) -> Path:
    """``twopoint autolabel`` (composed as the CLI would) of a FollowRun-like object into ``out``."""
    overrides = [
        f"bag={run.bag}",
        f"poses={poses}",
        f"centerline={run.centerline}",
        f"out={out}",
        f"split={split}",
        "progress=false",
    ]
    if lead_poses is not None:
        overrides += [f"lead_bag={run.lead_bag}", f"lead_poses={lead_poses}"]
    overrides += [f"{k}={v}" for k, v in extra.items()]
    cfg: AutolabelConfig = compose("autolabel", overrides)
    return label_run(cfg).out


def run_dir_files(run: Path, ignore_paths: bool = False) -> dict[str, str]:
    """sha256 of every file of a run directory; with ``ignore_paths`` the manifest's own output
    path entry is blanked (two directories of the same run differ only there)."""
    out = {}
    for p in sorted(run.rglob("*")):
        if not p.is_file():
            continue
        data = p.read_bytes()
        if ignore_paths and p.name == "manifest.json":
            man = json.loads(data)
            man["config"]["out"] = ""
            data = json.dumps(man, sort_keys=True).encode()
        out[str(p.relative_to(run))] = hashlib.sha256(data).hexdigest()
    return out
