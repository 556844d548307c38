"""AutoRally facts in one place: dimensions, sensor mounts, topic names, frames, the GPS origin.

Frames: base_link x forward, y left, z up, horizontally at the centre of gravity and vertically at
wheel-axle height (``AXLE_HEIGHT_M`` above flat ground). Mounts are base_link -> sensor
translations in metres (no rotation unless stated). The numbers are the published AutoRally
figures (docs/interfaces.md); the simulator builds its car from them and the car-side stack takes
them as the defaults of its own configs, so a change here is a change of the car, not of one module.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# ----- chassis -------------------------------------------------------------------------------------
AXLE_HEIGHT_M = 0.095  # wheel radius: base_link sits at axle height above the ground
LF_M = 0.34  # CoG (base_link) to front axle
LR_M = 0.23  # CoG (base_link) to rear axle
WHEELBASE_M = LF_M + LR_M  # 0.57 m
TRACK_WIDTH_M = 0.44  # wheel track (estimate; the body is 0.6 m wide)
MAX_STEER_DEG = 21.0  # front-wheel angle at steering command +-1
SERVO_RATE_RPS = 8.0  # wheel-angle rate the steering servo reaches
SERVO_TAU_S = 0.04  # first-order lag of the steering servo
MASS_KG = 22.0

# The body's bounding box in its own base_link: 1.0 x 0.6 x 0.4 m, sitting on the ground, front
# axle 0.34 m ahead of base_link and rear axle 0.23 m behind it.
BODY_LENGTH_M = 1.0
BODY_WIDTH_M = 0.6
BODY_HEIGHT_M = 0.4
BODY_BOX_MIN_BASE_M = np.array([-0.445, -0.30, -AXLE_HEIGHT_M])
BODY_BOX_MAX_BASE_M = np.array([0.555, 0.30, BODY_HEIGHT_M - AXLE_HEIGHT_M])


def box_corners(
    lo: np.ndarray | tuple[float, ...], hi: np.ndarray | tuple[float, ...]
) -> np.ndarray:
    """The 8 corners (8, 3) of an axis-aligned box; corner i has bits x=i>>2, y=(i>>1)&1, z=i&1."""
    return np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])],
        dtype=float,
    )


def car_box_corners_base() -> np.ndarray:
    """The 8 corners (8, 3) of the car's 1.0 x 0.6 x 0.4 m bounding box in its base_link (m)."""
    return box_corners(BODY_BOX_MIN_BASE_M, BODY_BOX_MAX_BASE_M)


# ----- sensor mounts (base_link -> sensor, m) ------------------------------------------------------
IMU_MOUNT_M = (-0.039, 0.0, 0.086)  # axes = base_link axes
GPS_MOUNT_M = (-0.36, 0.0, 0.136)  # antenna phase centre
CAMERA_MOUNT_M = (0.127, 0.0, 0.216)  # left camera's optical centre
CAMERA_PITCH_DEG = 8.0  # downward pitch of the optical axis
# left camera intrinsics at full resolution (pixels, no distortion)
CAMERA_CALIBRATION = {
    "width": 1280,
    "height": 1024,
    "fx": 817.5,
    "fy": 821.1,
    "cx": 621.3,
    "cy": 532.6,
}

# ----- frames and topics ---------------------------------------------------------------------------
FRAME_BASE = "base_link"
FRAME_ODOM = "odom"
FRAME_IMU = "imu_link"
FRAME_GPS = "gps"
FRAME_CAMERA = "left_camera"

TOPIC_IMU = "/imu/imu"
TOPIC_GPS = "/gpsRoverStatus"
TOPIC_WHEELS = "/wheelSpeeds"
TOPIC_CHASSIS_STATE = "/chassisState"
TOPIC_GROUND_TRUTH = "/ground_truth/state"  # simulator only: never on the car
TOPIC_POSE_ESTIMATE = "/pose_estimate"
TOPIC_IMAGE_COMPRESSED = "/left_camera/image_color/compressed"
TOPIC_IMAGE_RAW = "/left_camera/image_color"
TOPIC_CAMERA_INFO = "/left_camera/camera_info"


def command_topic(sender: str) -> str:
    """The chassis command topic of a commander: ``/<sender>/chassisCommand``."""
    return f"/{sender}/chassisCommand"


# ----- world ---------------------------------------------------------------------------------------
# Georgia Tech's Autonomous Racing Facility (CCRF): the ENU origin of the track frame.
CCRF_ORIGIN_LLA = (33.9111190465, -84.529998023, 297.544)  # lat deg, lon deg, ellipsoid height m
GRAVITY_MPS2 = 9.80665


@dataclass
class ChassisCommand:
    """One AutoRally chassis command (autorally_msgs/chassisCommand).

    ``steering`` in [-1, 1], +1 turns RIGHT (wheel angle ``-steering * MAX_STEER_DEG``);
    ``throttle`` in [-1, 1] (negative brakes); ``front_brake`` in [0, 1]; ``sender`` names the topic
    ``/<sender>/chassisCommand``.
    """

    steering: float = 0.0
    throttle: float = 0.0
    front_brake: float = 0.0
    sender: str = "joystick"
