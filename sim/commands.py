"""The simulator's commands: ``twopoint simulate`` and ``twopoint frame`` (thin Hydra mains)."""

from __future__ import annotations

from twopoint.app import hydra_command
from twopoint.sim.frame import FrameConfig, save_frame
from twopoint.sim.simulate import SimulateConfig, simulate


@hydra_command("simulate", SimulateConfig)
def simulate_main(cfg: SimulateConfig) -> None:
    """Record the scenario's bag(s) and print their paths."""
    for p in simulate(cfg):
        print(p)


@hydra_command("frame", FrameConfig)
def frame_main(cfg: FrameConfig) -> None:
    """Save one camera frame of a bag as PNG."""
    print(save_frame(cfg))
