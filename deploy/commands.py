"""The deploy commands: ``twopoint bundle build`` and ``twopoint bundle verify``."""

from __future__ import annotations

from dataclasses import dataclass, field

from twopoint.app import hydra_command
from twopoint.autorally import TOPIC_CAMERA_INFO
from twopoint.camera import CameraModel, camera_from_bag, load_extrinsics, load_intrinsics
from twopoint.control.vehicle_model import load_vehicle_overrides
from twopoint.deploy.bundle import Manifest, build_bundle, tarball_path, verify_bundle
from twopoint.deploy.config import MODES, VehicleConfig
from twopoint.errors import TwopointError


@dataclass
class BundleBuildConfig:
    """``twopoint bundle build``: the networks, the vehicle config and the camera as a bundle."""

    lanecost: str = "???"  # the lane-cost network (.onnx)
    detector: str = ""  # the leading-car detector (.onnx); runtime mode=follow needs it
    camera_info: str = ""  # intrinsics: a ROS camera_info YAML ...
    bag: str = ""  # ... or the first CameraInfo of a bag on camera_topic
    camera_topic: str = TOPIC_CAMERA_INFO
    extrinsics: str = ""  # "": the packaged configs/camera/autorally.yaml
    # the camera the networks were trained on: nominal (the AutoRally calibration and mount at
    # the camera's size, what twopoint corpus records) | self (this camera) | a camera YAML (ROS
    # camera_info + translation_m/rpy_deg, as a bundle's camera.yaml); where it is not this
    # camera, the runtime warps each frame into it (net_camera.yaml, twopoint.rectify)
    trained_on: str = "nominal"
    # the car's calibrated vehicle model (twopoint calibrate vehicle): its keys replace
    # vehicle.car.vehicle.*; "": the nominal model (and any vehicle.car.vehicle.* given)
    vehicle_file: str = ""
    mode: str = "lanecost"  # -> vehicle.runtime.mode (configs/bundle_build.yaml)
    speed: float = 4.0  # -> vehicle.runtime.speed_mps and vehicle.car.speed_pid.target_mps
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    out: str = "???"  # the bundle directory
    name: str = ""  # "": the name of out
    version: str = "1"
    tar: bool = False  # also write <out>.tar.gz
    force: bool = False  # replace an existing bundle (once the new one is complete)


@dataclass
class BundleVerifyConfig:
    """``twopoint bundle verify``: check every file of a bundle against its manifest."""

    path: str = "???"  # a bundle directory or .tar.gz


def _camera(cfg: BundleBuildConfig) -> CameraModel:
    if bool(cfg.camera_info) == bool(cfg.bag):
        raise TwopointError(
            "give the camera intrinsics as camera_info=<ROS YAML> or bag=<bag>, exactly one"
        )
    extrinsics = cfg.extrinsics or None
    if cfg.bag:
        return camera_from_bag(cfg.bag, extrinsics, topic=cfg.camera_topic)
    return load_intrinsics(cfg.camera_info, load_extrinsics(extrinsics))


def _net_camera(cfg: BundleBuildConfig, camera: CameraModel) -> CameraModel:
    """The camera the bundle's networks were trained on (``trained_on=``)."""
    if cfg.trained_on == "self":
        return camera
    if cfg.trained_on == "nominal":
        return CameraModel.autorally(camera.width, camera.height)
    net = load_intrinsics(cfg.trained_on, load_extrinsics(cfg.trained_on))
    if (net.width, net.height) != (camera.width, camera.height):
        raise TwopointError(
            f"trained_on={cfg.trained_on}: {net.width}x{net.height}, the car's camera is "
            f"{camera.width}x{camera.height}"
        )
    return net


def _files_table(manifest: Manifest) -> list[str]:
    width = max(len(n) for n in manifest.files)
    return [
        f"  {n:<{width}}  {e.size:>10} bytes  sha256 {e.sha256}"
        for n, e in sorted(manifest.files.items())
    ]


@hydra_command("bundle_build", BundleBuildConfig)
def bundle_build_main(cfg: BundleBuildConfig) -> None:
    """Build the bundle directory (and tarball); print what it holds."""
    if cfg.vehicle.runtime.mode not in MODES:
        raise TwopointError(f"mode={cfg.vehicle.runtime.mode}: choose one of {', '.join(MODES)}")
    if cfg.vehicle.runtime.mode == "follow" and not cfg.detector:
        raise TwopointError("mode=follow needs the detector: detector=<onnx>")
    if cfg.vehicle_file:
        cfg.vehicle.car.vehicle = load_vehicle_overrides(cfg.vehicle_file, cfg.vehicle.car.vehicle)
    camera = _camera(cfg)
    out = build_bundle(
        cfg.out,
        cfg.lanecost,
        cfg.detector or None,
        cfg.vehicle,
        camera,
        net_camera=_net_camera(cfg, camera),
        tar=cfg.tar,
        force=cfg.force,
        name=cfg.name or None,
        version=cfg.version,
    )
    manifest = verify_bundle(out, contents=False)  # build_bundle checked the contents
    print(f"{out}: bundle {manifest.name} {manifest.version}, mode {cfg.vehicle.runtime.mode}")
    print("\n".join(_files_table(manifest)))
    if cfg.tar:
        print(tarball_path(out))


@hydra_command("bundle_verify", BundleVerifyConfig)
def bundle_verify_main(cfg: BundleVerifyConfig) -> None:
    """Verify a bundle; print its files and OK (exit 2 with one line if anything is wrong)."""
    m = verify_bundle(cfg.path)
    print(
        f"{cfg.path}: bundle {m.name} {m.version} (format {m.format_version}, "
        f"twopoint {m.twopoint_version}, commit {m.git_commit[:12]}, created {m.created})"
    )
    print("\n".join(_files_table(m)))
    print("OK")
