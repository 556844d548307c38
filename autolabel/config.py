"""Structured configs of the autolabel commands (the schema of ``configs/autolabel*.yaml``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from twopoint.autolabel.boxes import BoxConfig
from twopoint.autolabel.heights import HeightAlignConfig
from twopoint.autorally import TOPIC_CAMERA_INFO

SPLITS = ("train", "val", "test")


@dataclass
class CostmapConfig:
    """How the cost-map labels are computed (the map's geometry itself is fixed: 160x128, 15 px/m)."""

    field_res_m: float = 0.05  # world grid of the centerline's signed offset (bilinear lookup)
    off_track_margin_m: float = (
        0.5  # ego farther than half the width + this: frame counted off-track
    )


@dataclass
class AutolabelConfig:
    """``twopoint autolabel``: one source run -> one dataset directory."""

    bag: str = "???"  # the (trailing) car's bag: camera frames and CameraInfo
    poses: str = "???"  # its localization: <stem>.tum (or a bag with /pose_estimate)
    centerline: str = "???"  # the surveyed centerline CSV (x_m,y_m[,width_m])
    out: str = "???"  # the run's dataset directory
    lead_bag: str = ""  # following runs: the leading car's bag ...
    lead_poses: str = ""  # ... and its localization (same clock and frame)
    split: str = "train"  # train | val | test: splits are by run, never by frame
    # what the recording looked like, as whoever recorded it notes it (e.g. an appearance family,
    # "wet, low sun"); written to the manifest, where `twopoint eval` groups its runs by it
    conditions: str = ""
    force: bool = False  # relabel a finished run directory
    topic: str = ""  # camera topic (default: the compressed AutoRally one, else the raw one)
    camera_info_topic: str = TOPIC_CAMERA_INFO
    intrinsics: str = ""  # ROS camera calibration YAML, for a bag without CameraInfo
    extrinsics: str = ""  # base_link -> camera YAML (default: configs/camera/autorally.yaml)
    jpeg_quality: int = 95  # a raw Image topic is encoded once at this quality
    stride: int = 1  # label every n-th frame
    # a frame whose JPEG does not decode completely (a damaged bag): refused, or with
    # skip_damaged=true left out and counted (manifest counts.damaged_frames)
    skip_damaged: bool = False
    # refused when the poses cover less than this fraction of the (stride-kept) frames: a
    # localization of part of the bag labels part of the run (0: label whatever they cover)
    min_pose_coverage: float = 0.5
    costmap: CostmapConfig = field(default_factory=CostmapConfig)
    boxes: BoxConfig = field(default_factory=BoxConfig)
    lead_height: HeightAlignConfig = field(default_factory=HeightAlignConfig)  # shared-ground z
    progress: bool = True


@dataclass
class PreviewConfig:
    """``twopoint autolabel preview``: a contact sheet of a labelled run."""

    dir: str = "???"
    out: str = "???"  # PNG
    frames: int = 12  # how many frames (evenly spaced; those with a box first in following runs)
    columns: int = 3


@dataclass
class ExportMppiConfig:
    """``twopoint autolabel export-mppi``: the surveyed track as an AutoRally MPPI costmap."""

    centerline: str = "???"
    out: str = "???"  # .npz
    pixels_per_meter: float = 20.0  # AutoRally's own maps use 20
    margin_m: float = 2.0  # beyond the track's outer edge on every side
