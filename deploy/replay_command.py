"""``twopoint replay`` (a thin Hydra main over :mod:`twopoint.deploy.replay`)."""

from __future__ import annotations

from twopoint.app import hydra_command
from twopoint.deploy.replay import ReplayConfig, replay


@hydra_command("replay", ReplayConfig)
def replay_main(cfg: ReplayConfig) -> None:
    s = replay(cfg)
    lat = s["latency"]
    print(
        f"replay {cfg.mode}: {s['frames']} frames, {s['commands']} commands, "
        f"{s['speed_factor']:.1f}x recorded speed, latency p50 {lat.get('latency_ms_p50', float('nan')):.1f} "
        f"p99 {lat.get('latency_ms_p99', float('nan')):.1f} ms -> {cfg.out}/replay.csv, replay.bag"
    )
