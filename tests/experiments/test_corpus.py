"""``twopoint corpus``: survey once, then simulate -> localize -> autolabel per (seed, scenario)
as one joblib multirun; idempotent."""

from __future__ import annotations

import json
from pathlib import Path

from cli_helpers import twopoint


def test_corpus_of_two_runs(tmp_path: Path) -> None:
    args = [
        "corpus",
        f"out={tmp_path}",
        "seeds=[3]",
        "val_seeds=[4]",
        "scenarios=[follow]",
        "laps=0.25",
        "sim_world=ideal",
    ]
    res = twopoint(tmp_path, *args, timeout=600)
    assert res.returncode == 0, res.stderr
    root = tmp_path / "paper_oval"
    assert (root / "survey" / "centerline.csv").is_file()
    for seed, split in ((3, "train"), (4, "val")):
        man = json.loads((root / "data" / f"follow_s{seed}" / "manifest.json").read_text())
        assert man["split"] == split and man["mode"] == "follow"
        assert man["counts"]["labelled"] > 200 and man["counts"]["boxes"] > 0
        assert man["centerline"]["path"] == str((root / "survey" / "centerline.csv").resolve())
    a = json.loads((root / "data" / "follow_s3" / "manifest.json").read_text())["sources"]["bag"]
    b = json.loads((root / "data" / "follow_s4" / "manifest.json").read_text())["sources"]["bag"]
    assert a["sha256"] != b["sha256"]  # the seed draws another run
    outputs = sorted(
        p for p in root.rglob("*") if p.is_file() and p.suffix in (".bag", ".tum", ".json", ".csv")
    )
    stamps = [p.stat().st_mtime_ns for p in outputs]
    again = twopoint(tmp_path, *args, timeout=300)
    assert again.returncode == 0, again.stderr
    assert [p.stat().st_mtime_ns for p in outputs] == stamps  # nothing is redone
