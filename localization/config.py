"""Dataclass schemas of the localization commands (Hydra validates every override against them).

Frames: base_link x forward, y left, z up; world is local ENU. Extrinsics are base_link -> sensor:
``base_p_*_m`` translations in base_link (m), ``base_rpy_imu_rad`` fixed-axis roll, pitch, yaw (rad)
of the IMU axes in base_link (``R = Rz(yaw) Ry(pitch) Rx(roll)``, as tf2's yaw pitch roll).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from twopoint import autorally as ar
from twopoint.autorally import CCRF_ORIGIN_LLA


@dataclass
class TopicsConfig:
    """Topic names and the wheel-speed message kind.

    ``gps=null`` runs without GPS (dead reckoning; output frame: origin at the first pose, see
    :mod:`twopoint.localization.online`). ``odometry``, when set, is a nav_msgs/Odometry topic
    whose body twist (``twist.twist.linear.x``, base_link m/s) replaces ``wheel``/``wheel_kind``.
    An empty name is refused; a topic of the wrong message type is refused.
    """

    imu: str = ar.TOPIC_IMU
    gps: str | None = ar.TOPIC_GPS
    wheel: str = ar.TOPIC_WHEELS
    wheel_kind: str = "wheelSpeeds"  # "wheelSpeeds" (autorally_msgs) | "odometry" (nav_msgs twist)
    odometry: str | None = None
    ground_truth: str = ar.TOPIC_GROUND_TRUTH


@dataclass
class ImuConfig:
    """IMU extrinsic and continuous-time noise densities (sigma per sqrt(Hz))."""

    base_p_imu_m: list[float] = field(default_factory=lambda: list(ar.IMU_MOUNT_M))
    # null: not given; estimated from the bag (roll, pitch from gravity at rest, yaw about the
    # vertical from motion: twopoint.localization.mounting) and reported in the JSON
    base_rpy_imu_rad: list[float] | None = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # subtract the Euler acceleration dw/dt x base_p_imu from each accelerometer sample (dw/dt
    # from the gyro's change over the sample). GTSAM's body_P_sensor takes out only the
    # centripetal term; the Euler one left in biased the field world's batch yaw by +0.1-0.4 deg
    # and its pitch by +0.1-0.2 deg (docs/localization.md, "The IMU's lever arm"); false: as
    # before 2026-12-25
    euler_lever_correction: bool = True
    gravity_mps2: float = 9.80665
    gyro_scale: float = 1.0  # readings are multiplied by these (scale-factor calibration)
    accel_scale: float = 1.0
    accel_sigma: float = 0.003  # m/s^2/sqrt(Hz)
    gyro_sigma: float = 0.0004  # rad/s/sqrt(Hz)
    # per-axis densities (IMU axes x, y, z); null: the scalar above on every axis. The noise floor
    # (noise_floor_from_data) fills these in, axis by axis
    accel_sigma_axes: list[float] | None = None
    gyro_sigma_axes: list[float] | None = None
    accel_bias_rw: float = 0.0002  # m/s^3/sqrt(Hz)
    gyro_bias_rw: float = 0.00004  # rad/s^2/sqrt(Hz)
    integration_sigma: float = 1e-4
    accel_bias_prior_sigma: float = 0.05  # m/s^2
    # rad/s: a factory-calibrated 3DM-GX4-25's stated initial bias is about 0.08 deg/s. Without GPS
    # and without a rest the yaw-rate bias is seen only through the lateral accelerometer (a
    # bias b reads as b * speed of lateral acceleration), where slip and roll errors look alike; a
    # looser prior (0.005) let them steer the heading to 3.5 deg off in 30 s where the plain gyro
    # drifted 1.9 (docs/localization.md, "The no-slip point moves with speed")
    gyro_bias_prior_sigma: float = 0.0015
    # the IMU's own attitude estimate (sensor_msgs/Imu.orientation: world_R_imu, valid when
    # orientation_covariance[0] >= 0) as a factor on every state, through base_rpy_imu_rad: yaw with
    # orientation_yaw_sigma_rad, roll and pitch (the gravity direction in base_link, rad) with
    # orientation_tilt_sigma_rad (<= 0: tilt from the accelerometers alone). Without GPS the output
    # axes are then those of the IMU's reference; with GPS that reference is taken to be ENU.
    use_orientation: bool = False
    orientation_yaw_sigma_rad: float = 0.5
    orientation_tilt_sigma_rad: float = 0.0
    # sensor_msgs/Imu covariances (per-sample variances; used when not all 0 and not -1) replace
    # accel_sigma and gyro_sigma (as densities: sigma / sqrt(rate)) and orientation_yaw_sigma_rad
    use_covariance: bool = False
    # floor the accel and gyro densities at the white noise measured on the bag (robust std of
    # successive differences / sqrt(2)), axis by axis: an IMU noisier than stated is then not
    # trusted beyond what it delivers. null (the default): only without GPS. Measured on
    # field-world bags (docs/localization.md): a car's accelerometer vibrates with speed and
    # terrain (0.009 / 0.015 / 0.04 m/s^2/sqrt(Hz) on x / y / z where the figure above is
    # 0.003); trusted at 0.003 it pulled the gyro bias to 0.004 rad/s without GPS. With GPS the
    # floor is mixed: autolabel rows within 1 px 100 % on seeds 4 and 8 (99.97, 98.87 without)
    # but 86.31 % on seed 6 (99.97), whose RTK float episode then leaves yaw to the fixes
    noise_floor_from_data: bool | None = None
    # a state at rest (odometry reading 0, or < 0.02 m/s over the trailing second; gyro quiet;
    # the next state at rest too: online.OnlineEstimator._zero_rate) gets two factors: gyro bias =
    # the interval's mean gyro (what keeps the heading still at rest without GPS), velocity 0
    zero_rate_update: bool = True


@dataclass
class GpsConfig:
    """GPS antenna lever arm, noise, robustness and gating."""

    base_p_antenna_m: list[float] = field(default_factory=lambda: list(ar.GPS_MOUNT_M))
    sigma_m: float = 0.02  # horizontal, per axis
    vertical_sigma_m: float = 0.04
    use_covariance: bool = True  # take sigma from NavSatFix position_covariance when it has one (RTK float: decimetres)
    # floor on the vertical sigma (m): SBAS altitude wanders by tens of metres over minutes
    vertical_sigma_min_m: float = 0.0
    # factor sigma = fix sigma * sigma_scale: fixes whose errors are correlated over tau seconds at
    # rate f carry about 1 / (tau f) independent samples each, so scale by sqrt(tau f); gates unchanged
    sigma_scale: float = 1.0
    # a fix that is not RTK fixed (NavSatStatus < 2: float, SBAS, single point) counts its reported
    # sigma times this: an RTK float error is one offset wandering over the episode, not white.
    # Measured on field drives (online pose through a 8-15 s float episode): x1 follows the float
    # offset (0.63 m max), x10 leaves it to dead reckoning, which is good late in a run (0.18 m)
    # and bad early, before the biases have settled (1.2 m); x3 is the compromise (0.43 / 0.36 m).
    # The fix is a wheel-scale and a GPS-bias state (not built).
    float_sigma_scale: float = 3.0
    huber_k: float = 3.0  # robust kernel threshold in sigmas (0 = plain Gaussian)
    gate_m: float = 0.5  # reject a fix this far (horizontal) from the prediction ...
    gate_sigmas: float = 6.0  # ... or this many of its sigmas, whichever is larger
    gate_growth_mps: float = 0.1  # the gate widens by this per second since the last accepted fix
    reacquire_s: float = 3.0  # after rejecting every fix for this long, accept again
    init_distance_m: float = 1.0  # travel (GPS) before the heading is fitted and states start
    init_yaw_sigma_rad: float = 0.1
    outage_s: float = 1.0  # a gap between used fixes longer than this is reported as an outage


def _shift_of_vehicle_model() -> float:
    """The no-slip point's shift per speed squared implied by the car-side vehicle model."""
    from twopoint.control.vehicle_model import VehicleModelConfig

    return 1.0 / (ar.GRAVITY_MPS2 * VehicleModelConfig().cornering_stiffness_rear_per_load)


@dataclass
class WheelConfig:
    """Wheel speeds as a body-frame velocity measurement of base_link."""

    wheels: list[str] = field(default_factory=lambda: ["lbSpeed", "rbSpeed"])  # wheelSpeeds fields
    contact_p_m: list[float] = field(
        default_factory=lambda: [-ar.LR_M, 0.0, 0.0]
    )  # no-side-slip point at walking pace (the kinematic one: the rear axle)
    # at speed the rear tyres run at a slip angle and the point moves forward by this times the
    # speed squared (m per (m/s)^2): in the linear single-track model m lf / (L C_rear), which is
    # 1 / (g c_rear) with c_rear the rear cornering stiffness per unit axle load of the car-side
    # vehicle model (control/vehicle_model.py, its one source): localization/contact.py
    contact_shift_s2pm: float = field(default_factory=_shift_of_vehicle_model)
    scale: float = 1.0
    sigma_forward_mps: float = 0.05
    sigma_lateral_mps: float = 0.1  # of base_link at its no-slip point: see contact.py
    sigma_vertical_mps: float = 0.05
    # an Odometry's twist covariance (when not all 0) replaces the three sigmas above and, when
    # its yaw-rate variance is set, turns on yaw_rate_sigma_rps with it; axes whose variance is
    # >= 1e3 (the "unknown" convention) keep the config's sigma
    use_covariance: bool = False
    max_gap_s: float = 0.3  # no factor for a state farther than this from any wheel sample
    # > 0: an Odometry source's twist.angular.z (base_link yaw rate, rad/s) measures the gyro bias
    # on every state: the state interval's mean gyro minus the bias against the odometry's mean rate
    # around the state, Huber at 3 sigma. Without GPS or an absolute yaw this is what keeps the
    # gyro bias from trading against a lateral accelerometer bias (b_lat = bias_z * speed). 0: off
    yaw_rate_sigma_rps: float = 0.0
    # replace that sigma by the odometry's yaw-rate noise measured on the bag against the gyro
    # (robust std of successive differences of gyro - odometry rate, over sqrt 2): a controller's
    # fixed covariance can say 0.17 rad/s where its rate scatters by 0.02, and the accelerometers
    # then steer the gyro bias (docs/localization.md)
    yaw_rate_sigma_from_data: bool = False
    # a bag without wheel speeds is refused unless this is true; then the estimator runs on IMU + GPS
    # alone: yaw at the start from the GPS course (of contact_p_m), then the constraint below
    optional: bool = False
    # without wheel speeds: the car-like robot's non-holonomic pseudo-measurement, zero lateral and
    # vertical velocity (m/s, base_link axes) of the point nhc_p_m (base_link, m) on every state,
    # with no information on the forward speed; nhc_sigma_lateral_mps <= 0 turns it off, a vertical
    # sigma <= 0 leaves the vertical free. The point is where the tyres' side slip averages out at
    # driving speed: on the simulated car base_link (lateral speed 0.02-0.03 m/s RMS above 3 m/s,
    # 0.10-0.14 at the rear axle, which is the no-slip point only below ~2 m/s); there the
    # constraint at the rear axle biased the heading by 0.6 deg; at base_link, sigma 0.05, 0.1, 0.2
    # gave a batch heading RMSE of 0.14, 0.12, 0.14 deg (mean of six seeds), online 0.75, 0.68, 0.64
    nhc_p_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    nhc_sigma_lateral_mps: float = 0.1
    nhc_sigma_vertical_mps: float = 0.1


@dataclass
class SensorsConfig:
    """Everything that differs between robots (a file of the ``localize`` config group)."""

    name: str = "autorally"
    topics: TopicsConfig = field(default_factory=TopicsConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)
    wheel: WheelConfig = field(default_factory=WheelConfig)
    enu_origin: str = "ccrf"  # "ccrf" | "first_fix" | "lla" (then enu_origin_lla)
    enu_origin_lla: list[float] = field(default_factory=lambda: list(CCRF_ORIGIN_LLA))


@dataclass
class EstimatorConfig:
    """Graph layout and solver settings shared by batch and online."""

    rate_hz: float = 10.0
    init_velocity_sigma_mps: float = 0.5
    init_attitude_sigma_rad: float = 0.05
    lm_max_iterations: int = 50
    lag_s: float = 3.0  # online fixed-lag window (s)
    isam_relinearize_threshold: float = 0.01
    isam_relinearize_skip: int = 1
    isam_factorization: str = "QR"  # QR copes with the stiff bias random walk; CHOLESKY is faster
    progress: bool = True


@dataclass
class LocalizeConfig:
    """``twopoint localize bag=<in.bag> out=<stem> mode=<batch|online>``."""

    bag: str = "???"
    out: str = "???"
    mode: str = "batch"  # batch | online | dead_reckoning
    withhold_gps_after_s: float = -1.0  # >= 0: drop fixes later than this (s from bag start)
    overwrite: bool = True
    sensors: SensorsConfig = field(default_factory=SensorsConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)


@dataclass
class EvaluateConfig:
    """``twopoint localize evaluate est=<stem>.tum gt=<bag or tum>``."""

    est: str = "???"
    gt: str = "???"
    gt_topic: str = ar.TOPIC_GROUND_TRUTH
    max_diff_s: float = 0.01
    align: bool = False  # SE(3) Umeyama alignment before the errors (evo -a); off: same ENU frame
    json_out: str = ""  # default <est stem>_eval.json
    t_from_s: float = -1.0  # evaluate only stamps in [t_from, t_to] (s since the first gt stamp)
    t_to_s: float = -1.0
    # fail (after printing and writing the figures) when the associated pairs span less than this
    # fraction of the ground truth's time span (of the window when t_from_s/t_to_s are set)
    min_coverage: float = 0.5


@dataclass
class SurveyConfig:
    """``twopoint survey bag=<survey.bag> out=<centerline.csv>``."""

    bag: str = "???"
    out: str = "???"
    track_from: str = "base_link"  # "base_link" | "antenna"
    laps: int = 0  # laps averaged: 0 = every complete lap in the bag, n = the first n
    width_m: float = 3.0
    spacing_m: float = 0.1
    smooth_window_m: float = 1.0
    sensors: SensorsConfig = field(default_factory=SensorsConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
