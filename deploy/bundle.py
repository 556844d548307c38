"""The vehicle bundle: what goes on the car, checked file by file against its manifest.

A bundle is one directory (optionally also a ``.tar.gz`` of it)::

    <name>/
      manifest.json   format version, twopoint version, created (UTC), git commit, files
      lanecost.onnx   the lane-cost network
      detector.onnx   the leading-car detector (optional; runtime.mode=follow needs it)
      vehicle.yaml    the VehicleConfig: controller (Table I, steering map), car stack, runtime
      camera.yaml     ROS camera_info intrinsics + extrinsics (translation_m, rpy_deg, frame_id)
      net_camera.yaml the camera the networks were trained on, in the same format (optional: only
                      when it is not camera.yaml's; the runtime then warps each frame into it,
                      twopoint.rectify)

``camera.yaml`` is read by both :func:`twopoint.camera.load_intrinsics` and
:func:`twopoint.camera.load_extrinsics`. ``manifest.json`` lists every other file with its size
and sha256; :func:`verify_bundle` refuses anything missing, extra or changed. Tarballs are
extracted safely (no absolute names, ``..``, links, devices or duplicates) into a temporary
directory first. Building is atomic: ``<dir>/.<name>.partial`` is renamed when complete.
"""

from __future__ import annotations

import contextlib
import gzip
import hashlib
import json
import os
import re
import shutil
import sys
import tarfile
import tempfile
import zlib
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import yaml
from omegaconf import OmegaConf
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException

import twopoint
from twopoint.atomic import atomic_path, ensure_parent, partial_path
from twopoint.camera import (
    BODY_R_OPTICAL,
    CameraModel,
    load_extrinsics,
    load_intrinsics,
    mount_matrix,
    mount_rpy_deg,
)
from twopoint.deploy.config import MODES, VehicleConfig, validate_vehicle
from twopoint.errors import TwopointError
from twopoint.outputs import OutputLock, check_replaceable
from twopoint.provenance import git_commit
from twopoint.rectify import same_camera

FORMAT = "twopoint-bundle"
FORMAT_VERSION = 1
KNOWN_FORMAT_VERSIONS = (1,)
MANIFEST = "manifest.json"
LANECOST = "lanecost.onnx"
DETECTOR = "detector.onnx"
VEHICLE = "vehicle.yaml"
CAMERA = "camera.yaml"
NET_CAMERA = "net_camera.yaml"
REQUIRED = (LANECOST, VEHICLE, CAMERA)
_SHA256 = re.compile(r"^[0-9a-f]{64}$")
_SAFE_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class FileEntry:
    """One file of a bundle as the manifest records it."""

    sha256: str
    size: int


@dataclass(frozen=True)
class Manifest:
    """A bundle's ``manifest.json``."""

    format_version: int
    name: str
    version: str
    twopoint_version: str
    created: str  # UTC, ISO 8601
    git_commit: str  # of the twopoint checkout that built it, or "unknown"
    files: dict[str, FileEntry]  # every file but manifest.json

    def to_dict(self) -> dict[str, Any]:
        """The JSON mapping written as ``manifest.json``."""
        return {
            "format": FORMAT,
            "format_version": self.format_version,
            "name": self.name,
            "version": self.version,
            "twopoint_version": self.twopoint_version,
            "created": self.created,
            "git_commit": self.git_commit,
            "files": {
                n: {"sha256": e.sha256, "size": e.size} for n, e in sorted(self.files.items())
            },
        }


@dataclass(frozen=True)
class Bundle:
    """A verified, loaded bundle; the paths are inside ``root``."""

    root: Path
    manifest: dict[str, Any]
    lanecost_onnx: Path
    detector_onnx: Path | None
    vehicle: VehicleConfig
    camera: CameraModel
    net_camera: CameraModel | None = None  # the nets' training camera, where not ``camera``


# ----- building ------------------------------------------------------------------------------------
def tarball_path(out: str | os.PathLike[str]) -> Path:
    """The tarball written beside bundle directory ``out``: ``<out>.tar.gz``."""
    out = Path(out)
    return out.with_name(f"{out.name}.tar.gz")


def build_bundle(out: str | os.PathLike[str], *args: Any, **kwargs: Any) -> Path:
    """Build the bundle ``out`` holding its lock (``twopoint.outputs.OutputLock``): a second build
    into the same ``out=`` is refused in one line. Arguments: :func:`_build_bundle`."""
    with OutputLock(_bundle_dir(out), "twopoint bundle build"):
        return _build_bundle(out, *args, **kwargs)


def _bundle_dir(out: str | os.PathLike[str]) -> Path:
    p = Path(out)
    return Path(os.path.abspath(p)) if p.name in ("", ".", "..") else p


def _build_bundle(
    out: str | os.PathLike[str],
    lanecost_onnx: str | os.PathLike[str],
    detector_onnx: str | os.PathLike[str] | None,
    vehicle: VehicleConfig,
    camera: CameraModel,
    *,
    net_camera: CameraModel | None = None,
    tar: bool = False,
    force: bool = False,
    name: str | None = None,
    version: str = "1",
) -> Path:
    """Write the bundle directory ``out`` (and ``<out>.tar.gz`` if ``tar``); return ``out``.

    ``net_camera``: the camera the networks were trained on; written as ``net_camera.yaml`` when
    it is not ``camera`` (:func:`twopoint.rectify.same_camera`).

    The ONNX files are checked with ``onnx.checker``; ``name`` defaults to ``out``'s name. An
    existing ``out`` (or tarball) is refused unless ``force``, and then replaced only once the
    new bundle is complete; a failed build leaves no partial directory.
    """
    out = _bundle_dir(out)
    lanecost = Path(lanecost_onnx)
    detector = Path(detector_onnx) if detector_onnx not in (None, "") else None
    _check_onnx(lanecost, "lanecost")
    if detector is not None:
        _check_onnx(detector, "detector")
    vehicle_text = _vehicle_yaml(vehicle, has_detector=detector is not None)
    camera_text = _camera_yaml(camera)
    if net_camera is not None and same_camera(net_camera, camera):
        net_camera = None
    net_text = None if net_camera is None else _camera_yaml(net_camera, "net_camera")
    check_runnable(lanecost, detector, vehicle, camera, "vehicle.", net_camera)
    tar_out = tarball_path(out) if tar else None
    _check_replaceable(out, tar_out, force)

    ensure_parent(out)
    partial = partial_path(out)
    if partial.exists():  # left by a build that was killed
        shutil.rmtree(partial)
    try:
        partial.mkdir()
        shutil.copyfile(lanecost, partial / LANECOST)
        if detector is not None:
            shutil.copyfile(detector, partial / DETECTOR)
        (partial / VEHICLE).write_text(vehicle_text)
        (partial / CAMERA).write_text(camera_text)
        if net_text is not None:
            (partial / NET_CAMERA).write_text(net_text)
        created = datetime.now(UTC).replace(microsecond=0)
        files = {n: _entry(partial / n) for n in sorted(os.listdir(partial))}
        manifest = Manifest(
            format_version=FORMAT_VERSION,
            name=name or out.name,
            version=str(version),
            twopoint_version=twopoint.__version__,
            created=created.isoformat().replace("+00:00", "Z"),
            git_commit=git_commit(),
            files=files,
        )
        (partial / MANIFEST).write_text(json.dumps(manifest.to_dict(), indent=2) + "\n")
        _verify_dir(partial, f"{out}/")
        with atomic_path(tar_out) if tar_out else contextlib.nullcontext() as tar_tmp:
            if tar_tmp is not None:
                _write_tar(partial, out.name, tar_tmp, int(created.timestamp()))
            _swap_in(partial, out)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return out


def _check_onnx(path: Path, role: str) -> None:
    """TwopointError unless ``path`` is a self-contained ONNX model that passes onnx.checker."""
    import onnx  # here: protobuf is slow to import and only building needs it

    if not path.is_file():
        raise TwopointError(f"{path}: {role} model not found")
    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception as exc:  # DecodeError and friends: protobuf's types are not public
        raise TwopointError(f"{path}: not an ONNX model ({_first_line(exc)})") from None
    external = [
        t.name for t in model.graph.initializer if t.data_location == onnx.TensorProto.EXTERNAL
    ]
    if external:
        raise TwopointError(
            f"{path}: the {role} model keeps weights in external data files ({external[0]}, ...); "
            "save it as one file"
        )
    try:
        onnx.checker.check_model(model)
    except Exception as exc:  # onnx.checker.ValidationError, or protobuf errors of a junk file
        raise TwopointError(f"{path}: not a valid ONNX model ({_first_line(exc)})") from None
    if not model.graph.input or not model.graph.output:
        raise TwopointError(f"{path}: the {role} model has no inputs or no outputs")


def _vehicle_yaml(vehicle: VehicleConfig, has_detector: bool) -> str:
    """``vehicle.yaml``: the structured dump of ``vehicle`` (type-checked by OmegaConf)."""
    if not isinstance(vehicle, VehicleConfig):
        raise TwopointError(f"vehicle: expected a VehicleConfig, got {type(vehicle).__name__}")
    try:
        text = OmegaConf.to_yaml(OmegaConf.structured(vehicle))
    except OmegaConfBaseException as exc:
        raise TwopointError(f"vehicle: {_omegaconf_line(exc)}") from None
    _check_mode(vehicle, has_detector, "vehicle")
    return "# twopoint vehicle bundle: the VehicleConfig (twopoint.deploy.config)\n" + text


def _check_mode(vehicle: VehicleConfig, has_detector: bool, where: str) -> None:
    mode = vehicle.runtime.mode
    if mode not in MODES:
        raise TwopointError(f"{where}: runtime.mode={mode}: choose one of {', '.join(MODES)}")
    if mode == "follow" and not has_detector:
        raise TwopointError(f"{where}: runtime.mode=follow needs a detector ({DETECTOR})")


def _camera_yaml(camera: CameraModel, what: str = "camera") -> str:
    """``camera.yaml``: ROS camera_info intrinsics and the extrinsics of configs/camera/autorally.yaml."""
    K = np.asarray(camera.K, dtype=float)
    T = np.asarray(camera.base_T_cam, dtype=float)
    D = np.asarray(camera.D, dtype=float).reshape(-1)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or not (K[0, 0] > 0 and K[1, 1] > 0):
        raise TwopointError(f"{what}: K must be a finite 3x3 matrix with focal lengths, got {K}")
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise TwopointError(f"{what}: base_T_cam must be a finite 4x4 matrix")
    body_R = T[:3, :3] @ BODY_R_OPTICAL.T
    if not np.allclose(body_R @ body_R.T, np.eye(3), atol=1e-9) or np.linalg.det(body_R) < 0:
        raise TwopointError(f"{what}: base_T_cam is not a rigid transform (rotation + translation)")
    rpy_deg = [round(v, 10) for v in mount_rpy_deg(T)]  # 8.0, not 8.00..01
    translation = [float(v) for v in T[:3, 3]]
    if not np.allclose(mount_matrix(translation, np.deg2rad(rpy_deg)), T, atol=1e-9):
        raise TwopointError(f"{what}: base_T_cam is not a rigid transform (rotation + translation)")
    P = np.hstack([K, np.zeros((3, 1))])

    def mat(a: np.ndarray, rows: int, cols: int) -> dict[str, Any]:
        return {"rows": rows, "cols": cols, "data": [float(v) for v in a.reshape(-1)]}

    data = {
        "image_width": int(camera.width),
        "image_height": int(camera.height),
        "camera_name": str(camera.frame_id),
        "camera_matrix": mat(K, 3, 3),
        "distortion_model": "plumb_bob",
        "distortion_coefficients": mat(D, 1, D.size),
        "rectification_matrix": mat(np.eye(3), 3, 3),
        "projection_matrix": mat(P, 3, 4),
        "frame_id": str(camera.frame_id),
        "translation_m": translation,
        "rpy_deg": rpy_deg,
    }
    role = "the camera" if what == "camera" else "the camera the networks were trained on"
    head = (
        f"# twopoint vehicle bundle: {role}. Intrinsics as a ROS camera_info YAML; extrinsics as\n"
        f"# configs/camera/autorally.yaml (camera BODY frame in base_link, tf2 rpy in degrees).\n"
    )
    return head + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def _check_replaceable(out: Path, tar_out: Path | None, force: bool) -> None:
    """Refuse an existing output unless ``force``; never replace a directory that is not a bundle
    (``twopoint.outputs.check_replaceable``), nor a tarball name that is a directory."""
    check_replaceable(out, "a bundle", _is_bundle, force)
    if tar_out is not None and (tar_out.exists() or tar_out.is_symlink()):
        if tar_out.is_dir():
            raise TwopointError(f"{tar_out}: is a directory; not replacing it")
        if not force:
            raise TwopointError(f"{tar_out}: exists; force=true replaces it")


def _is_bundle(path: Path) -> bool:
    """Whether ``path`` is a bundle directory: its manifest has the bundle's format_version."""
    try:
        data = json.loads((path / MANIFEST).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and "format_version" in data and "files" in data


def _swap_in(partial: Path, out: Path) -> None:
    """Rename the complete ``partial`` to ``out``, replacing an old ``out`` only at that point."""
    old = out.with_name(f".{out.name}.old")
    if old.exists():
        shutil.rmtree(old)
    if out.exists():
        os.rename(out, old)
    try:
        os.rename(partial, out)
    except BaseException:
        if old.exists():
            os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _write_tar(src: Path, top: str, dest: Path, mtime: int) -> None:
    """``src``'s files as ``<top>/<file>`` in a gzip tarball: sorted, owner 0, fixed times."""

    def info(name: str, size: int, is_dir: bool) -> tarfile.TarInfo:
        ti = tarfile.TarInfo(name)
        ti.type = tarfile.DIRTYPE if is_dir else tarfile.REGTYPE
        ti.size, ti.mode, ti.mtime = size, 0o755 if is_dir else 0o644, mtime
        ti.uid = ti.gid = 0
        ti.uname = ti.gname = ""
        return ti

    with (
        open(dest, "wb") as raw,
        gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=mtime) as gz,
        tarfile.open(fileobj=gz, mode="w", format=tarfile.PAX_FORMAT) as tf,
    ):
        tf.addfile(info(top, 0, True))
        for name in sorted(os.listdir(src)):
            path = src / name
            with open(path, "rb") as f:
                tf.addfile(info(f"{top}/{name}", path.stat().st_size, False), f)


def _entry(path: Path) -> FileEntry:
    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
            size += len(chunk)
    return FileEntry(sha256=h.hexdigest(), size=size)


# ----- verifying -----------------------------------------------------------------------------------
def verify_bundle(path: str | os.PathLike[str], contents: bool = True) -> Manifest:
    """The manifest of the bundle at ``path`` (a directory or a ``.tar.gz``), every file checked.

    TwopointError naming the file for a missing, extra or changed file, an unreadable manifest
    or one of an unknown format version, and for an unsafe tarball member. With ``contents``
    also what the runtime needs (:func:`check_runnable`): a bundle that verifies can be run.
    """
    p = Path(path)
    if p.is_dir():
        manifest = _verify_dir(p, f"{p}/")
        if contents:
            _check_contents(p, f"{p}/", manifest)
        return manifest
    _require_tarball(p)
    with tempfile.TemporaryDirectory(prefix="twopoint-bundle-") as tmp:
        root, prefix = _safe_extract(p, Path(tmp))
        manifest = _verify_dir(root, prefix)
        if contents:
            _check_contents(root, prefix, manifest)
        return manifest


def _require_tarball(p: Path) -> None:
    if not p.exists():
        raise TwopointError(f"{p}: no such bundle (a directory or a .tar.gz)")
    if not p.is_file():
        raise TwopointError(f"{p}: not a bundle directory or .tar.gz")


def _verify_dir(root: Path, prefix: str) -> Manifest:
    """Check the files of bundle directory ``root``; ``prefix`` + a name says where in messages."""
    manifest = _read_manifest(root / MANIFEST, f"{prefix}{MANIFEST}")
    for name in sorted(os.listdir(root)):
        if name != MANIFEST and name not in manifest.files:
            raise TwopointError(f"{prefix}{name}: an extra file, not listed in {MANIFEST}")
    for name, entry in manifest.files.items():
        path = root / name
        where = f"{prefix}{name}"
        if not (path.exists() or path.is_symlink()):
            raise TwopointError(f"{where}: missing (listed in {MANIFEST})")
        if path.is_symlink() or not path.is_file():
            raise TwopointError(f"{where}: not a regular file")
        got = _entry(path)
        if got.size != entry.size:
            raise TwopointError(f"{where}: {got.size} bytes, {MANIFEST} says {entry.size}")
        if got.sha256 != entry.sha256:
            raise TwopointError(f"{where}: sha256 differs from {MANIFEST} (the file was changed)")
    return manifest


def _read_manifest(path: Path, where: str) -> Manifest:
    """Parse and check ``manifest.json``; TwopointError naming ``where``."""
    if path.is_symlink() or (path.exists() and not path.is_file()):
        raise TwopointError(f"{where}: not a regular file")
    if not path.exists():
        raise TwopointError(f"{where}: missing (not a bundle?)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise TwopointError(f"{where}: unreadable manifest ({_first_line(exc)})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise TwopointError(f'{where}: not a bundle manifest (no "format": "{FORMAT}")')
    fv = data.get("format_version")
    if type(fv) is not int or fv not in KNOWN_FORMAT_VERSIONS:
        known = ", ".join(map(str, KNOWN_FORMAT_VERSIONS))
        raise TwopointError(
            f"{where}: unknown bundle format version {fv!r} (this twopoint reads {known})"
        )
    text = {}
    for key in ("name", "version", "twopoint_version", "created", "git_commit"):
        if not isinstance(data.get(key), str):
            raise TwopointError(f"{where}: unreadable manifest ({key} must be a string)")
        text[key] = data[key]
    files = data.get("files")
    if not isinstance(files, dict):
        raise TwopointError(f"{where}: unreadable manifest (files must be a mapping)")
    entries = {}
    for name, e in files.items():
        if not _SAFE_NAME.match(name) or name == MANIFEST:
            raise TwopointError(f"{where}: unreadable manifest (bad file name {name!r})")
        ok = isinstance(e, dict) and isinstance(e.get("sha256"), str)
        ok = ok and _SHA256.match(e["sha256"]) is not None
        ok = ok and type(e.get("size")) is int and e["size"] >= 0
        if not ok:
            raise TwopointError(
                f"{where}: unreadable manifest ({name} needs a sha256 (64 hex) and a size)"
            )
        entries[name] = FileEntry(sha256=e["sha256"], size=e["size"])
    for name in REQUIRED:
        if name not in entries:
            raise TwopointError(f"{where}: does not list {name}")
    return Manifest(format_version=fv, files=entries, **text)


# ----- what the runtime needs ----------------------------------------------------------------------
def _check_contents(root: Path, prefix: str, manifest: Manifest) -> None:
    """:func:`check_runnable` of a verified bundle directory; messages name the bundle's files."""
    has_detector = DETECTOR in manifest.files
    vehicle = load_vehicle_yaml(root / VEHICLE, f"{prefix}{VEHICLE}")
    _check_mode(vehicle, has_detector, f"{prefix}{VEHICLE}")
    camera = _load_camera(root / CAMERA, f"{prefix}{CAMERA}")
    net_camera = _load_net_camera(root, prefix, manifest)
    try:
        check_runnable(
            root / LANECOST,
            root / DETECTOR if has_detector else None,
            vehicle,
            camera,
            f"{prefix}{VEHICLE}: ",
            net_camera,
        )
    except TwopointError as exc:
        raise TwopointError(str(exc).replace(f"{root}/", prefix)) from None


def check_runnable(
    lanecost: Path,
    detector: Path | None,
    vehicle: VehicleConfig,
    camera: CameraModel,
    where: str,
    net_camera: CameraModel | None = None,
) -> None:
    """TwopointError (one line) unless the runtime can be built from these and run a frame.

    ``vehicle`` in the schema's ranges (:func:`twopoint.deploy.config.validate_vehicle`, keys
    prefixed by ``where``); each model loaded in onnxruntime as the runtime loads it, its kind
    (``metadata_props`` ``model_name``: the lane net in the lane slot, a YOLOv2 in the
    detector's) and input checked, and one blank frame run through it: the lane net must answer
    ``(1, 1, 128, 160)``, the detector its head ``(1, num (5 + classes), H/32, W/32)``; then the
    controller and :class:`~twopoint.deploy.runtime.VisionRuntime` are built as ``replay`` builds
    them.
    """
    from twopoint.control.stack import build_controller
    from twopoint.deploy.onnx_models import DetectorOnnx, LaneCostOnnx
    from twopoint.deploy.runtime import VisionRuntime
    from twopoint.models.common.onnx_runtime import INPUT, LANE_HW

    validate_vehicle(vehicle, where)
    lane = LaneCostOnnx(lanecost, threads=1)
    if lane.input_hw != LANE_HW:
        raise TwopointError(
            f"{lanecost}: lane net input {lane.input_hw[0]}x{lane.input_hw[1]}, "
            f"the runtime needs {LANE_HW[0]}x{LANE_HW[1]}"
        )
    _run_blank(lane.session, lanecost, INPUT, lane.input_hw, (1, 1, *LANE_HW), "lane net")
    det = None
    if detector is not None:
        det = DetectorOnnx(detector, threads=1, nms_iou=vehicle.runtime.nms_iou)
        h, w = det.input_hw
        if h % 32 or w % 32:
            raise TwopointError(f"{detector}: detector input {h}x{w}, not a multiple of 32")
        r = det.region
        head = (1, r.num * (5 + r.classes), h // 32, w // 32)
        _run_blank(det.session, detector, INPUT, det.input_hw, head, "detector")
    speed = vehicle.runtime.speed_mps
    controller = build_controller(vehicle.controller, vehicle.car, speed)
    VisionRuntime(
        vehicle,
        controller,
        lane,
        camera,
        det if vehicle.runtime.mode == "follow" else None,
        net_camera=net_camera,
    )


def _run_blank(
    session: Any, path: Path, name: str, hw: tuple[int, int], want: tuple[int, ...], role: str
) -> None:
    """Run one blank frame through ``session``; TwopointError unless its output is ``want``."""
    try:
        (out, *rest) = session.run(None, {name: np.zeros((1, 3, *hw), np.float32)})
    except Exception as exc:  # onnxruntime's RuntimeException and friends
        raise TwopointError(
            f"{path}: the {role} does not run a frame ({_first_line(exc)})"
        ) from None
    if rest or tuple(out.shape) != want or not np.all(np.isfinite(out)):
        got = "x".join(map(str, out.shape))
        raise TwopointError(
            f"{path}: the {role} answers {got}{' and more' if rest else ''}, "
            f"the runtime needs {'x'.join(map(str, want))} (finite)"
        )


# ----- safe extraction -----------------------------------------------------------------------------
def _safe_extract(tar_path: Path, dest: Path) -> tuple[Path, str]:
    """Extract ``tar_path`` into the empty ``dest``; return the bundle root and the message prefix.

    Every member is checked before anything is written: no absolute name, no ``..``, no link,
    device or fifo, no duplicate; then tarfile's "data" filter extracts (where Python has it).
    """
    try:
        with tarfile.open(tar_path, "r:*") as tf:
            members = tf.getmembers()
            seen: set[str] = set()
            tops = {_check_member(m, tar_path, seen) for m in members}
            if hasattr(tarfile, "data_filter"):
                tf.extractall(dest, members=members, filter="data")
            else:  # pragma: no cover - Python without extraction filters (< 3.11.4)
                tf.extractall(dest, members=members)
    except tarfile.FilterError as exc:
        raise TwopointError(f"{tar_path}: unsafe member ({_first_line(exc)})") from None
    except (tarfile.TarError, EOFError, zlib.error, gzip.BadGzipFile) as exc:
        raise TwopointError(f"{tar_path}: not a readable .tar.gz ({_first_line(exc)})") from None
    tops.discard("")
    if not (dest / MANIFEST).exists() and len(tops) == 1:
        top = tops.pop()
        if (dest / top).is_dir():
            return dest / top, f"{tar_path}:{top}/"
    return dest, f"{tar_path}:"


def _check_member(m: tarfile.TarInfo, tar_path: Path, seen: set[str]) -> str:
    """The first path component of a safe member; TwopointError naming the member otherwise."""
    name = m.name
    what = f"{tar_path}: unsafe member {name!r}"
    if not name or name.startswith(("/", "\\")) or PurePosixPath(name).is_absolute():
        raise TwopointError(f"{what} (an absolute name)")
    parts = [p for p in PurePosixPath(name).parts if p != "."]
    if ".." in parts or "\\" in name:
        raise TwopointError(f"{what} (a path out of the bundle)")
    if m.issym() or m.islnk():
        raise TwopointError(f"{what} (a link to {m.linkname!r}; bundles hold only files)")
    if not (m.isfile() or m.isdir()):
        raise TwopointError(f"{what} (a device, fifo or other special file)")
    key = "/".join(parts)
    if key in seen:
        raise TwopointError(f"{what} (a duplicate name)")
    seen.add(key)
    return parts[0] if parts else ""


# ----- loading -------------------------------------------------------------------------------------
def load_bundle(
    path: str | os.PathLike[str], extract_to: str | os.PathLike[str] | None = None
) -> Bundle:
    """Verify and load the bundle at ``path`` (a directory or a ``.tar.gz``).

    A tarball is extracted into ``extract_to`` (created; it must be empty), or a new temporary
    directory that the caller may remove; ``extract_to`` is not used for a directory.
    """
    p = Path(path)
    if p.is_dir():
        prefix = f"{p}/"
        manifest = _verify_dir(p, prefix)
        return _load_root(p, prefix, manifest)
    _require_tarball(p)
    if extract_to is None:
        dest = Path(tempfile.mkdtemp(prefix="twopoint-bundle-"))
    else:
        dest = Path(extract_to)
        if dest.exists() and (not dest.is_dir() or any(dest.iterdir())):
            raise TwopointError(f"{dest}: extract_to must be an empty or new directory")
        dest.mkdir(parents=True, exist_ok=True)
    try:
        root, prefix = _safe_extract(p, dest)
        manifest = _verify_dir(root, prefix)
        return _load_root(root, prefix, manifest)
    except BaseException:
        for child in list(dest.iterdir()) if dest.is_dir() else []:
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child, ignore_errors=True)
            else:
                child.unlink(missing_ok=True)
        if extract_to is None:
            shutil.rmtree(dest, ignore_errors=True)
        raise


def _load_root(root: Path, prefix: str, manifest: Manifest) -> Bundle:
    has_detector = DETECTOR in manifest.files
    vehicle = load_vehicle_yaml(root / VEHICLE, f"{prefix}{VEHICLE}")
    _check_mode(vehicle, has_detector, f"{prefix}{VEHICLE}")
    validate_vehicle(vehicle, f"{prefix}{VEHICLE}: ")
    return Bundle(
        root=root,
        manifest=manifest.to_dict(),
        lanecost_onnx=root / LANECOST,
        detector_onnx=root / DETECTOR if has_detector else None,
        vehicle=vehicle,
        camera=_load_camera(root / CAMERA, f"{prefix}{CAMERA}"),
        net_camera=_load_net_camera(root, prefix, manifest),
    )


def load_vehicle_yaml(path: str | os.PathLike[str], where: str | None = None) -> VehicleConfig:
    """A ``vehicle.yaml`` merged onto the VehicleConfig schema; TwopointError naming the key."""
    p = Path(path)
    where = where or str(p)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise TwopointError(f"{where}: not valid YAML ({_first_line(exc)})") from None
    if not isinstance(data, dict):
        raise TwopointError(f"{where}: expected a mapping of VehicleConfig keys")
    _drop_retired(data, where)
    try:
        merged = OmegaConf.merge(OmegaConf.structured(VehicleConfig), OmegaConf.create(data))
        vehicle = OmegaConf.to_object(merged)
    except OmegaConfBaseException as exc:
        raise TwopointError(f"{where}: {_omegaconf_line(exc)}") from None
    assert isinstance(vehicle, VehicleConfig)
    return vehicle


# keys an earlier release wrote into vehicle.yaml whose setting no longer exists, and why
RETIRED_KEYS = {
    ("runtime", "features", "lead"): (
        ("sigma_u_px", "sigma_v_px", "gate_chi2"),
        "the earlier lead tracker's (one pixel's ray to the ground); the box model's defaults are used",
    ),
    ("runtime", "features", "lane"): (
        ("extrapolation_rad",),
        "the earlier lane tracker's (offsets at fixed forward distances); the arc-length track's "
        "defaults are used",
    ),
}


def _drop_retired(data: dict[str, Any], where: str) -> None:
    """Remove :data:`RETIRED_KEYS` from a loaded vehicle.yaml, saying so in one line on stderr."""
    for path, (keys, why) in RETIRED_KEYS.items():
        node: Any = data
        for part in path:
            node = node.get(part) if isinstance(node, dict) else None
        if not isinstance(node, dict):
            continue
        found = [k for k in keys if k in node]
        for k in found:
            del node[k]
        if found:
            names = ", ".join(".".join((*path, k)) for k in found)
            print(f"{where}: {names} ignored: {why}", file=sys.stderr)


def _load_camera(path: Path, where: str) -> CameraModel:
    """The CameraModel of ``camera.yaml``; messages name ``where`` rather than a temporary path."""
    try:
        return load_intrinsics(path, load_extrinsics(path))
    except TwopointError as exc:
        raise TwopointError(str(exc).replace(str(path), where)) from None


def _load_net_camera(root: Path, prefix: str, manifest: Manifest) -> CameraModel | None:
    """``net_camera.yaml``'s CameraModel, None when the bundle has none."""
    if NET_CAMERA not in manifest.files:
        return None
    return _load_camera(root / NET_CAMERA, f"{prefix}{NET_CAMERA}")


# ----- messages ------------------------------------------------------------------------------------
def _omegaconf_line(exc: OmegaConfBaseException) -> str:
    key = getattr(exc, "full_key", None) or ""
    text = str(getattr(exc, "msg", None) or exc).strip()
    first = text.splitlines()[0].strip() if text else type(exc).__name__
    if isinstance(exc, (ConfigKeyError, ConfigAttributeError)) and key:
        return f"unknown key {key}"
    return f"{key}: {first}" if key else first


def _first_line(exc: BaseException) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[0] if lines else type(exc).__name__
