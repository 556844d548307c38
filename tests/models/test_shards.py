"""A sharded corpus (``twopoint corpus pack``): the manifest, an evaluation from the shards equal
to one from the directories, training that streams from the shards and resumes where it stopped,
and damaged shards refused in one line."""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import pytest
from cli_helpers import error_line, twopoint
from hydra import compose, initialize_config_module

from twopoint.models.common.run import evaluate, train

TINY = [
    "model.net.channels=4",
    "model.net.depth=3",
    "data.batch_size=4",
    "data.eval_batch_size=8",
    "trainer.log_every_n_steps=1",
    "trainer.num_sanity_val_steps=0",
    "+trainer.enable_progress_bar=false",
    "+trainer.enable_model_summary=false",
]
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _cfg(name: str, data: Path, out: Path, *overrides: str):
    extra = ["~callbacks.progress_bar"] if name == "train" else []
    with initialize_config_module(config_module="twopoint.configs", version_base="1.3"):
        return compose(
            config_name=name,
            overrides=[f"data.dirs=[{data}]", f"paths.output_dir={out}", *TINY, *extra, *overrides],
        )


@pytest.fixture(scope="module")
def shards(lanecost_runs: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("shards") / "corpus"
    res = twopoint(
        None, "corpus", "pack", f"dirs=[{lanecost_runs}]", f"out={out}", "shard_samples=5"
    )
    assert res.returncode == 0, res.stderr
    return out


def test_pack_writes_split_shards_and_a_manifest(lanecost_runs: Path, shards: Path) -> None:
    m = json.loads((shards / "manifest.json").read_text())
    assert m["format"] == "twopoint-shards/1"
    assert {r["name"]: (r["split"], r["frames"]) for r in m["runs"]} == {
        "run_train": ("train", 24),
        "run_val": ("val", 8),
        "run_test": ("test", 8),
    }  # run_partial (no manifest) is not packed
    assert m["splits"]["train"]["shards"] == [f"train-{i:06d}.tar" for i in range(5)]
    for s in m["shards"]:
        data = (shards / s["name"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == s["sha256"] and len(data) == s["bytes"]
    assert sum(s["samples"] for s in m["shards"] if s["split"] == "val") == 8
    assert not list(shards.parent.glob(".*partial"))


def test_eval_from_shards_equals_eval_from_directories(
    lanecost_runs: Path, shards: Path, tmp_path: Path
) -> None:
    train(
        _cfg(
            "train",
            lanecost_runs,
            tmp_path / "t",
            "trainer.max_steps=3",
            "trainer.val_check_interval=3",
        )
    )
    ckpt = tmp_path / "t" / "checkpoints" / "last.ckpt"
    for split in ("val", "all"):
        a = evaluate(
            _cfg(
                "eval",
                lanecost_runs,
                tmp_path / f"a{split}",
                f"ckpt={ckpt}",
                f"split={split}",
                "examples=0",
            )
        )
        b = evaluate(
            _cfg(
                "eval",
                shards,
                tmp_path / f"b{split}",
                f"ckpt={ckpt}",
                f"split={split}",
                "examples=0",
            )
        )
        assert (
            a["data"]["test"]["frames"]
            == b["data"]["test"]["frames"]
            == (8 if split == "val" else 40)
        )
        assert a["metrics"]["score"] < 0.99
        for k, v in a["metrics"].items():
            assert b["metrics"][k] == pytest.approx(v, abs=1e-6), k


def _losses(out: Path) -> dict[int, float]:
    with open(out / "csv" / "metrics.csv") as f:
        return {int(r["step"]): float(r["train/l1"]) for r in csv.DictReader(f) if r["train/l1"]}


def test_training_streams_from_shards_and_resumes_where_it_stopped(
    shards: Path, tmp_path: Path
) -> None:
    common = ["model.scheduler=null", "trainer.val_check_interval=4"]
    whole = train(_cfg("train", shards, tmp_path / "whole", "trainer.max_steps=10", *common))
    assert whole["global_step"] == 10 and whole["data"]["train"]["frames"] == 24
    train(_cfg("train", shards, tmp_path / "first", "trainer.max_steps=8", *common))
    ckpt = tmp_path / "first" / "checkpoints" / "last.ckpt"
    resumed = train(
        _cfg(
            "train",
            shards,
            tmp_path / "second",
            "trainer.max_steps=10",
            f"ckpt_path={ckpt}",
            *common,
        )
    )
    assert resumed["global_step"] == 10
    want, got = _losses(tmp_path / "whole"), _losses(tmp_path / "second")
    assert sorted(got) == [8, 9]  # the resumed run's steps
    # the same batches as the uninterrupted run: the stream went on after the 8 steps' samples
    assert [got[s] for s in (8, 9)] == pytest.approx([want[s] for s in (8, 9)], abs=1e-6)


def test_damaged_shards_are_refused_in_one_line(shards: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    bad.mkdir()
    for p in shards.iterdir():
        (bad / p.name).write_bytes(p.read_bytes())
    data = bytearray((bad / "val-000000.tar").read_bytes())
    (bad / "val-000000.tar").write_bytes(data[:-700])  # truncated
    res = twopoint(tmp_path, "train", f"data.dirs=[{bad}]", f"out={tmp_path / 'o'}", *TINY)
    assert "val-000000.tar: damaged shard" in error_line(res, "train")
    data[600] ^= 0xFF  # same size, one byte changed
    (bad / "val-000000.tar").write_bytes(data)
    res = twopoint(
        tmp_path,
        "train",
        f"data.dirs=[{bad}]",
        f"out={tmp_path / 'o2'}",
        "trainer.max_steps=1",
        *TINY,
    )
    line = error_line(res, "train")
    assert "val-000000.tar: damaged shard (sha256" in line, line
