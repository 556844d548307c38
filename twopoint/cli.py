"""``twopoint <command> [hydra overrides]``: one console script dispatching to Hydra apps."""

from __future__ import annotations

import importlib
import os
import signal
import sys
from collections.abc import Callable
from typing import Any

from twopoint import signals

# command words -> ("module:function" of its Hydra main, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": (
        "twopoint.experiments.commands:demo_main",
        "End-to-end paper experiment 1 on embedded defaults",
    ),
    "replay": (
        "twopoint.deploy.replay_command:replay_main",
        "The on-vehicle runtime over a recorded bag: replay.bag (commands), replay.csv",
    ),
    "ros car": (
        "twopoint.deploy.ros.commands:ros_car_main",
        "The on-vehicle runtime as a ROS1 node: camera, IMU, wheel speeds in, chassisCommand out",
    ),
    "ros sim": (
        "twopoint.experiments.commands:ros_sim_main",
        "The simulated AutoRally as a ROS1 robot (/clock, every sensor topic) driven by chassisCommand",
    ),
    "simulate": (
        "twopoint.sim.commands:simulate_main",
        "Record a simulated AutoRally run as ROS1 bags",
    ),
    "frame": ("twopoint.sim.commands:frame_main", "Save one camera frame of a bag as PNG"),
    "localize": (
        "twopoint.localization.commands:localize_main",
        "GTSAM fusion of GPS, IMU, wheel speeds",
    ),
    "localize evaluate": (
        "twopoint.localization.commands:evaluate_main",
        "ATE/heading error of a TUM track",
    ),
    "survey": (
        "twopoint.localization.commands:survey_main",
        "Turn a survey lap into a centerline CSV",
    ),
    "autolabel": (
        "twopoint.autolabel.commands:autolabel_main",
        "Cost-map and box labels of a run (bag + poses + centerline) as a dataset",
    ),
    "autolabel preview": (
        "twopoint.autolabel.commands:preview_main",
        "Contact sheet of a labelled run: frames, cost maps, boxes, near/far points",
    ),
    "autolabel compare": (
        "twopoint.autolabel.commands:compare_main",
        "Agreement of two labellings of one run (row minima, box IoU)",
    ),
    "autolabel export-mppi": (
        "twopoint.autolabel.commands:export_mppi_main",
        "The surveyed track as an AutoRally MPPI costmap (.npz)",
    ),
    "corpus": (
        "twopoint.experiments.commands:corpus_main",
        "A labelled corpus from the simulator: survey, then simulate -> localize -> autolabel per seed",
    ),
    "corpus pack": (
        "twopoint.models.commands:pack_main",
        "Autolabel runs as tar shards with a manifest, for data.dirs=[<shard dir>]",
    ),
    "corpus run": (
        "twopoint.experiments.commands:corpus_run_main",
        "One corpus run: simulate -> localize -> autolabel",
    ),
    "sensitivity": (
        "twopoint.experiments.commands:sensitivity_main",
        "The sim-to-real gap: drive over swept delay, RTK correlation, model, survey",
    ),
    "drive": (
        "twopoint.experiments.commands:drive_main",
        "Closed-loop driving of the simulated car",
    ),
    "train": (
        "twopoint.models.commands:train_main",
        "Train a network (model=lanecost|yolov2) on autolabel runs with Lightning",
    ),
    "eval": (
        "twopoint.models.commands:eval_main",
        "Score a checkpoint: metrics table, JSON, example PNG",
    ),
    "export": (
        "twopoint.models.commands:export_main",
        "A trained checkpoint as Darknet .weights + .cfg (model=yolov2 format=darknet)",
    ),
    "calibrate camera": (
        "twopoint.calibration.camera_command:calibrate_camera_main",
        "Camera intrinsics and mount from a checkerboard recording (board held, then on the ground)",
    ),
    "bag slice": (
        "twopoint.bag_commands:bag_slice_main",
        "A part of a bag (time span, topics dropped), connections and definitions kept",
    ),
    "calibrate vehicle": (
        "twopoint.calibration.commands:calibrate_vehicle_main",
        "Steering offset and gain, understeer, actuation delay and servo lag from a human-driven run",
    ),
    "bundle build": (
        "twopoint.deploy.commands:bundle_build_main",
        "The vehicle bundle: ONNX networks, vehicle config, camera calibration, manifest",
    ),
    "bundle verify": (
        "twopoint.deploy.commands:bundle_verify_main",
        "Check every file of a vehicle bundle (directory or .tar.gz) against its manifest",
    ),
}
# config group renamed in this release: `localize=<set>` still selects `sensors=<set>`
RENAMED_GROUPS = {"localize": "sensors"}


def _renamed(words: str, args: list[str]) -> list[str]:
    """Rewrite overrides of renamed groups (with a note on stderr), e.g. localize= -> sensors=."""
    out = []
    for a in args:
        key, eq, value = a.partition("=")
        if eq and key in RENAMED_GROUPS and words in ("localize", "survey"):
            new = RENAMED_GROUPS[key]
            print(f"twopoint {words}: note: {key}= is now {new}=", file=sys.stderr)
            a = f"{new}={value}"
        out.append(a)
    return out


def resolve(words: str) -> Callable[[], Any]:
    """The main function of a command word."""
    module, _, function = COMMANDS[words][0].partition(":")
    return getattr(importlib.import_module(module), function)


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
    signals.install()
    try:
        main_fn = resolve(words)
        if any("slurm" in a for a in rest):  # hydra/launcher=submitit_slurm, trainer=slurm
            from twopoint.slurm import use_squeue_without_accounting

            use_squeue_without_accounting()
        sys.argv = [f"twopoint {words}", *_renamed(words, rest)]
        main_fn()
    except (KeyboardInterrupt, signals.Terminated) as exc:  # a signal before the app's boundary
        signum = signals.received() or getattr(exc, "signum", signal.SIGINT)
        print(f"twopoint {words}: {signals.describe(signum)}", file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(signals.exit_status(signum))  # not SystemExit: see twopoint.app._end_on_signal


if __name__ == "__main__":
    main()
