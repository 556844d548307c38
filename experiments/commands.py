"""The experiment harness's commands: ``twopoint drive`` and ``twopoint demo`` (thin mains)."""

from __future__ import annotations

import time

from twopoint.app import hydra_command, register_schema
from twopoint.control.controllers import (
    PurePursuitControllerConfig,
    StanleyControllerConfig,
    TpvdcmControllerConfig,
)
from twopoint.experiments.corpus import CorpusConfig, CorpusRunConfig, corpus_run, make_corpus
from twopoint.experiments.demo import PAPER_MEAN_M, PAPER_STD_M, DemoConfig, run_demo
from twopoint.experiments.drive import DriveConfig, drive
from twopoint.experiments.ros_sim import RosSimConfig, ros_sim
from twopoint.experiments.sensitivity import SensitivityConfig, run_sensitivity

# the controller group's schemas (configs/controller/<name>.yaml lists <name>_schema first)
for _name, _schema in (
    ("tpvdcm", TpvdcmControllerConfig),
    ("pure_pursuit", PurePursuitControllerConfig),
    ("stanley", StanleyControllerConfig),
):
    register_schema(_name, _schema, group="controller")


@hydra_command("drive", DriveConfig)
def drive_main(cfg: DriveConfig) -> None:
    """Drive the simulated car with the car-side stack; print the run's figures."""
    o = drive(cfg)
    m = o.metrics
    print(
        f"drive {cfg.controller.name}: {m.laps_completed} laps, mean |lateral error| "
        f"{m.mean_abs_lateral_error_m:.4f} m (std {m.std_abs_lateral_error_m:.4f}, max "
        f"{m.max_abs_lateral_error_m:.3f}), boundary contacts {m.boundary_contacts}, "
        f"lap times {', '.join(f'{v:.2f}' for v in m.lap_times_s)} s -> {o.out}/metrics.json"
    )


@hydra_command("demo", DemoConfig)
def demo_main(cfg: DemoConfig) -> None:
    """Experiment 1 end to end; one summary line; exit 1 if a stage failed."""
    t0 = time.perf_counter()
    runner, report = run_demo(cfg)
    failed = [s.name for s in runner.stages if not s.ok]
    d = runner.get("drive tpvdcm")
    ours = (
        f"mean |lateral error| {d['mean_abs_lateral_error_surveyed_m']:.4f} m from the surveyed "
        f"centerline, {d['mean_abs_lateral_error_m']:.4f} m (std {d['std_abs_lateral_error_m']:.4f}) "
        f"from the true one, {d['boundary_contacts']} boundary contacts"
        if d
        else "no drive result"
    )
    for mode in ("lanecost", "follow"):
        v = runner.get(f"drive {mode}")
        if v:
            ours += f"; {mode} {v['mean_abs_lateral_error_m']:.4f} m"
    status = "ok" if not failed else f"FAILED: {', '.join(failed)}"
    print(
        f"twopoint demo: {status}; {cfg.world_name} world, TPVDCM {cfg.laps} laps: {ours}; "
        f"paper {PAPER_MEAN_M} m (std {PAPER_STD_M}); {time.perf_counter() - t0:.0f} s; {report}"
    )
    if failed:
        raise SystemExit(1)


@hydra_command("sensitivity", SensitivityConfig)
def sensitivity_main(cfg: SensitivityConfig) -> None:
    """The sensitivity studies as Hydra multiruns of drive; the report's path."""
    print(f"twopoint sensitivity: {run_sensitivity(cfg)}")


@hydra_command("corpus", CorpusConfig)
def corpus_main(cfg: CorpusConfig) -> None:
    """Survey a track and label simulated runs over seeds and scenarios (one multirun)."""
    for d in make_corpus(cfg):
        print(d)


@hydra_command("corpus_run", CorpusRunConfig)
def corpus_run_main(cfg: CorpusRunConfig) -> None:
    """simulate -> localize -> autolabel of one run."""
    print(corpus_run(cfg))


@hydra_command("ros_sim", RosSimConfig)
def ros_sim_main(cfg: RosSimConfig) -> None:
    """The simulated car as a ROS robot driven by chassis commands; print the run's figures."""
    m = ros_sim(cfg)
    print(
        f"ros sim {cfg.scenario} on {cfg.track}: {m['laps_completed']} laps, mean |e| "
        f"{m['mean_abs_lateral_error_m']:.3f} m, {m['boundary_contacts']} contacts, clock "
        f"{m['clock_rate_achieved']:.2f}x real time -> {cfg.out}/metrics.json"
    )
