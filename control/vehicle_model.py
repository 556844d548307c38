"""The car-side stack's own model of the vehicle: nominal AutoRally figures, never the simulator's.

The controller, the servo pre-compensation and the pose prediction use these numbers. They are the
published AutoRally dimensions (twopoint.autorally) and estimates of what is not published; on a
real car they are what you measured, in the simulator they may differ from the simulated chassis
on purpose (model mismatch). Nothing in here refers to a simulator object.
"""

from __future__ import annotations

from dataclasses import dataclass

from twopoint import autorally as ar


@dataclass
class VehicleModelConfig:
    """Nominal chassis, steering and actuation figures the car-side stack assumes (SI units)."""

    lf_m: float = ar.LF_M  # CoG to front axle
    lr_m: float = ar.LR_M  # CoG to rear axle
    mass_kg: float = ar.MASS_KG
    yaw_inertia_kgm2: float = 1.2  # estimate: ~half a uniform 22 kg slab of 1.0 x 0.6 m
    # lateral tyre stiffness per unit axle load (1/rad), the magic formula's mu*D*C*B on packed dirt
    cornering_stiffness_front_per_load: float = 6.783
    cornering_stiffness_rear_per_load: float = 7.616
    max_steer_deg: float = ar.MAX_STEER_DEG  # wheel angle at steering command +-1
    servo_tau_s: float = ar.SERVO_TAU_S  # steering servo first-order lag
    servo_rate_rps: float = ar.SERVO_RATE_RPS  # steering servo rate limit (wheel angle)
    # tick -> command at the chassis (compute, serial link, the chassis's loop): a prior, mid-range
    # of what hobby-servo cars show; the online fit (control/delay_estimation.py) replaces it
    actuation_delay_s: float = 0.04
    # the steering linkage as calibrated (twopoint calibrate vehicle): front-wheel angle (rad, left
    # positive) = steering_gain * (-command * max_steer) + steering_offset_rad
    steering_gain: float = 1.0
    steering_offset_rad: float = 0.0

    @property
    def wheelbase_m(self) -> float:
        return self.lf_m + self.lr_m
