"""``twopoint ros car`` (a thin Hydra main over :mod:`twopoint.deploy.ros.node`)."""

from __future__ import annotations

from twopoint.app import hydra_command
from twopoint.deploy.ros.node import RosCarConfig, run_car


@hydra_command("ros_car", RosCarConfig)
def ros_car_main(cfg: RosCarConfig) -> None:
    run_car(cfg)
