"""``twopoint <command> [hydra overrides]``: one console script dispatching to Hydra apps."""

from __future__ import annotations

import importlib
import sys

# command words -> (module with a Hydra ``main``, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("twopoint.demo", "End-to-end paper experiment 1 on embedded defaults"),
    "simulate": ("twopoint.sim.simulate", "Record a simulated AutoRally run as ROS1 bags"),
    "frame": ("twopoint.sim.frame", "Save one camera frame of a bag as PNG"),
    "localize": ("twopoint.localization.localize", "GTSAM fusion of GPS, IMU, wheel speeds"),
    "localize evaluate": ("twopoint.localization.evaluate", "ATE/heading error of a TUM track"),
    "survey": ("twopoint.localization.survey", "Turn a survey lap into a centerline CSV"),
    "drive": ("twopoint.control.drive", "Closed-loop driving of the simulated car"),
}


def _usage() -> str:
    width = max(len(c) for c in COMMANDS)
    lines = [
        "usage: twopoint <command> [hydra overrides]  (twopoint <command> --help for its config)",
        "",
    ]
    lines += [f"  {c:<{width}}  {h}" for c, (_, h) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Console entry point."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        raise SystemExit(0 if argv else 2)
    words = argv[0]
    rest = argv[1:]
    if rest and f"{words} {rest[0]}" in COMMANDS:
        words, rest = f"{words} {rest[0]}", rest[1:]
    if words not in COMMANDS:
        print(f"twopoint: unknown command '{words}'\n\n{_usage()}", file=sys.stderr)
        raise SystemExit(2)
    module = importlib.import_module(COMMANDS[words][0])
    sys.argv = [f"twopoint {words}", *rest]
    module.main()


if __name__ == "__main__":
    main()
