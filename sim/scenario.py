"""Scenarios: which cars, which drivers, and the shared 40 Hz command loop.

- ``survey``: one car, SurveyDriver (centerline, 2.5 m/s).
- ``solo``: one car, HumanDriver.
- ``follow``: a leading car (HumanDriver, starts ``follow_start_gap_m`` ahead) and the recorded
  trailing car (FollowDriver) whose camera sees the lead. Car 0 is always the recorded ("ego") car.

Every car is a :class:`CarRig`; each command period the lead steps first, then the trailing car,
so the trailing camera can look the lead's pose up at its frame times.

Where a person puts a car down (``people.start_lateral_sigma_m``, ``start_heading_sigma_deg``;
0 in the ideal world) is drawn per car from a stream of its own, spawned after the others.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from twopoint.errors import TwopointError
from twopoint.sim.car_identity import DrawnCar, world_car
from twopoint.sim.drivers import FollowDriver, HumanDriver, PathDriver, SurveyDriver
from twopoint.sim.rig import CarRig, InitialState, Message
from twopoint.sim.sensors import CameraSensor
from twopoint.sim.terrain import Ground
from twopoint.sim.world import WorldConfig, sensor_config
from twopoint.track import Track

SCENARIOS = ("survey", "solo", "follow")
STALL_S = 20.0


@dataclass
class Car:
    name: str
    rig: CarRig
    driver: PathDriver
    others: list[CarRig] = field(default_factory=list)
    start_lateral_m: float = 0.0  # where the person put the car: left of the centerline ...
    start_heading_rad: float = 0.0  # ... and its heading error (left positive)
    identity: DrawnCar | None = None  # the recorded car's draw (car_id); None for other cars


def start_pose(
    track: Track, s_m: float, world: WorldConfig, rng: np.random.Generator
) -> tuple[InitialState, float, float]:
    """The car put down at arc length ``s_m`` by a person: (state, lateral m, heading error rad)."""
    people = world.people
    lat = head = 0.0
    if people.start_lateral_sigma_m > 0:
        lat = people.start_lateral_sigma_m * float(rng.standard_normal())
        # on the surface: the body (0.6 m wide) inside the edges
        width = float(np.interp(s_m % track.length_m, track.s_m, track.width_m))
        half = max(0.5 * width - 0.4, 0.0)
        lat = min(max(lat, -half), half)
    if people.start_heading_sigma_deg > 0:
        head = math.radians(people.start_heading_sigma_deg) * float(rng.standard_normal())
    init = InitialState.on_track(track, s_m, lat)
    init.yaw_rad += head
    return init, lat, head


def build_cars(
    scenario: str,
    track: Track,
    world: WorldConfig,
    seed: int,
    start_s_m: float = 0.0,
    follow_start_gap_m: float = 3.5,
) -> list[Car]:
    """Cars of ``scenario`` in stepping order (a leading car before the car that follows it)."""
    if scenario not in SCENARIOS:
        raise TwopointError(f"scenario={scenario}: unknown; choose one of {', '.join(SCENARIOS)}")
    vehicle, driver, camera = world.vehicle, world.driver, world.camera
    sensors = sensor_config(world)
    root = np.random.default_rng(seed)
    g_ego, g_lead = root.spawn(2)
    ego_rig_rng, ego_drv_rng, ego_cam_rng = g_ego.spawn(3)
    (g_people,) = root.spawn(1)  # after the cars' streams, which stay as they were
    g_start_ego, g_start_lead, g_survey = g_people.spawn(3)
    (g_ground,) = root.spawn(1)  # after the above: one ground per run, shared by its cars
    ground = Ground(world.terrain, world.surface, g_ground, vehicle)
    ego_start, ego_lat, ego_head = start_pose(track, start_s_m, world, g_start_ego)

    # the recorded car is the physical car car_id names (the leading car stays the nominal one)
    ego = world_car(world)

    def ego_rig(rng: np.random.Generator, start: InitialState, cam: CameraSensor | None) -> CarRig:
        return CarRig(
            track,
            ego.vehicle,
            sensors,
            rng,
            start,
            cam,
            actuation=world.actuation,
            ground=ground,
            drawn_actuation=ego.actuation,
            steering_gain=ego.steering_gain,
        )

    def make_camera(rng: np.random.Generator) -> CameraSensor | None:
        if not camera.enabled:
            return None
        try:
            return CameraSensor(track, camera, rng, ego.camera)
        except ImportError as exc:
            raise TwopointError(
                f"camera.enabled=true but the camera renderer is unavailable: {exc}"
            ) from None

    if scenario in ("survey", "solo"):
        rig = ego_rig(ego_rig_rng, ego_start, make_camera(ego_cam_rng))
        drv: PathDriver
        if scenario == "survey":
            people = world.people
            drv = SurveyDriver(
                track,
                vehicle,
                driver,
                g_survey,
                people.survey_lateral_sigma_m,
                people.survey_wander_tau_s,
            )
        else:
            drv = HumanDriver(track, vehicle, driver, ego_drv_rng)
        return [Car(scenario, rig, drv, [], ego_lat, ego_head, ego)]

    lead_rig_rng, lead_drv_rng = g_lead.spawn(2)
    lead_start, lead_lat, lead_head = start_pose(
        track, start_s_m + follow_start_gap_m, world, g_start_lead
    )
    lead_rig = CarRig(
        track,
        vehicle,
        sensors,
        lead_rig_rng,
        lead_start,
        actuation=world.actuation,
        ground=ground,
    )
    lead_drv = HumanDriver(track, vehicle, driver, lead_drv_rng)
    follower = ego_rig(ego_rig_rng, ego_start, make_camera(ego_cam_rng))
    ego_drv = FollowDriver(
        track, vehicle, driver, ego_drv_rng, lead=lambda: (lead_drv.s_m, lead_rig.vehicle.s[3])
    )
    return [
        Car("follow_lead", lead_rig, lead_drv, [], lead_lat, lead_head),
        Car("follow", follower, ego_drv, [lead_rig], ego_lat, ego_head, ego),
    ]


def run(
    cars: list[Car], track: Track, period_s: float, duration_s: float | None, laps: float
) -> Iterator[tuple[float, list[tuple[Car, list[Message]]]]]:
    """Step all cars every ``period_s`` until ``duration_s`` or until the last car has driven
    ``laps`` laps; yields (progress in the unit of the stop criterion, messages per car)."""
    ego = cars[-1]
    travelled = 0.0
    last_s: float | None = None
    goal_m = laps * track.length_m
    # a car that stops making progress must not run forever: 1 m per STALL_S after the rest
    mark_t, mark_m = ego.driver.cfg.rest_s, 0.0
    t = 0.0
    while True:
        if duration_s is not None and t >= duration_s - 1e-9:
            return
        if duration_s is None and travelled >= goal_m:
            return
        if travelled - mark_m >= 1.0:
            mark_t, mark_m = t, travelled
        elif duration_s is None and t - mark_t > STALL_S:
            raise TwopointError(
                f"the car stalled: under 1 m of progress in {STALL_S:.0f} s "
                f"({travelled:.1f} m of {goal_m:.1f} m at t={t:.0f} s); check driver.* speeds"
            )
        batch = []
        for car in cars:
            cmd = car.driver.command(car.rig.state, period_s)
            batch.append((car, car.rig.step(cmd, period_s, car.others)))
        t += period_s
        s = ego.driver.s_m
        if last_s is not None:
            ds = (s - last_s) % track.length_m
            if ds > 0.5 * track.length_m:
                ds -= track.length_m
            travelled += ds
        last_s = s
        yield (t if duration_s is not None else travelled / track.length_m), batch
