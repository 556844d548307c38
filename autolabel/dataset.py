"""Label one source run into a dataset directory (written atomically).

Layout of ``<out>/``::

    frames/<stamp_ns>.jpg      the bag's JPEG bytes as recorded (a raw Image encoded once)
    costmaps/<stamp_ns>.png    16-bit cost map, round(65535 * cost), 160x128
    boxes.json                 COCO detection: one category, every labelled frame as an image
    manifest.json              sources with sha256, centerline, calibration, config, counts, split

The directory is built as ``<parent>/.<name>.partial`` and renamed when complete, so a directory
under the real name is always finished; a finished run is skipped unless ``force``. One job at a
time holds ``out=`` (``twopoint.outputs.OutputLock``); a directory that is not an autolabel run
(its manifest does not say so) is never replaced, with or without ``force`` (``twopoint.outputs``).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from twopoint import __version__
from twopoint.autolabel.boxes import BoxLabel, Drop, project_box
from twopoint.autolabel.config import SPLITS, AutolabelConfig
from twopoint.autolabel.costmap import CenterlineField, encode_png16, heading_pose
from twopoint.autolabel.heights import aligned_lead
from twopoint.autolabel.sources import (
    camera_topic,
    file_record,
    frames,
    read_camera,
    read_poses,
    sha256_file,
)
from twopoint.camera import CameraModel
from twopoint.errors import TwopointError
from twopoint.images import jpeg_damage
from twopoint.outputs import OutputLock, check_parent_writable, check_replaceable, staged_dir
from twopoint.poses import Trajectory
from twopoint.track import Track

MANIFEST = "manifest.json"
BOXES = "boxes.json"
CATEGORY = {"id": 1, "name": "autorally", "supercategory": "vehicle"}


@dataclass
class RunResult:
    """What one labelling job did: the directory, whether it was skipped, the counts."""

    out: Path
    skipped: bool
    counts: dict[str, Any]


FORMAT = "twopoint-autolabel/1"


def is_finished(out: str | os.PathLike[str]) -> bool:
    """Whether ``out`` is a finished run directory (it has its manifest)."""
    return (Path(out) / MANIFEST).is_file()


def is_autolabel_run(out: Path) -> bool:
    """Whether ``out`` is an autolabel run: its manifest says ``format: twopoint-autolabel/...``."""
    try:
        man = json.loads((out / MANIFEST).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(man, dict) and str(man.get("format", "")).startswith("twopoint-autolabel/")


def _check_config(cfg: AutolabelConfig) -> None:
    if cfg.split not in SPLITS:
        raise TwopointError(f"split={cfg.split}: must be one of {', '.join(SPLITS)}")
    if bool(cfg.lead_bag) != bool(cfg.lead_poses):
        raise TwopointError("lead_bag= and lead_poses= go together (following runs need both)")
    if cfg.stride < 1:
        raise TwopointError(f"stride={cfg.stride}: must be at least 1")
    if not 0.0 <= cfg.boxes.min_visible_fraction <= 1.0:
        raise TwopointError("boxes.min_visible_fraction must lie in [0, 1]")
    if not 1 <= cfg.jpeg_quality <= 100:
        raise TwopointError(f"jpeg_quality={cfg.jpeg_quality}: must lie in 1..100")
    if not 0.0 <= cfg.min_pose_coverage <= 1.0:
        raise TwopointError(f"min_pose_coverage={cfg.min_pose_coverage}: must lie in [0, 1]")


def label_run(cfg: AutolabelConfig) -> RunResult:
    """Label one run: every camera frame inside the poses' span gets a cost map; with a lead,
    a COCO box wherever the lead's projected box is kept."""
    _check_config(cfg)
    out = Path(cfg.out)
    check_parent_writable(out)
    with OutputLock(out, "twopoint autolabel"):
        return _label_locked(cfg, out)


def _label_locked(cfg: AutolabelConfig, out: Path) -> RunResult:
    if is_autolabel_run(out) and not cfg.force:
        counts = json.loads((out / MANIFEST).read_text()).get("counts", {})
        return RunResult(out, True, counts)
    check_replaceable(out, "an autolabel run", is_autolabel_run, cfg.force)

    # everything that can be refused is read before anything is written
    track = Track.from_csv(cfg.centerline)
    poses = read_poses(cfg.poses)
    topic, msgtype, n_msgs = camera_topic(cfg.bag, cfg.topic)
    camera, intrinsics_source = read_camera(
        cfg.bag, cfg.intrinsics, cfg.extrinsics, cfg.camera_info_topic
    )
    lead = read_poses(cfg.lead_poses) if cfg.lead_poses else None
    alignment: dict[str, float] = {}
    if lead is not None and cfg.lead_height.enabled:
        lead, alignment = aligned_lead(poses, lead, cfg.lead_height)
    if cfg.lead_bag and not Path(cfg.lead_bag).is_file():
        raise TwopointError(f"{cfg.lead_bag}: lead bag not found")

    # a partial left by a job that died is removed (we hold the lock: no live job writes it)
    with staged_dir(out) as tmp:
        (tmp / "frames").mkdir(parents=True)
        (tmp / "costmaps").mkdir()
        counts, coco = _label_frames(cfg, tmp, track, poses, lead, camera, topic, n_msgs)
        if counts["labelled"] == 0:
            a, b = poses.span_ns
            raise TwopointError(
                f"{cfg.poses}: the poses [{a}, {b}] ns cover none of the {counts['frames']} "
                f"frames of {cfg.bag} on {topic}"
            )
        if counts["on_track"] == 0:
            raise TwopointError(
                f"{cfg.centerline}: no labelled frame of {cfg.bag} is on this centerline "
                "(a survey of another track?)"
            )
        (tmp / BOXES).write_text(json.dumps(coco, indent=1) + "\n")
        manifest = _manifest(cfg, track, camera, intrinsics_source, topic, msgtype, counts)
        if alignment:
            manifest["lead_height_alignment"] = alignment
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return RunResult(out, False, counts)


def _label_frames(
    cfg: AutolabelConfig,
    tmp: Path,
    track: Track,
    poses: Trajectory,
    lead: Trajectory | None,
    camera: CameraModel,
    topic: str,
    n_msgs: int,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Write frames and cost maps; return the counts and the COCO document."""
    field = CenterlineField(track, res_m=cfg.costmap.field_res_m)
    images: list[dict[str, Any]] = []
    annotations: list[dict[str, Any]] = []
    drops: Counter[str] = Counter()
    n_frames = n_outside = n_on_track = n_dup = n_reencoded = n_stride = n_damaged = 0
    seen: set[int] = set()
    bar = tqdm(total=n_msgs, desc=f"autolabel {Path(cfg.out).name}", disable=not cfg.progress)
    # the bar is closed (its line ended) before an error is printed
    for i, (frame, width, height) in enumerate(_closing(bar, cfg.bag, topic, cfg.jpeg_quality)):
        bar.update(1)
        n_frames += 1
        if i % cfg.stride:
            n_stride += 1
            continue
        if (width, height) != (camera.width, camera.height):
            raise TwopointError(
                f"{cfg.bag}: {topic} frame at {frame.stamp_ns} ns is {width}x{height}, the "
                f"calibration is {camera.width}x{camera.height}"
            )
        if not poses.covers(frame.stamp_ns):
            n_outside += 1
            continue
        if frame.stamp_ns in seen:
            n_dup += 1
            continue
        if not frame.encoded_here and (why := jpeg_damage(frame.jpeg)) is not None:
            if not cfg.skip_damaged:
                bar.close()
                raise TwopointError(
                    f"{cfg.bag}: {topic} frame at {frame.stamp_ns} ns does not decode ({why}); "
                    "skip_damaged=true leaves such frames out and counts them"
                )
            n_damaged += 1
            continue
        seen.add(frame.stamp_ns)
        world_T_base = poses.at(frame.stamp_ns)
        x, y, _ = heading_pose(world_T_base)
        pr = track.project(np.array([[x, y]]))
        if abs(pr.lateral_m[0]) <= pr.width_m[0] / 2.0 + cfg.costmap.off_track_margin_m:
            n_on_track += 1
        name = f"{frame.stamp_ns}"
        (tmp / "frames" / f"{name}.jpg").write_bytes(frame.jpeg)
        (tmp / "costmaps" / f"{name}.png").write_bytes(encode_png16(field.cost(world_T_base)))
        n_reencoded += frame.encoded_here
        image_id = len(images) + 1
        images.append(
            {
                "id": image_id,
                "file_name": f"frames/{name}.jpg",
                "width": width,
                "height": height,
                "stamp_ns": frame.stamp_ns,
            }
        )
        if lead is None:
            continue
        box = _lead_box(camera, world_T_base, lead, frame.stamp_ns, cfg)
        if not box.kept:
            drops[box.drop.value if box.drop else "unknown"] += 1
            continue
        x0, y0, x1, y1 = box.xyxy  # type: ignore[misc]
        annotations.append(
            {
                "id": len(annotations) + 1,
                "image_id": image_id,
                "category_id": CATEGORY["id"],
                "bbox": [round(x0, 3), round(y0, 3), round(x1 - x0, 3), round(y1 - y0, 3)],
                "area": round((x1 - x0) * (y1 - y0), 3),
                "iscrowd": 0,
            }
        )
    bar.close()
    kept = n_frames - n_stride
    if images and kept and n_outside / kept > 1.0 - cfg.min_pose_coverage:
        a, b = poses.span_ns
        raise TwopointError(
            f"{cfg.poses}: the poses [{a}, {b}] ns cover {kept - n_outside} of the {kept} frames "
            f"of {cfg.bag} ({100.0 * (kept - n_outside) / kept:.0f}%, min_pose_coverage="
            f"{cfg.min_pose_coverage:g}); localize the whole bag, or lower min_pose_coverage"
        )
    counts: dict[str, Any] = {
        "frames": n_frames,
        "labelled": len(images),
        "skipped_outside_poses": n_outside,
        "skipped_stride": n_stride,
        "damaged_frames": n_damaged,
        "duplicate_stamps": n_dup,
        "on_track": n_on_track,
        "off_track": len(images) - n_on_track,
        "reencoded_frames": n_reencoded,
        "boxes": len(annotations),
        "images_without_box": len(images) - len(annotations) if lead is not None else len(images),
        "dropped_boxes": {d.value: drops.get(d.value, 0) for d in Drop} if lead is not None else {},
    }
    coco = {
        "info": {"description": f"twopoint autolabel of {cfg.bag}", "version": __version__},
        "licenses": [],
        "categories": [CATEGORY],
        "images": images,
        "annotations": annotations,
    }
    return counts, coco


def _closing(bar: tqdm, bag: str, topic: str, quality: int) -> Iterator[tuple[Any, int, int]]:
    """:func:`frames` of ``bag``, closing ``bar`` first when reading them fails."""
    try:
        yield from frames(bag, topic, quality)
    except BaseException:
        bar.close()
        raise


def _lead_box(
    camera: CameraModel,
    world_T_ego: np.ndarray,
    lead: Trajectory,
    t_ns: int,
    cfg: AutolabelConfig,
) -> BoxLabel:
    if not lead.covers(t_ns):
        return BoxLabel(None, Drop.LEAD_OUTSIDE_POSES)
    return project_box(camera, world_T_ego, lead.at(t_ns), cfg.boxes)


def _manifest(
    cfg: AutolabelConfig,
    track: Track,
    camera: CameraModel,
    intrinsics_source: str,
    topic: str,
    msgtype: str,
    counts: dict[str, Any],
) -> dict[str, Any]:
    sources: dict[str, Any] = {
        "bag": file_record(cfg.bag),
        "poses": file_record(cfg.poses),
        "camera_topic": topic,
        "camera_type": msgtype,
    }
    if cfg.lead_bag:
        sources["lead_bag"] = file_record(cfg.lead_bag)
        sources["lead_poses"] = file_record(cfg.lead_poses)
    return {
        "format": FORMAT,
        "version": __version__,
        "split": cfg.split,
        "conditions": cfg.conditions,
        "mode": "follow" if cfg.lead_bag else "solo",
        "sources": sources,
        "centerline": {
            "path": str(cfg.centerline),
            "sha256": sha256_file(cfg.centerline),
            "length_m": round(track.length_m, 4),
            "width_m": round(float(np.mean(track.width_m)), 4),
        },
        "calibration": {
            "intrinsics": intrinsics_source,
            "extrinsics": cfg.extrinsics or "configs/camera/autorally.yaml",
            "width": camera.width,
            "height": camera.height,
            "K": np.asarray(camera.K).round(6).tolist(),
            "D": np.asarray(camera.D).round(9).tolist(),
            "base_T_cam": np.asarray(camera.base_T_cam).round(9).tolist(),
        },
        "costmap": {"rows": 128, "cols": 160, "px_per_m": 15.0, "png_scale": 65535},
        "config": dataclasses.asdict(cfg),
        "counts": counts,
    }
