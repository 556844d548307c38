"""The lane cost-map dataset: autolabel run directories -> (frame, cost map) tensors.

One run directory (written by ``twopoint autolabel``)::

    <run>/manifest.json            {"split": "train" | "val" | "test", "counts": {...}, ...}
    <run>/frames/<stamp_ns>.jpg    camera JPEG at the camera's size (1280x1024 on the car)
    <run>/costmaps/<stamp_ns>.png  16-bit PNG, 160 wide x 128 high, value = round(65535 * cost)

A run is complete only once its manifest exists; a directory without one is skipped (with a note)
when found under a parent, refused when named directly. ``dirs`` names runs or parents of runs
(one level down). Each run's split is its manifest's, unless ``train_runs`` / ``val_runs`` /
``test_runs`` list run names (directory names or paths) and so override it.

Cache: each run's frames are decoded and resized to 160x128 once (``cv2.INTER_AREA``) and, with
the cost maps, stored beside the data as ``<run>/cache/lanecost_<sha>.npz`` (uint8 frames
(N, 128, 160, 3) RGB, uint16 cost maps (N, 128, 160), the stamps), ``sha`` over the file names,
sizes and modification times and the resize settings, so a changed run is decoded again. Where the
run directory is read-only, ``cache_dir`` puts the caches elsewhere; ``cache: false`` keeps them
in memory only. Samples live in memory as uint8/uint16 (61 kB + 41 kB a frame).

Augmentation (train only, the paper's): each colour channel of each frame is multiplied by a gain
drawn from N(gain_mean, gain_std) and clipped to [gain_min, gain_max]. It is applied to the batch in
``on_after_batch_transfer`` (on the device) from a generator seeded by (seed, global step, rank),
so it is the same whatever the number of workers, and continues identically after a resume.
Beyond the paper, ``hflip`` is the probability that a training frame and its cost map are both
mirrored left-right (a mirrored world: a left turn becomes a right one): a track driven one way
round (paper_oval turns only left) otherwise teaches the net only one sign of curvature
(docs/lanecost.md). It draws from its own stream of the same (seed, step, rank).

``photometric`` (issue 20, default off: ``photometric.enabled=false``): brightness, contrast,
Gaussian noise and JPEG jitter of each training frame (``twopoint.models.common.photometric``),
on the uint8 frame before the gains, seeded per frame and draw (docs/robustness.md). Run
directories only (a shard directory's stream is refused with it).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from twopoint.atomic import ensure_parent
from twopoint.errors import TwopointError
from twopoint.images import jpeg_damage
from twopoint.models.common.photometric import Photometric
from twopoint.models.common.photometric import from_config as photometric_from
from twopoint.models.lanecost.model import HEIGHT, WIDTH

SPLITS = ("train", "val", "test")
CACHE_VERSION = 2  # 2: the count of damaged frames left out


# ----- run directories ------------------------------------------------------------------------------
@dataclass
class Run:
    """One complete run directory and the split it belongs to."""

    path: Path
    split: str
    manifest: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.path.name


def read_manifest(run: Path) -> dict[str, Any]:
    """The parsed ``manifest.json`` of ``run``; TwopointError if it is not a JSON object."""
    path = run / "manifest.json"
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise TwopointError(f"{path}: not JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(data, dict):
        raise TwopointError(f"{path}: expected a JSON object")
    return data


def find_runs(dirs: list[str]) -> list[Path]:
    """The complete run directories named by ``dirs`` (each a run or a parent of runs), sorted."""
    if not dirs:
        raise TwopointError("data.dirs=[...] is required: the autolabel run directories")
    runs: list[Path] = []
    for d in dirs:
        p = Path(d).expanduser()
        if not p.is_dir():
            raise TwopointError(f"data.dirs: {d}: no such directory")
        if (p / "manifest.json").is_file():
            _refuse_unfinished(p)
            runs.append(p)
            continue
        children = sorted(c for c in p.iterdir() if c.is_dir() and (c / "frames").is_dir())
        for c in [c for c in children if _unfinished(c)]:
            print(
                f"note: {c}: an unfinished or replaced run (.partial/.old), skipped",
                file=sys.stderr,
            )
            children.remove(c)
        complete = [c for c in children if (c / "manifest.json").is_file()]
        for c in children:
            if c not in complete:
                print(f"note: {c}: no manifest.json (incomplete run), skipped", file=sys.stderr)
        if not complete:
            raise TwopointError(
                f"data.dirs: {d}: neither a run (manifest.json) nor a parent of runs"
            )
        runs += complete
    return sorted(dict.fromkeys(r.resolve() for r in runs))


def _unfinished(run: Path) -> bool:
    """Whether ``run`` is autolabel's temporary ``.<name>.partial`` (or a replaced ``.old``)."""
    return run.name.startswith(".") and run.name.endswith((".partial", ".old"))


def _refuse_unfinished(run: Path) -> None:
    if _unfinished(run):
        raise TwopointError(
            f"data.dirs: {run}: an unfinished autolabel run (its job died or is still writing); "
            "label it again"
        )


def _matches(run: Path, names: list[str]) -> bool:
    return any(run.name == n or run == Path(n).expanduser().resolve() for n in names)


def assign_splits(
    paths: list[Path],
    train_runs: list[str] | None = None,
    val_runs: list[str] | None = None,
    test_runs: list[str] | None = None,
) -> list[Run]:
    """Each run with its split: from the config lists where a run is named, else its manifest."""
    lists = {"train": train_runs, "val": val_runs, "test": test_runs}
    for key, names in lists.items():
        for n in names or []:
            if not any(_matches(p, [n]) for p in paths):
                raise TwopointError(f"data.{key}_runs: {n}: not among the runs of data.dirs")
    runs = []
    for p in paths:
        manifest = read_manifest(p)
        named = [s for s, names in lists.items() if names and _matches(p, names)]
        if len(named) > 1:
            raise TwopointError(f"{p}: named in data.{named[0]}_runs and data.{named[1]}_runs")
        split = named[0] if named else manifest.get("split")
        if split not in SPLITS:
            raise TwopointError(
                f"{p / 'manifest.json'}: split is {split!r}; expected one of {', '.join(SPLITS)}"
            )
        runs.append(Run(p, split, manifest))
    return runs


# ----- decoding and the cache -----------------------------------------------------------------------
def _stamp_order(s: str) -> tuple[int, str]:
    return (len(s), s)


def _pairs(run: Path) -> list[tuple[str, Path, Path]]:
    """(stamp, frame, cost map) for every stamp with both files, in stamp order."""
    frames = {p.stem: p for p in (run / "frames").glob("*.jpg")}
    costs = {p.stem: p for p in (run / "costmaps").glob("*.png")}
    stamps = sorted(set(frames) & set(costs), key=_stamp_order)
    return [(s, frames[s], costs[s]) for s in stamps]


def _unpaired(run: Path) -> list[str]:
    """Files of ``run`` without their partner: a frame without its cost map or the reverse."""
    frames = {p.stem for p in (run / "frames").glob("*.jpg")}
    costs = {p.stem for p in (run / "costmaps").glob("*.png")}
    return [
        f"frames/{s}.jpg has no costmaps/{s}.png" for s in sorted(frames - costs, key=_stamp_order)
    ] + [
        f"costmaps/{s}.png has no frames/{s}.jpg" for s in sorted(costs - frames, key=_stamp_order)
    ]


def cache_key(pairs: list[tuple[str, Path, Path]]) -> str:
    """sha256 (first 16 hex digits) of the file names, sizes, mtimes and the resize settings."""
    h = hashlib.sha256(f"v{CACHE_VERSION} {WIDTH}x{HEIGHT} INTER_AREA\n".encode())
    for _, f, c in pairs:
        for p in (f, c):
            st = p.stat()
            h.update(f"{p.name} {st.st_size} {st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


def decode_frame(path: Path) -> np.ndarray:
    """A camera JPEG as uint8 RGB (128, 160, 3), resized with INTER_AREA; TwopointError for one
    that does not decode completely (OpenCV alone would fill a truncated scan with grey)."""
    data = path.read_bytes()
    if (why := jpeg_damage(data)) is not None:
        raise TwopointError(f"{path}: a damaged frame ({why})")
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise TwopointError(f"{path}: cannot decode the image")
    if bgr.shape[:2] != (HEIGHT, WIDTH):
        bgr = cv2.resize(bgr, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(bgr[..., ::-1])


def decode_costmap(path: Path) -> np.ndarray:
    """A 16-bit cost-map PNG as uint16 (128, 160); TwopointError for another size or depth."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise TwopointError(f"{path}: cannot decode the cost map")
    if img.dtype != np.uint16 or img.shape != (HEIGHT, WIDTH):
        raise TwopointError(
            f"{path}: expected a 16-bit {WIDTH}x{HEIGHT} PNG, got {img.dtype} {img.shape[::-1]}"
        )
    return img


def load_run(
    run: Path, cache: bool = True, cache_dir: str | None = None, skip_damaged: bool = False
) -> dict[str, np.ndarray]:
    """``frames`` (N, 128, 160, 3) uint8 RGB, ``costmaps`` (N, 128, 160) uint16, ``stamps`` (N,)
    int64 of one run, from its cache when the files have not changed.

    Damaged data (a frame or cost map that does not decode, one without its partner, fewer
    frames than the manifest's ``counts.labelled``) is refused, or with ``skip_damaged`` left
    out and counted: ``damaged`` (N,) int64 holds the number of frames left out.
    """
    pairs = _pairs(run)
    problems = _unpaired(run)
    labelled = read_manifest(run).get("counts", {}).get("labelled")
    found = len(pairs) + len(problems)  # stamps with a frame or a cost map
    gone = labelled - found if isinstance(labelled, int) and labelled > found else 0
    if gone:
        problems.append(f"{gone} of the manifest's {labelled} labelled frames are gone")
    missing = len(problems) - (1 if gone else 0) + gone
    if problems and not skip_damaged:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise TwopointError(
            f"{run}: {problems[0]}{more}; data.skip_damaged=true leaves such frames out and "
            "counts them"
        )
    if not pairs:
        raise TwopointError(f"{run}: no frames/<stamp>.jpg with a costmaps/<stamp>.png")
    key = cache_key(pairs)
    where = Path(cache_dir) / run.name if cache_dir else run / "cache"
    path = where / f"lanecost_{key}.npz"
    if cache and path.is_file():
        with np.load(path) as z:
            data = {k: z[k] for k in ("frames", "costmaps", "stamps", "damaged")}
        if int(data["damaged"][0]) and not skip_damaged:
            raise TwopointError(
                f"{run}: {int(data['damaged'][0])} damaged frames (seen when it was cached); "
                "data.skip_damaged=true leaves them out and counts them"
            )
        data["missing"] = np.array([missing], dtype=np.int64)
        return data
    images, costs, stamps = [], [], []
    damaged = 0
    for s, f, c in pairs:
        try:
            img, cost = decode_frame(f), decode_costmap(c)
        except TwopointError as exc:
            if not skip_damaged:
                raise TwopointError(
                    f"{exc}; data.skip_damaged=true leaves such frames out and counts them"
                ) from None
            damaged += 1
            continue
        images.append(img)
        costs.append(cost)
        stamps.append(int(s))
    if not images:
        raise TwopointError(f"{run}: every one of its {len(pairs)} frames is damaged")
    data = {
        "frames": np.stack(images),
        "costmaps": np.stack(costs),
        "stamps": np.array(stamps, dtype=np.int64),
        "damaged": np.array([damaged], dtype=np.int64),
    }
    if cache:
        _write_cache(path, data)
    data["missing"] = np.array([missing], dtype=np.int64)
    return data


def _write_cache(path: Path, data: dict[str, np.ndarray]) -> None:
    """Write ``data`` as ``path`` (.npz) atomically, under a name of this process's own (DDP
    processes may write the same cache at once: the last rename wins, both are complete)."""
    buf = io.BytesIO()
    np.savez(buf, **data)
    ensure_parent(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        tmp.write_bytes(buf.getvalue())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


# ----- dataset and data module ----------------------------------------------------------------------
class LaneCostDataset(Dataset[dict[str, torch.Tensor]]):
    """(frame, cost map) samples of some runs: ``image`` (3, 128, 160) float in [0, 1] RGB,
    ``cost`` (1, 128, 160) float in [0, 1], ``index`` (the sample's position).

    ``corrupt(frame, index)`` (evaluation: ``twopoint.models.common.corruptions.Corruption``)
    and ``photometric`` (training: :class:`Photometric`) act on the uint8 RGB frame at the net's
    160x128, before it becomes floats; both None: the frame as decoded."""

    def __init__(
        self,
        arrays: list[dict[str, np.ndarray]],
        corrupt: Callable[[np.ndarray, int], np.ndarray] | None = None,
        photometric: Photometric | None = None,
    ) -> None:
        self.frames = np.concatenate([a["frames"] for a in arrays]) if arrays else np.zeros(0)
        self.costmaps = np.concatenate([a["costmaps"] for a in arrays]) if arrays else np.zeros(0)
        self.corrupt = corrupt
        self.photometric = photometric

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        frame = self.frames[i]
        if self.corrupt is not None:
            frame = self.corrupt(frame, i)
        u8 = torch.from_numpy(frame).permute(2, 0, 1)
        if self.photometric is not None:
            u8 = self.photometric(u8, i)
        img = u8.float().div_(255.0)
        cost = torch.from_numpy(self.costmaps[i].astype(np.float32)).div_(65535.0)[None]
        return {"image": img, "cost": cost, "index": torch.tensor(i)}


def channel_gains(
    n: int, seed: int, step: int, rank: int, mean: float, std: float, lo: float, hi: float
) -> torch.Tensor:
    """(n, 3, 1, 1) per-channel gains ~ N(mean, std) clipped to [lo, hi], from (seed, step, rank)."""
    rng = np.random.default_rng([seed, step, rank])
    g = np.clip(rng.normal(mean, std, size=(n, 3)), lo, hi)
    return torch.from_numpy(g.astype(np.float32))[:, :, None, None]


class LaneCostDataModule(L.LightningDataModule):
    """Train / val / test loaders over autolabel runs (module docstring: layout, cache, gains)."""

    def __init__(
        self,
        dirs: list[str] | None = None,
        train_runs: list[str] | None = None,
        val_runs: list[str] | None = None,
        test_runs: list[str] | None = None,
        batch_size: int = 10,
        eval_batch_size: int = 32,
        num_workers: int = 0,
        pin_memory: bool = False,
        persistent_workers: bool = False,
        cache: bool = True,
        cache_dir: str | None = None,
        augment: bool = True,
        gain_mean: float = 1.0,
        gain_std: float = 0.1,
        gain_min: float = 0.8,
        gain_max: float = 1.05,
        hflip: float = 0.0,
        seed: int = 0,
        skip_damaged: bool = False,
        photometric: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.photometric = photometric_from(photometric, seed)
        self.test_corruption: Callable[[np.ndarray, int], np.ndarray] | None = None
        self.skip_damaged = skip_damaged
        self.damaged: dict[str, dict[str, int]] = {}  # run name -> frames left out, by cause
        self.dirs = [dirs] if isinstance(dirs, str) else list(dirs or [])
        self.lists = {"train": train_runs, "val": val_runs, "test": test_runs}
        self.batch_size = batch_size
        self.eval_batch_size = eval_batch_size
        self.num_workers = num_workers
        self.pin_memory = pin_memory
        self.persistent_workers = persistent_workers and num_workers > 0
        self.cache = cache
        self.cache_dir = cache_dir
        self.augment = augment
        self.gain = (gain_mean, gain_std, gain_min, gain_max)
        if not 0.0 <= hflip <= 1.0:
            raise TwopointError(f"data.hflip={hflip}: a probability in [0, 1]")
        self.hflip = hflip
        self.seed = seed
        self.runs: list[Run] = []
        self.datasets: dict[str, LaneCostDataset] = {}

    def runs_of(self, split: str) -> list[Run]:
        return [r for r in self.runs if r.split == split]

    def _shards(self) -> Any:
        """The shard corpus ``dirs`` names (``twopoint corpus pack``), or None for run directories."""
        from twopoint.models.common.shards import ShardCorpus, is_shard_dir

        if not hasattr(self, "_corpus"):
            marked = [d for d in self.dirs if is_shard_dir(d)]
            self._corpus = None
            if marked:
                if len(self.dirs) != 1 or any(self.lists.values()):
                    raise TwopointError(
                        f"data.dirs: {marked[0]} is a shard directory: name it alone, without "
                        "data.*_runs (the splits were fixed when it was packed)"
                    )
                self._corpus = ShardCorpus(marked[0])
                self.runs = [
                    Run(self._corpus.root / r["name"], r["split"], r.get("manifest", {}))
                    for r in self._corpus.runs()
                ]
        return self._corpus

    def _setup_shards(self, corpus: Any, need: tuple[str, ...]) -> None:
        from twopoint.models.lanecost.shard_data import LaneCostShardStream, load_split

        for split in need:
            if split in self.datasets:
                continue
            runs = {r.name for r in self.runs_of(split)}
            if not runs:
                raise TwopointError(f"no {split} run in the shard directory {corpus.root}")
            if split == "train":
                if self.photometric is not None:
                    raise TwopointError(
                        "data.photometric.enabled=true: not available for a shard directory "
                        "(it streams its own frames); train on the run directories"
                    )
                frames = sum(r["frames"] for r in corpus.runs() if r["split"] == "train")
                self.datasets[split] = LaneCostShardStream(  # type: ignore[assignment]
                    corpus.root, self.seed, self.batch_size, frames
                )
            else:  # val/test (or the split use_for_test chose): decoded into memory
                packed = {
                    r["name"]: r["split"] for r in corpus.runs()
                }  # where each run's shards are
                arrays = [
                    load_split(corpus, s, runs) for s in SPLITS if s in {packed[n] for n in runs}
                ]
                self.datasets[split] = self._dataset(split, arrays)

    def setup(self, stage: str | None = None) -> None:
        """Find the runs, assign splits, load (decode or read the cache) the splits ``stage`` needs."""
        need = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",)}.get(
            stage or "fit", SPLITS
        )
        corpus = self._shards()
        if corpus is not None:
            return self._setup_shards(corpus, need)
        if not self.runs:
            self.runs = assign_splits(
                find_runs(self.dirs), **{f"{k}_runs": v for k, v in self.lists.items()}
            )
        for split in need:
            if split in self.datasets:
                continue
            runs = self.runs_of(split)
            if not runs:
                hint = " (or, to evaluate, split=all|train|val)" if split == "test" else ""
                raise TwopointError(
                    f"no {split} run among data.dirs ({len(self.runs)} runs); set the manifests' "
                    f"split or data.{split}_runs=[<run>, ...]{hint}"
                )
            arrays = [load_run(r.path, self.cache, self.cache_dir, self.skip_damaged) for r in runs]
            for r, a in zip(runs, arrays, strict=True):
                self.damaged[r.name] = {
                    "damaged_frames": int(a["damaged"][0]),
                    "missing_frames": int(a["missing"][0]),
                }
            self.datasets[split] = self._dataset(split, arrays)

    def _dataset(self, split: str, arrays: list[dict[str, np.ndarray]]) -> LaneCostDataset:
        """The dataset of ``split``: photometric jitter on train (when enabled), the test
        corruption on test (:meth:`corrupt_test`)."""
        return LaneCostDataset(
            arrays,
            corrupt=self.test_corruption if split == "test" else None,
            photometric=self.photometric if split == "train" and self.augment else None,
        )

    def corrupt_test(self, corrupt: Callable[[np.ndarray, int], np.ndarray] | None) -> None:
        """Score the test split with ``corrupt(frame, index)`` applied to each uint8 RGB frame
        (``twopoint eval corruptions=[...]``); None: clean again."""
        self.test_corruption = corrupt
        test = self.datasets.get("test")
        if isinstance(test, LaneCostDataset):
            test.corrupt = corrupt

    def use_for_test(self, split: str) -> None:
        """Evaluate on ``split`` (train, val, test) or ``all`` runs: those become the test split."""
        if split not in (*SPLITS, "all"):
            raise TwopointError(f"split={split}: expected one of {', '.join(SPLITS)}, all")
        if self._shards() is None and not self.runs:
            self.runs = assign_splits(
                find_runs(self.dirs), **{f"{k}_runs": v for k, v in self.lists.items()}
            )
        if split != "test":
            chosen = [r for r in self.runs if split == "all" or r.split == split]
            if not chosen:
                raise TwopointError(f"split={split}: no such run among data.dirs")
            self.runs = [Run(r.path, "test", r.manifest) for r in chosen]
        self.datasets.pop("test", None)

    def test_run_paths(self) -> list[Path]:
        """The directories of the runs the test split scores (after :meth:`use_for_test`)."""
        return [r.path for r in self.runs_of("test")]

    def summary(self) -> dict[str, Any]:
        """Runs and frames per split; the frames left out as damaged or missing (skip_damaged)."""
        out: dict[str, Any] = {
            s: {
                "runs": [r.name for r in self.runs_of(s)],
                "frames": (
                    getattr(self.datasets[s], "frames", None)
                    if isinstance(self.datasets.get(s), torch.utils.data.IterableDataset)
                    else len(self.datasets[s])
                )
                if s in self.datasets
                else None,
            }
            for s in SPLITS
        }
        out["skipped"] = {
            "damaged_frames": sum(d["damaged_frames"] for d in self.damaged.values()),
            "missing_frames": sum(d["missing_frames"] for d in self.damaged.values()),
            "runs": {n: d for n, d in sorted(self.damaged.items()) if any(d.values())},
        }
        return out

    def _loader(self, split: str, shuffle: bool, batch_size: int) -> DataLoader[Any]:
        data = self.datasets[split]
        if isinstance(data, torch.utils.data.IterableDataset):  # a shard stream: shuffles itself
            trainer = self.trainer
            if trainer is not None:
                data.rank, data.world = trainer.global_rank, trainer.world_size  # type: ignore[attr-defined]
                data.start_step = trainer.global_step  # type: ignore[attr-defined]
            return DataLoader(
                data,
                batch_size=batch_size,
                num_workers=self.num_workers,
                pin_memory=self.pin_memory,
                persistent_workers=self.num_workers > 0,  # each worker keeps its place
            )
        g = torch.Generator()
        g.manual_seed(self.seed)
        return DataLoader(
            self.datasets[split],
            batch_size=batch_size,
            shuffle=shuffle,
            drop_last=shuffle and len(self.datasets[split]) >= batch_size,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            persistent_workers=self.persistent_workers,
            generator=g if shuffle else None,
        )

    def train_dataloader(self) -> DataLoader[Any]:
        return self._loader("train", True, self.batch_size)

    def val_dataloader(self) -> DataLoader[Any]:
        return self._loader("val", False, self.eval_batch_size)

    def test_dataloader(self) -> DataLoader[Any]:
        return self._loader("test", False, self.eval_batch_size)

    def on_after_batch_transfer(self, batch: dict[str, torch.Tensor], dataloader_idx: int) -> Any:
        """The per-channel colour gains on training batches (module docstring)."""
        trainer = self.trainer
        if not (self.augment and trainer is not None and trainer.training):
            return batch
        img = batch["image"]
        gains = channel_gains(
            img.shape[0], self.seed, trainer.global_step, trainer.global_rank, *self.gain
        )
        batch["image"] = (img * gains.to(img.device)).clamp_(0.0, 1.0)
        if self.hflip > 0:
            rng = np.random.default_rng([self.seed, trainer.global_step, trainer.global_rank, 1])
            flip = torch.from_numpy(rng.random(img.shape[0]) < self.hflip).to(img.device)
            for key in ("image", "cost"):
                x = batch[key]
                batch[key] = torch.where(flip[:, None, None, None], x.flip(-1), x)
        return batch
