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
        "survey_laps=1",  # the survey's accuracy is tests/localization/test_survey.py's
        "sim_world=ideal",
        "appearances=[train_worn,train_shaded]",  # the seeds take turns: 3 shaded, 4 worn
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
    for seed, family in ((3, "train_shaded"), (4, "train_worn")):
        truth = json.loads((root / "runs" / f"follow_s{seed}" / "truth.json").read_text())
        assert truth["appearance"] == family
        man = json.loads((root / "data" / f"follow_s{seed}" / "manifest.json").read_text())
        assert man["conditions"] == family  # what eval groups the runs by
    outputs = sorted(
        p for p in root.rglob("*") if p.is_file() and p.suffix in (".bag", ".tum", ".json", ".csv")
    )
    stamps = [p.stat().st_mtime_ns for p in outputs]
    again = twopoint(tmp_path, *args, timeout=300)
    assert again.returncode == 0, again.stderr
    assert [p.stat().st_mtime_ns for p in outputs] == stamps  # nothing is redone


def _refused(tmp_path: Path, *args: str) -> str:
    from cli_helpers import error_line

    res = twopoint(tmp_path, "corpus", f"out={tmp_path}", "sim_world=ideal", *args, timeout=120)
    line = error_line(res, "corpus")
    assert not (tmp_path / "paper_oval" / "survey").exists()  # refused before the survey
    return line


def test_overlapping_seeds_zero_jobs_and_a_finished_run_of_another_split_are_refused(
    tmp_path: Path,
) -> None:
    line = _refused(tmp_path, "seeds=[1,2]", "val_seeds=[2]")
    assert line.endswith("seed 2 is in seeds and val_seeds: a run belongs to one split")
    line = _refused(tmp_path, "appearances=[train_worn,heldout_low_sun]")
    assert "appearances: heldout_low_sun is held out" in line  # never trained on
    line = _refused(tmp_path, "test_seeds=[5]", "test_appearances=[no_such]")
    assert "test_appearances: no family no_such in configs/appearance" in line
    assert "n_jobs=0: the joblib processes" in _refused(tmp_path, "n_jobs=0")
    # a run labelled for training under this out=; the seed is now a validation seed
    data = tmp_path / "paper_oval" / "data" / "solo_s4"
    data.mkdir(parents=True)
    (data / "manifest.json").write_text(json.dumps({"split": "train", "counts": {}}))
    line = _refused(tmp_path, "seeds=[3]", "val_seeds=[4]", "scenarios=[solo]")
    assert f"{data}: a finished run labelled split=train, this corpus asks for split=val" in line
