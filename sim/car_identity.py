"""One physical car and its camera, drawn from ``car_id``: what makes a real car not the nominal one.

``car_id=<int>`` names a car. Every run that names it, whatever its ``seed``, gets the same drawn
chassis (cornering stiffness per axle, mass, yaw inertia, CG along the wheelbase, steering gain),
the same actuation (trim, delay, servo lag: drawn from the car, no longer from the run) and the
same camera (mount rotation and translation, focal length, principal point, plumb-bob radial
distortion). ``car_id=nominal`` is the AutoRally of the figures (the trunk's car): no draw, and
the actuation drawn per run as before. The ranges are world config (``car_draw.*``): zero in
``world=ideal`` (a drawn car there is the nominal one), the issue's figures in ``world=field``.

The car-side stack is told none of this: the bag's CameraInfo stays the nominal AutoRally
calibration a camera driver would publish, and ``truth.json`` (:func:`truth_record`, written by
``twopoint simulate``) is for evaluation only.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from twopoint.autorally import CAMERA_MOUNT_M, CAMERA_PITCH_DEG, GRAVITY_MPS2
from twopoint.camera import CameraModel, mount_matrix, mount_rpy_deg
from twopoint.errors import TwopointError
from twopoint.sim.actuation import DrawnActuation, draw_actuation
from twopoint.sim.vehicle import VehicleParams
from twopoint.sim.world import ActuationConfig, CarDrawConfig, WorldConfig

NOMINAL = "nominal"
TRUTH_FILE = "truth.json"
_STREAM = 19  # the car streams' key beside car_id: np.random.default_rng([car_id, _STREAM])


@dataclass(frozen=True)
class DrawnCar:
    """A car as drawn: the simulator's chassis, steering gain, actuation, and the true camera
    (``None`` for ``camera``: the nominal one at the run's image size)."""

    car_id: str
    vehicle: VehicleParams
    steering_gain: float
    actuation: DrawnActuation | None  # None: drawn per run (the nominal car)
    camera: CameraModel | None


def parse_car_id(car_id: str | int) -> int | None:
    """The car's number, or None for the nominal car; one-line error otherwise."""
    text = str(car_id).strip()
    if text == NOMINAL:
        return None
    try:
        n = int(text)
    except ValueError:
        raise TwopointError(
            f"car_id={car_id!r}: expected '{NOMINAL}' or a car number >= 0"
        ) from None
    if n < 0:
        raise TwopointError(f"car_id={car_id}: a car number must be >= 0")
    return n


def _uniform(rng: np.random.Generator, lo_hi: list[float], key: str) -> float:
    if len(lo_hi) != 2 or not lo_hi[0] <= lo_hi[1]:
        raise TwopointError(f"car_draw.{key}={lo_hi}: expected [lo, hi] with lo <= hi")
    return float(lo_hi[0]) + (float(lo_hi[1]) - float(lo_hi[0])) * float(rng.random())


def _sym(rng: np.random.Generator, half: float) -> float:
    return float(half) * (2.0 * float(rng.random()) - 1.0)


def draw_car(
    car_id: str | int,
    draw: CarDrawConfig,
    nominal: VehicleParams,
    actuation: ActuationConfig,
    width: int,
    height: int,
) -> DrawnCar:
    """The car ``car_id`` of a world with ranges ``draw`` about ``nominal`` (image size for its
    camera). Its chassis, actuation and camera come from three streams of its own."""
    n = parse_car_id(car_id)
    if n is None:
        return DrawnCar(NOMINAL, nominal, 1.0, None, None)
    g_chassis, g_act, g_cam = np.random.default_rng([n, _STREAM]).spawn(3)
    s_front = _uniform(g_chassis, draw.cornering_scale, "cornering_scale")
    s_rear = _uniform(g_chassis, draw.cornering_scale, "cornering_scale")
    mass = nominal.mass_kg * _uniform(g_chassis, draw.mass_scale, "mass_scale")
    inertia = nominal.yaw_inertia_kgm2 * _uniform(
        g_chassis, draw.yaw_inertia_scale, "yaw_inertia_scale"
    )
    shift = _sym(g_chassis, draw.cg_shift_m)
    gain = _uniform(g_chassis, draw.steering_gain, "steering_gain")
    vehicle = replace(
        nominal,
        mass_kg=mass,
        yaw_inertia_kgm2=inertia,
        lf_m=nominal.lf_m - shift,
        lr_m=nominal.lr_m + shift,
        tyre_front=replace(nominal.tyre_front, B=nominal.tyre_front.B * s_front),
        tyre_rear=replace(nominal.tyre_rear, B=nominal.tyre_rear.B * s_rear),
    )
    return DrawnCar(
        str(n),
        vehicle,
        gain,
        draw_actuation(actuation, g_act),
        _draw_camera(draw, g_cam, width, height),
    )


def world_car(world: WorldConfig) -> DrawnCar:
    """:func:`draw_car` of the world's ``car_id``, ranges, nominal vehicle and camera size."""
    cam = world.camera
    return draw_car(
        world.car_id, world.car_draw, world.vehicle, world.actuation, cam.width, cam.height
    )


def _draw_camera(
    draw: CarDrawConfig, rng: np.random.Generator, width: int, height: int
) -> CameraModel | None:
    nominal = CameraModel.autorally(width, height)
    rpy = [_sym(rng, h) for h in draw.mount_rpy_deg]
    dt = [_sym(rng, draw.mount_translation_m) for _ in range(3)]
    dfx, dfy = (_sym(rng, draw.focal_rel) for _ in range(2))
    dcx, dcy = (_sym(rng, draw.principal_point_px) for _ in range(2))
    k1 = _uniform(rng, draw.k1, "k1")
    k2 = _uniform(rng, draw.k2_over_fold, "k2_over_fold") * 9.0 * k1 * k1 / 20.0
    if not any(rpy) and not any(dt) and not (dfx or dfy or dcx or dcy or k1):
        return None
    K = nominal.K.copy()
    K[0, 0] *= 1.0 + dfx
    K[1, 1] *= 1.0 + dfy
    K[0, 2] += dcx
    K[1, 2] += dcy
    translation = np.asarray(CAMERA_MOUNT_M, dtype=float) + np.asarray(dt)
    rpy_deg = np.array([rpy[0], CAMERA_PITCH_DEG + rpy[1], rpy[2]])
    return CameraModel(
        K=K,
        width=width,
        height=height,
        base_T_cam=mount_matrix(translation, np.deg2rad(rpy_deg)),
        D=np.array([k1, k2, 0.0, 0.0, 0.0]),
    )


def understeer_gradient(vehicle: VehicleParams) -> float:
    """Steady-state understeer gradient (rad per m/s^2 of lateral acceleration) of the linear
    single-track model: (1/g) (1/c_f - 1/c_r) with c the cornering stiffness per unit axle load
    (the magic formula's mu D C B); independent of mass and CG for per-load stiffnesses."""
    c_f, c_r = (t.mu * t.D * t.C * t.B for t in (vehicle.tyre_front, vehicle.tyre_rear))
    return (1.0 / c_f - 1.0 / c_r) / GRAVITY_MPS2


def camera_truth(camera: CameraModel) -> dict[str, object]:
    """``truth.json``'s camera: size, K, D (plumb_bob k1 k2 p1 p2 k3), and the mount in the
    ``configs/camera/autorally.yaml`` convention (camera body frame in base_link, tf2 rpy deg)."""
    return {
        "width": camera.width,
        "height": camera.height,
        "K": np.asarray(camera.K, dtype=float).tolist(),
        "D": np.asarray(camera.D, dtype=float).tolist(),
        "translation_m": camera.base_T_cam[:3, 3].tolist(),
        "rpy_deg": mount_rpy_deg(camera.base_T_cam),
    }


def truth_record(car: DrawnCar, world: WorldConfig, actuation: DrawnActuation) -> dict[str, object]:
    """What ``truth.json`` says of the recorded car of ``world`` with this run's ``actuation``
    (for evaluation; nothing on the car reads it)."""
    v = car.vehicle
    size = world.camera.width, world.camera.height
    cam = car.camera if car.camera is not None else CameraModel.autorally(*size)
    c_f, c_r = (t.mu * t.D * t.C * t.B for t in (v.tyre_front, v.tyre_rear))
    return {
        "car_id": car.car_id,
        "appearance": world.camera.appearance.family,  # the look (sim/appearance.py)
        "camera": camera_truth(cam),
        "vehicle": {
            "mass_kg": v.mass_kg,
            "yaw_inertia_kgm2": v.yaw_inertia_kgm2,
            "lf_m": v.lf_m,
            "lr_m": v.lr_m,
            "cornering_stiffness_front_per_load": c_f,
            "cornering_stiffness_rear_per_load": c_r,
            "understeer_gradient_rad_per_mps2": understeer_gradient(v),
            "max_steer_deg": v.max_steer_deg,
            "steering_gain": car.steering_gain,
            # the front-wheel angle at command 0, left positive: +trim (sim/actuation.py)
            "steering_offset_rad": actuation.trim_rad,
            "actuation_delay_s": actuation.delay_s,
            "servo_tau_s": v.servo_tau_s * actuation.servo_tau_scale,
            "deadband_deg": world.actuation.deadband_deg,
            "backlash_deg": world.actuation.backlash_deg,
        },
    }


def add_distractors(record: dict[str, object], world: WorldConfig, camera: object) -> None:
    """``record["distractors"]``: kind, world position, yaw, size and colours of each object
    the recorded car's ``camera`` (a CameraSensor; none: no key) placed, when the family places
    any."""
    objs = getattr(camera, "distractors", None)
    if world.camera.appearance.distractors.per_100m > 0.0 and objs is not None:
        record["distractors"] = [o.truth() for o in objs]
