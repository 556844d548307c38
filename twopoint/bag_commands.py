"""``twopoint bag slice bag=<in> start_s=<s> [end_s=<s>] [drop_topics=[...]] out=<bag>``."""

from __future__ import annotations

from dataclasses import dataclass, field

from twopoint.app import hydra_command
from twopoint.bags import slice_bag
from twopoint.errors import TwopointError


@dataclass
class BagSliceConfig:
    """A part of a bag: messages with bag times in [start_s, end_s] s from its first message.

    ``end_s`` null (or < 0): to the end. ``drop_topics``: topics left out (each must be in the bag).
    """

    bag: str = "???"
    out: str = "???"
    start_s: float = 0.0
    end_s: float | None = None
    drop_topics: list[str] = field(default_factory=list)
    overwrite: bool = False


@hydra_command("bag_slice", BagSliceConfig)
def bag_slice_main(cfg: BagSliceConfig) -> None:
    """Write the slice; print what it kept."""
    if cfg.out in ("", "???"):
        raise TwopointError("out=<bag> is required")
    end = None if cfg.end_s is None or cfg.end_s < 0 else cfg.end_s
    rep = slice_bag(cfg.bag, cfg.out, cfg.start_s, end, cfg.drop_topics, cfg.overwrite)
    n = sum(rep.messages.values())
    span = (rep.start_ns - rep.bag_start_ns) * 1e-9, (rep.end_ns - rep.bag_start_ns) * 1e-9
    topics = ", ".join(f"{t} {c}" for t, c in sorted(rep.messages.items()))
    print(f"{n} messages [{span[0]:.3f}, {span[1]:.3f}] s ({topics}) -> {cfg.out}")
