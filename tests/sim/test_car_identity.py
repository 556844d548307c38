"""A car's identity (car_id): the same drawn car and camera in every run that names it, a lens
that distorts as plumb-bob says, a bag that publishes the nominal calibration, truth.json."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from cli_helpers import twopoint

from twopoint.bags import read_messages
from twopoint.camera import CameraModel, pixels_of_normalized, scaled_autorally_K
from twopoint.config import compose
from twopoint.sim.actuation import Actuator, DrawnActuation
from twopoint.sim.car_identity import draw_car, parse_car_id, understeer_gradient
from twopoint.sim.lens import LensWarp
from twopoint.sim.scenario import build_cars
from twopoint.sim.tracks import load_track
from twopoint.sim.vehicle import VehicleParams
from twopoint.sim.world import ActuationConfig, WorldConfig

REPO = Path(__file__).resolve().parents[2]


def _field(*over: str) -> WorldConfig:
    return compose("simulate", ["world=field", *over])


def _truth_of(car_id: str, seed: int) -> dict:
    from twopoint.sim.car_identity import truth_record

    w = _field(f"car_id={car_id}", f"seed={seed}")
    ego = build_cars("solo", load_track("paper_oval"), w, seed)[-1]
    return truth_record(ego.identity, w, ego.rig.drawn_actuation)


def test_a_car_is_the_same_car_whatever_the_seed_and_another_car_differs() -> None:
    a, b, other = _truth_of("3", 0), _truth_of("3", 7), _truth_of("4", 0)
    assert a == b  # chassis, actuation (trim, delay, servo) and camera: the car's, not the run's
    for part in ("camera", "vehicle"):
        assert a[part] != other[part]
    n0, n7 = _truth_of("nominal", 0), _truth_of("nominal", 7)
    nominal = VehicleParams()
    assert n0["vehicle"]["mass_kg"] == nominal.mass_kg and n0["camera"]["D"] == [0.0] * 5
    assert n0["vehicle"]["steering_gain"] == 1.0
    # the nominal car keeps today's per-run actuation draws
    assert n0["vehicle"]["steering_offset_rad"] != n7["vehicle"]["steering_offset_rad"]


def test_drawn_cars_stay_in_the_configured_ranges() -> None:
    w = _field()
    d, nominal = w.car_draw, w.vehicle
    K0 = scaled_autorally_K(640, 512)
    for n in range(40):
        car = draw_car(n, d, nominal, w.actuation, 640, 512)
        v, cam = car.vehicle, car.camera
        assert cam is not None and car.actuation is not None
        assert 0.9 <= v.mass_kg / nominal.mass_kg <= 1.15
        assert 0.8 <= v.yaw_inertia_kgm2 / nominal.yaw_inertia_kgm2 <= 1.3
        assert abs(v.lf_m - nominal.lf_m) <= 0.03 + 1e-12
        assert v.lf_m + v.lr_m == pytest.approx(nominal.wheelbase_m)
        for t, t0 in ((v.tyre_front, nominal.tyre_front), (v.tyre_rear, nominal.tyre_rear)):
            assert 0.75 <= t.B / t0.B <= 1.25
        assert 0.9 <= car.steering_gain <= 1.1
        assert 0.02 <= car.actuation.delay_s <= 0.06
        assert abs(cam.fx / K0[0, 0] - 1) <= 0.02 and abs(cam.cy - K0[1, 2]) <= 6.0
        k1, k2 = cam.D[:2]
        assert -0.3 <= k1 <= -0.1 and 9 * k1**2 / 20 < k2  # barrel, and a lens that does not fold
        assert np.all(np.abs(cam.base_T_cam[:3, 3] - [0.127, 0.0, 0.216]) <= 0.02 + 1e-12)
    # nothing drawn in the ideal world: a numbered car there is the nominal one
    ideal = compose("simulate", ["world=ideal"])
    car = draw_car(2, ideal.car_draw, ideal.vehicle, ideal.actuation, 640, 512)
    assert car.camera is None and car.vehicle == ideal.vehicle and car.steering_gain == 1.0


def test_car_id_must_be_nominal_or_a_number() -> None:
    assert parse_car_id("nominal") is None and parse_car_id(5) == 5
    r = twopoint(None, "simulate", "car_id=red", "duration_s=1", "out=/nonexistent/x")
    assert r.returncode != 0 and r.stderr.count("\n") == 1 and "car_id='red'" in r.stderr


def test_understeer_gradient_is_the_steady_turn_of_the_simulated_car() -> None:
    """The formula against the simulator's own steady state: drive the drawn chassis at constant
    steering and speed, read delta - L/R against the lateral acceleration."""
    from twopoint.autorally import ChassisCommand
    from twopoint.sim.vehicle import Vehicle

    w = _field()
    v = draw_car(2, w.car_draw, w.vehicle, w.actuation, 640, 512).vehicle
    pts = []
    for speed in (3.0, 4.0, 5.0):
        car = Vehicle(v, 0.0, 0.0, 0.0, speed)
        steer = -0.06  # left
        for _ in range(int(6.0 / v.dt_s)):
            vx = car.s[3]
            thr = 0.35 + 0.5 * (speed - vx)
            car.set_command(ChassisCommand(steering=steer, throttle=thr))
            car.step(v.dt_s)
        vx, r, delta = car.s[3], car.s[5], car.s[6]  # delta: the wheel angle the servo reached
        pts.append((vx * r, delta - v.wheelbase_m * r / vx))
    ay, excess = np.array(pts).T
    slope = np.polyfit(ay, excess, 1)[0]
    assert slope == pytest.approx(understeer_gradient(v), rel=0.15)


def test_steering_gain_scales_the_wheel_angle_before_the_trim() -> None:
    drawn = DrawnActuation(delay_s=0.0, trim_rad=math.radians(1.0), servo_tau_scale=1.0)
    act = Actuator(ActuationConfig(), drawn, 21.0, steering_gain=1.1)
    act.issue(0, replace_cmd(0.5))
    out = act.due(0)
    assert out is not None
    wheel = -out.steering * 21.0  # deg, left positive
    assert wheel == pytest.approx(1.1 * (-0.5 * 21.0) + 1.0)


def replace_cmd(steering: float):  # type: ignore[no-untyped-def]
    from twopoint.autorally import ChassisCommand

    return ChassisCommand(steering=steering, throttle=0.0)


def test_the_lens_puts_a_ray_where_plumb_bob_says() -> None:
    """A dot drawn on the pinhole canvas at a ray's pixel lands, after the warp, where OpenCV's
    projectPoints puts that ray with the camera's D: the frame is the distorted camera's."""
    import cv2 as _cv2

    probe = np.array([[0.8, -0.55]])
    ocv, _ = _cv2.projectPoints(
        np.c_[probe, [1.0]],
        np.zeros(3),
        np.zeros(3),
        CameraModel.autorally().K,
        np.array([-0.28, 0.06, 0.0, 0.0, 0.0]),
    )
    assert np.allclose(
        pixels_of_normalized(
            replace(CameraModel.autorally(), D=np.array([-0.28, 0.06, 0.0, 0.0, 0.0])), probe
        ),
        ocv.reshape(-1, 2),
    )
    cam = replace(CameraModel.autorally(), D=np.array([-0.28, 0.06, 0.0, 0.0, 0.0]))
    lens = LensWarp(cam)
    for xy in ([0.0, 0.0], [0.55, 0.40], [-0.70, -0.45], [0.80, -0.55]):
        canvas = np.zeros((lens.canvas.height, lens.canvas.width), np.uint8)
        u, v = (
            lens.canvas.K[0, 0] * xy[0] + lens.canvas.cx,
            lens.canvas.K[1, 1] * xy[1] + lens.canvas.cy,
        )
        cv2.circle(canvas, (round(u * 16), round(v * 16)), 4 * 16, 255, -1, cv2.LINE_AA, shift=4)
        out = lens.apply(canvas).astype(float)
        m = cv2.moments(out)
        seen = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])
        want = pixels_of_normalized(cam, np.array([xy]))[0]
        assert np.hypot(*(seen - want)) < 0.3, (xy, seen, want)
        assert 0 <= want[0] < cam.width and 0 <= want[1] < cam.height


def test_a_lens_that_folds_is_refused() -> None:
    from twopoint.errors import TwopointError

    cam = replace(CameraModel.autorally(), D=np.array([-0.3, 0.0, 0.0, 0.0, 0.0]))
    with pytest.raises(TwopointError, match="folds"):
        LensWarp(cam)


def test_bag_publishes_the_nominal_calibration_and_truth_json_the_drawn_camera(
    tmp_path: Path,
) -> None:
    r = twopoint(
        None,
        "simulate",
        "scenario=solo",
        "duration_s=1",
        "car_id=3",
        f"out={tmp_path}",
        "progress=false",
    )
    assert r.returncode == 0, r.stderr
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["car_id"] == "3" and truth["bags"] == ["solo.bag"]
    info = next(iter(read_messages(tmp_path / "solo.bag", ["/left_camera/camera_info"]))).msg
    K_nominal = scaled_autorally_K(640, 512)
    assert np.allclose(np.asarray(info.K).reshape(3, 3), K_nominal) and not np.any(info.D)
    assert not np.allclose(truth["camera"]["K"], K_nominal)
    assert truth["camera"]["D"][0] < -0.05
    assert set(truth["vehicle"]) >= {"steering_offset_rad", "steering_gain", "actuation_delay_s"}


def test_the_car_side_never_reads_truth_json() -> None:
    """Neither the car side, autolabel, training nor deploy name the truth file (the import
    contracts keep them from importing the simulator, where its name lives)."""
    car_side = ("calibration", "localization", "control", "autolabel", "models", "deploy")
    hits = [
        str(p.relative_to(REPO))
        for pkg in car_side
        for p in (REPO / pkg).rglob("*.py")
        if "truth.json" in p.read_text() or "TRUTH_FILE" in p.read_text()
    ]
    assert hits == []
