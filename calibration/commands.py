"""``twopoint calibrate vehicle bag=<human-driven run> out=<vehicle.yaml>``."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from twopoint.app import hydra_command
from twopoint.atomic import atomic_paths
from twopoint.calibration.vehicle import (
    FitConfig,
    VehicleCalibrationConfig,
    calibrate_vehicle,
    figures,
    overrides_yaml,
    plot,
    read_drive_log,
)
from twopoint.control.vehicle_model import VehicleModelConfig
from twopoint.errors import TwopointError


@dataclass
class CalibrateVehicleConfig:
    """Steering offset and gain, understeer gradient, actuation delay and servo lag of the car
    that drove ``bag`` (a human-driven run with turns at varied speeds, camera not needed).

    ``out``: the vehicle overrides (YAML, ``VehicleModelConfig`` keys) for ``vehicle=<yaml>``; the
    fit's figures go to ``<out stem>.json`` and its plot to ``<out stem>.png`` beside it.
    ``vehicle``: the car-side model the fit starts from (wheelbase, full lock, front stiffness).
    """

    bag: str = "???"
    out: str = "???"
    overwrite: bool = False
    vehicle: VehicleModelConfig = field(default_factory=VehicleModelConfig)
    calibration: VehicleCalibrationConfig = field(default_factory=VehicleCalibrationConfig)
    fit: FitConfig = field(default_factory=FitConfig)


def output_paths(out: str) -> tuple[Path, Path, Path]:
    """The overrides YAML, the figures' JSON and the plot's PNG of ``out``."""
    p = Path(out)
    return p, p.with_suffix(".json"), p.with_suffix(".png")


@hydra_command("calibrate_vehicle", CalibrateVehicleConfig)
def calibrate_vehicle_main(cfg: CalibrateVehicleConfig) -> None:
    """Steering offset and gain, understeer gradient, actuation delay and servo lag of the car that
    drove ``bag=`` (a human-driven run at varied speeds): ``out=<vehicle.yaml>`` (the car-side
    overrides), ``.json`` (the fit's figures) and ``.png`` beside it, written together or not at all."""
    if cfg.bag in ("", "???"):
        raise TwopointError("bag=<a human-driven run> is required")
    if cfg.out in ("", "???"):
        raise TwopointError("out=<vehicle.yaml> is required")
    yml, js, png = output_paths(cfg.out)
    if yml.suffix not in (".yaml", ".yml"):
        raise TwopointError(f"out={cfg.out}: the overrides file must be named *.yaml")
    for p in (yml, js, png):
        if p.exists() and not cfg.overwrite:
            raise TwopointError(f"{p}: exists; pass overwrite=true or choose another out=")
    log = read_drive_log(cfg.bag, cfg.calibration.gravity_lowpass_s)
    cal = calibrate_vehicle(log, cfg.vehicle, cfg.calibration, cfg.fit, name=cfg.bag)
    with atomic_paths([yml, js, png]) as (t_yml, t_js, t_png):
        t_yml.write_text(overrides_yaml(cal, cfg.bag))
        t_js.write_text(json.dumps(figures(cal), indent=2) + "\n")
        plot(cal, t_png)
    f, d = cal.steady, cal.dynamics
    print(
        f"steering offset {f.offset_rad * 1e3:+.2f} +- {f.offset_se_rad * 1e3:.2f} mrad, "
        f"gain {f.gain:.4f} +- {f.gain_se:.4f}, understeer {f.k_us * 1e3:.3f} +- "
        f"{f.k_us_se * 1e3:.3f} mrad/(m/s^2), delay {d.delay_s * 1e3:.0f} ms, servo lag "
        f"{d.tau_s * 1e3:.0f} ms ({len(cal.segments)} steady segments) -> {yml}"
    )
