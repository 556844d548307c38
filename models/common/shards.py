"""A sharded corpus: autolabel runs packed into WebDataset-style tar shards, and their reader.

``twopoint corpus pack dirs=[<runs or parents>] out=<dir>`` writes::

    <dir>/manifest.json              {"format": "twopoint-shards/1", "runs": [...], "splits": {...},
                                      "shards": [{"name", "split", "samples", "bytes", "sha256"}]}
    <dir>/<split>-000000.tar ...      the samples of one split, run after run, stamp order

A sample is the tar members ``<run>/<stamp>.jpg`` (the camera frame as written by autolabel),
``<run>/<stamp>.costmap.png`` (the 16-bit cost map, where the run has one) and
``<run>/<stamp>.boxes.json`` (the frame's COCO image record and annotations, where the run has
boxes.json): WebDataset's layout (one key, one member per field, consecutive), readable by
``tar`` and by the ``webdataset`` package. Each run's own manifest is kept in the shard
manifest, with its split; a shard holds one split, so a split is read without the others.

Reading (:class:`ShardCorpus`): the manifest is read and every shard's size checked at start-up
(a missing or truncated shard is refused at once, in one line); each shard's sha256 is checked
when it is read, before any of its samples is used. Training streams (:func:`stream`): each
epoch's shard order is a permutation seeded by (seed, epoch), the shards are dealt out to the
(rank, worker) readers, and a shuffle buffer mixes the samples of consecutive shards; the stream
is endless (``max_steps`` ends training) and can start at any sample count, so a resumed run
continues where the checkpoint stopped instead of repeating the data.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import tarfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twopoint.errors import TwopointError

FORMAT = "twopoint-shards/1"
MANIFEST = "manifest.json"
SPLITS = ("train", "val", "test")


def is_shard_dir(path: str | Path) -> bool:
    """Whether ``path`` is a directory written by ``twopoint corpus pack``."""
    m = Path(path).expanduser() / MANIFEST
    if not m.is_file():
        return False
    try:
        return json.loads(m.read_text()).get("format") == FORMAT
    except (json.JSONDecodeError, AttributeError, OSError):
        return False


@dataclass
class Sample:
    """One frame: its run, stamp (ns, as text) and fields (``jpg``, ``costmap.png``, ``boxes.json``)."""

    run: str
    stamp: str
    fields: dict[str, bytes] = field(default_factory=dict)


# ----- packing ----------------------------------------------------------------------------------
def _find_runs(dirs: list[str]) -> list[Path]:
    """Complete autolabel runs (manifest.json and frames/) named by ``dirs`` or one level below."""
    runs: list[Path] = []
    for d in dirs:
        p = Path(d).expanduser()
        if not p.is_dir():
            raise TwopointError(f"dirs: {d}: no such directory")
        if (p / "manifest.json").is_file() and (p / "frames").is_dir():
            runs.append(p)
            continue
        found = sorted(
            c for c in p.iterdir() if (c / "manifest.json").is_file() and (c / "frames").is_dir()
        )
        if not found:
            raise TwopointError(f"dirs: {d}: neither an autolabel run nor a parent of runs")
        runs += found
    runs = sorted(dict.fromkeys(r.resolve() for r in runs))
    names = [r.name for r in runs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise TwopointError(f"dirs: two runs named {dup[0]}: a shard corpus names runs uniquely")
    return runs


def _run_samples(run: Path) -> Iterator[Sample]:
    """The samples of one run directory, in stamp order (numeric)."""
    frames = {p.stem: p for p in (run / "frames").glob("*.jpg")}
    costs = (
        {p.stem: p for p in (run / "costmaps").glob("*.png")} if (run / "costmaps").is_dir() else {}
    )
    boxes: dict[str, dict[str, Any]] = {}
    if (run / "boxes.json").is_file():
        coco = json.loads((run / "boxes.json").read_text())
        anns: dict[int, list[Any]] = {}
        for a in coco.get("annotations", []):
            anns.setdefault(int(a["image_id"]), []).append(a)
        for im in coco.get("images", []):
            stem = Path(im["file_name"]).stem
            boxes[stem] = {"image": im, "annotations": anns.get(int(im["id"]), [])}
    keys = sorted(frames if not costs else set(frames) & set(costs), key=lambda s: (len(s), s))
    for s in keys:
        f = {"jpg": frames[s].read_bytes()}
        if s in costs:
            f["costmap.png"] = costs[s].read_bytes()
        if boxes:
            f["boxes.json"] = json.dumps(boxes.get(s, {"image": None, "annotations": []})).encode()
        yield Sample(run.name, s, f)


class _ShardWriter:
    """Tar shards of one split, each closed at ``max_bytes`` (or ``max_samples``)."""

    def __init__(self, root: Path, split: str, max_bytes: int, max_samples: int) -> None:
        self.root, self.split = root, split
        self.max_bytes, self.max_samples = max_bytes, max_samples
        self.shards: list[dict[str, Any]] = []
        self._tar: tarfile.TarFile | None = None
        self._n = 0

    def add(self, s: Sample) -> None:
        if self._tar is None:
            name = f"{self.split}-{len(self.shards):06d}.tar"
            self._tar = tarfile.open(self.root / name, "w", format=tarfile.USTAR_FORMAT)
            self.shards.append({"name": name, "split": self.split, "samples": 0, "runs": []})
            self._n = 0
        for ext, data in s.fields.items():
            info = tarfile.TarInfo(f"{s.run}/{s.stamp}.{ext}")
            info.size, info.mtime, info.mode = len(data), 0, 0o644
            self._tar.addfile(info, io.BytesIO(data))
        shard = self.shards[-1]
        shard["samples"] += 1
        if s.run not in shard["runs"]:
            shard["runs"].append(s.run)
        self._n += 1
        if self._n >= self.max_samples or self._tar.fileobj.tell() >= self.max_bytes:  # type: ignore[union-attr]
            self.close()

    def close(self) -> None:
        if self._tar is None:
            return
        self._tar.close()
        self._tar = None
        shard = self.shards[-1]
        path = self.root / shard["name"]
        with open(path, "rb") as f:
            os.fsync(f.fileno())
        shard["bytes"] = path.stat().st_size
        shard["sha256"] = _sha256(path)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def pack(
    dirs: list[str], out: str | Path, shard_mb: float = 256.0, shard_samples: int = 10_000
) -> dict[str, Any]:
    """Pack the runs of ``dirs`` into ``out`` (module docstring); the manifest. ``out`` appears
    complete or not at all (written as ``.<name>.partial``, then renamed)."""
    out = Path(out).expanduser()
    if out.exists():
        raise TwopointError(f"out={out}: exists; pack into a new directory")
    runs = _find_runs([str(d) for d in dirs])
    metas = []
    for r in runs:
        try:
            m = json.loads((r / "manifest.json").read_text())
        except json.JSONDecodeError as exc:
            raise TwopointError(f"{r / 'manifest.json'}: not JSON ({exc.msg})") from None
        split = m.get("split") if isinstance(m, dict) else None
        if split not in SPLITS:
            raise TwopointError(
                f"{r / 'manifest.json'}: split is {split!r}; expected train, val or test"
            )
        metas.append((r, split, m))
    tmp = out.with_name(f".{out.name}.partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        manifest: dict[str, Any] = {"format": FORMAT, "runs": [], "splits": {}, "shards": []}
        for split in SPLITS:
            writer = _ShardWriter(tmp, split, int(shard_mb * 1e6), shard_samples)
            names, frames = [], 0
            for r, s, m in metas:
                if s != split:
                    continue
                n = 0
                for sample in _run_samples(r):
                    writer.add(sample)
                    n += 1
                if n == 0:
                    raise TwopointError(f"{r}: no frames to pack")
                manifest["runs"].append(
                    {"name": r.name, "split": split, "frames": n, "source": str(r), "manifest": m}
                )
                names.append(r.name)
                frames += n
            writer.close()
            if names:
                manifest["splits"][split] = {
                    "runs": names,
                    "frames": frames,
                    "shards": [s["name"] for s in writer.shards],
                }
                manifest["shards"] += writer.shards
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1))
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest


# ----- reading ----------------------------------------------------------------------------------
class ShardCorpus:
    """A shard directory: its manifest, checked shards, and their samples."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root).expanduser()
        try:
            self.manifest: dict[str, Any] = json.loads((self.root / MANIFEST).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise TwopointError(
                f"{self.root / MANIFEST}: cannot read the shard manifest ({exc})"
            ) from None
        self.shards = {s["name"]: s for s in self.manifest.get("shards", [])}
        for s in self.shards.values():  # cheap start-up check: every shard there, at its size
            path = self.root / s["name"]
            if not path.is_file():
                raise TwopointError(f"{path}: shard missing (the manifest lists it)")
            size = path.stat().st_size
            if size != s["bytes"]:
                raise TwopointError(
                    f"{path}: damaged shard ({size} bytes, the manifest says {s['bytes']})"
                )

    def runs(self) -> list[dict[str, Any]]:
        return list(self.manifest.get("runs", []))

    def split_shards(self, split: str) -> list[str]:
        return list(self.manifest.get("splits", {}).get(split, {}).get("shards", []))

    def frames(self, split: str) -> int:
        return int(self.manifest.get("splits", {}).get(split, {}).get("frames", 0))

    def read(self, name: str) -> Iterator[Sample]:
        """The samples of shard ``name``, after its sha256 is checked (TwopointError if damaged)."""
        info = self.shards[name]
        path = self.root / name
        data = path.read_bytes()
        if hashlib.sha256(data).hexdigest() != info["sha256"]:
            raise TwopointError(f"{path}: damaged shard (sha256 differs from the manifest's)")
        current: Sample | None = None
        try:
            with tarfile.open(fileobj=io.BytesIO(data), mode="r:") as tar:
                for m in tar:
                    if not m.isfile():
                        continue
                    run, _, base = m.name.rpartition("/")
                    stamp, _, ext = base.partition(".")
                    if current is None or (current.run, current.stamp) != (run, stamp):
                        if current is not None:
                            yield current
                        current = Sample(run, stamp)
                    f = tar.extractfile(m)
                    assert f is not None
                    current.fields[ext] = f.read()
        except tarfile.TarError as exc:
            raise TwopointError(f"{path}: damaged shard ({exc})") from None
        if current is not None:
            yield current

    def samples(self, split: str) -> Iterator[Sample]:
        """Every sample of ``split`` in packing order (runs, then stamps)."""
        for name in self.split_shards(split):
            yield from self.read(name)


def stream(
    corpus: ShardCorpus,
    split: str,
    seed: int,
    reader: int,
    readers: int,
    skip: int = 0,
    buffer: int = 256,
) -> Iterator[Sample]:
    """The endless shuffled stream of reader ``reader`` of ``readers`` (module docstring), from
    its ``skip``-th sample on (skipped samples are not decoded)."""
    shards = corpus.split_shards(split)
    if not shards:
        raise TwopointError(f"no {split} shard in {corpus.root}")
    epoch, n = 0, 0
    while True:
        order = np.random.default_rng([seed, epoch]).permutation(len(shards))
        mine = [
            shards[order[i % len(shards)]]
            for i in range(reader, max(len(shards), readers), readers)
        ]
        rng = np.random.default_rng([seed, epoch, reader])
        pool: list[Sample] = []
        for name in mine:
            for s in corpus.read(name):
                pool.append(s)
                if len(pool) >= buffer:
                    out = pool.pop(int(rng.integers(len(pool))))
                    n += 1
                    if n > skip:
                        yield out
        while pool:
            out = pool.pop(int(rng.integers(len(pool))))
            n += 1
            if n > skip:
                yield out
        epoch += 1
