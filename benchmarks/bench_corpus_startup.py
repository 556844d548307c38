"""Start-up of training on a 200-run corpus: run directories vs shards (``twopoint corpus pack``).

``python benchmarks/bench_corpus_startup.py [runs] [frames_per_run]`` prints a table and writes
``benchmarks/results/corpus_startup.json``. A synthetic corpus of ``runs`` autolabel runs (5% of
them validation) is written to a temporary directory and packed; the time measured is the lane
net's data module from ``setup("fit")`` to the first training batch, as ``twopoint train`` pays it
before its first step:

- ``directories, cold``: every run listed, every frame and cost map decoded (and cached);
- ``directories, cached``: every run listed and every file stat'ed for the cache key, every run's
  cache read (the whole training split is held in memory);
- ``shards``: the manifest read, every shard's size checked, the validation split decoded, the first
  training shard read (the training split streams).
"""

from __future__ import annotations

import importlib.util
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from twopoint.atomic import write_json
from twopoint.models.common.shards import pack
from twopoint.models.lanecost.data import LaneCostDataModule

ROOT = Path(__file__).resolve().parents[1]


def _write_run() -> Any:
    spec = importlib.util.spec_from_file_location("lane", ROOT / "tests" / "models" / "conftest.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.write_run


def _first_batch(data: Path, cache_dir: Path) -> float:
    t0 = time.perf_counter()
    dm = LaneCostDataModule(dirs=[str(data)], cache_dir=str(cache_dir), batch_size=10)
    dm.setup("fit")
    next(iter(dm.train_dataloader()))
    return time.perf_counter() - t0


def main(runs: int = 200, frames: int = 10) -> list[dict[str, Any]]:
    write_run = _write_run()
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as tmp:
        corpus, cache = Path(tmp, "runs"), Path(tmp, "cache")
        n_val = max(1, runs // 20)
        t0 = time.perf_counter()
        for i in range(runs):
            write_run(corpus / f"run{i:04d}", frames, i, "val" if i < n_val else "train")
        print(
            f"wrote {runs} runs x {frames} frames in {time.perf_counter() - t0:.1f} s", flush=True
        )
        t0 = time.perf_counter()
        m = pack([str(corpus)], Path(tmp, "shards"), shard_samples=500)
        pack_s = time.perf_counter() - t0
        for case, data in (
            ("directories, cold", corpus),
            ("directories, cached", corpus),
            ("shards", Path(tmp, "shards")),
        ):
            s = _first_batch(data, cache)
            rows.append({"case": case, "first_batch_s": s})
            print(f"{case:20s} {s:7.2f} s to the first batch", flush=True)
    result = {
        "machine": platform.processor() or platform.machine(),
        "runs": runs,
        "frames_per_run": frames,
        "shards": len(m["shards"]),
        "pack_s": pack_s,
        "rows": rows,
    }
    out = ROOT / "benchmarks" / "results" / "corpus_startup.json"
    write_json(out, result)
    print(f"pack: {pack_s:.1f} s, {len(m['shards'])} shards -> {out}")
    return rows


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
