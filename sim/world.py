"""The simulated world: everything physical about a run, as one config (``world=ideal|field``).

``ideal`` is the trunk's world: flat ground, constant friction, white sensor noise, an exactly
known 5 ms actuation delay, a survey lap on the true centerline. ``field`` names the sim-to-real
gap and puts a figure on each part of it (configs/world/field.yaml): terrain, dirt patches,
correlated RTK with float episodes and latency, IMU and wheel-encoder errors, steering trim,
deadband, backlash and an actuation delay drawn per run, late and imperfect camera frames, and a
person's survey lap and start. Every effect is seeded: a run's seed draws its own car.

``SimulateConfig`` and ``DriveConfig`` both extend :class:`WorldConfig`, so the group's files
(``# @package _global_``) set the same keys in both: ``twopoint simulate world=field``,
``twopoint drive world=ideal actuation.extra_delay_s=0.05``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from twopoint.sim.drivers import DriverConfig
from twopoint.sim.sensors import (
    CameraConfig,
    GpsSimConfig,
    ImuSimConfig,
    SensorConfig,
    WheelSimConfig,
)
from twopoint.sim.vehicle import VehicleParams


@dataclass
class RatesConfig:
    chassis_state_hz: float = 50.0
    ground_truth_hz: float = 200.0


@dataclass
class TerrainConfig:
    """A smooth seeded height field over the track (0: flat ground), and the body's suspension
    over it: natural frequency per mode (heave, roll, pitch) and damping ratio of a
    mass-spring-damper between the body and the tyres' contact plane (sim/terrain.py
    ``Suspension``); frequencies 0: the body follows the contact plane rigidly."""

    undulation_m: float = 0.0  # std of the long-wave height (several cm over metres in the field)
    undulation_wavelength_m: float = 8.0
    bump_m: float = 0.0  # amplitude of ruts and bumps (1-3 cm in the field)
    bump_wavelength_m: float = 0.8
    suspension_heave_hz: float = 0.0  # all three > 0 (about 3 Hz for a 1/5-scale car) or all 0
    suspension_roll_hz: float = 0.0
    suspension_pitch_hz: float = 0.0
    suspension_damping: float = 0.6  # damping ratio zeta of each mode


@dataclass
class SurfaceConfig:
    """Friction along the track: dirt patches multiply the tyres' mu (0: constant)."""

    friction_variation: float = 0.0  # relative std of mu between patches
    patch_length_m: float = 6.0


@dataclass
class ActuationConfig:
    """What happens between a command and the wheels (none of it known to the car-side stack).

    Drawn per run (uniform in [lo, hi] or normal with the sigma): the delay from the command's
    issue to the chassis, the steering trim, the servo's time constant (a factor on
    ``vehicle.servo_tau_s``). Fixed: the servo's deadband and the linkage's backlash.
    """

    delay_s: list[float] = field(default_factory=lambda: [0.005, 0.005])  # [lo, hi]
    extra_delay_s: float = 0.0  # added to the drawn delay (unmodelled-delay studies)
    trim_sigma_deg: float = 0.0  # steering offset, wheel angle
    deadband_deg: float = 0.0  # command changes below this (wheel angle) do not move the servo
    backlash_deg: float = 0.0  # play between servo and wheels (wheel angle)
    servo_tau_scale: list[float] = field(default_factory=lambda: [1.0, 1.0])  # [lo, hi]


@dataclass
class PeopleConfig:
    """The people in the loop: who drives the survey lap and where the car is put down."""

    survey_lateral_sigma_m: float = 0.0  # a person's wander about the centerline on the survey lap
    survey_wander_tau_s: float = 3.0
    start_lateral_sigma_m: float = 0.0  # where a person puts the car: off the line ...
    start_heading_sigma_deg: float = 0.0  # ... and off the heading


@dataclass
class CarDrawConfig:
    """Ranges of a drawn car (uniform in [lo, hi] for factors, in [-x, +x] for offsets).

    Chassis: cornering stiffness per axle (a factor on the tyres' B: slope at zero slip, same
    peak), mass, yaw inertia, the CG's shift along the wheelbase (forward positive, m), the
    steering gain (servo to wheel angle). Camera: mount roll, pitch, yaw (deg) and translation
    (m, per axis) about the nominal mount, focal length (relative, fx and fy each), principal
    point (px, each), radial distortion k1 and k2 = ``k2_over_fold`` x 9 k1^2 / 20 (the smallest
    k2 that keeps r (1 + k1 r^2 + k2 r^4) increasing at every radius: a lens does not fold).
    """

    cornering_scale: list[float] = field(default_factory=lambda: [1.0, 1.0])
    mass_scale: list[float] = field(default_factory=lambda: [1.0, 1.0])
    yaw_inertia_scale: list[float] = field(default_factory=lambda: [1.0, 1.0])
    cg_shift_m: float = 0.0
    steering_gain: list[float] = field(default_factory=lambda: [1.0, 1.0])
    mount_rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    mount_translation_m: float = 0.0
    focal_rel: float = 0.0
    principal_point_px: float = 0.0
    k1: list[float] = field(default_factory=lambda: [0.0, 0.0])
    k2_over_fold: list[float] = field(default_factory=lambda: [1.0, 1.0])


@dataclass
class WorldConfig:
    """The physical world of a run: the true car, its sensors, the ground, the people."""

    world_name: str = "ideal"
    # which physical car (sim/car_identity.py): "nominal" is the AutoRally of the figures; a number
    # draws one car and its camera from car_draw's ranges, the same in every run that names it
    car_id: str = "nominal"
    car_draw: CarDrawConfig = field(default_factory=CarDrawConfig)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    imu: ImuSimConfig = field(default_factory=ImuSimConfig)
    gps: GpsSimConfig = field(default_factory=GpsSimConfig)
    wheels: WheelSimConfig = field(default_factory=WheelSimConfig)
    rates: RatesConfig = field(default_factory=RatesConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    driver: DriverConfig = field(default_factory=DriverConfig)
    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    surface: SurfaceConfig = field(default_factory=SurfaceConfig)
    actuation: ActuationConfig = field(default_factory=ActuationConfig)
    people: PeopleConfig = field(default_factory=PeopleConfig)


def sensor_config(cfg: WorldConfig) -> SensorConfig:
    """The rates and noise of all sensors of a car in world ``cfg``."""
    return SensorConfig(
        imu=cfg.imu,
        gps=cfg.gps,
        wheels=cfg.wheels,
        chassis_state_hz=cfg.rates.chassis_state_hz,
        ground_truth_hz=cfg.rates.ground_truth_hz,
        camera_hz=cfg.camera.rate_hz,
    )
