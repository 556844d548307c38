"""The sim-to-real gap as a sensitivity study (``twopoint sensitivity``).

Each study sweeps one thing the car-side stack is not told — the actuation delay nobody modelled,
the RTK error's correlation time, the true car's yaw inertia against the nominal model, a person's
wander on the survey lap — with and without the car-side latency compensation
(``experiment=compensated|no_compensation``), as one Hydra multirun of ``twopoint drive`` on the
joblib launcher (``n_jobs`` local processes). Every job writes its own ``metrics.json``; the study
collects them into ``<out>/report.md`` (a table, the paper's figure beside ours) and one PNG plot
per study. The survey is shared (one survey lap in the study's world), except in the survey study,
where each job surveys with its own wander.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from twopoint.atomic import atomic_path, write_text  # noqa: E402
from twopoint.errors import TwopointError  # noqa: E402
from twopoint.experiments.cli_runs import run_logged  # noqa: E402
from twopoint.sim.world import WorldConfig  # noqa: E402

PAPER_MEAN_M = 0.2429
COMPENSATION = ("compensated", "no_compensation")


@dataclass
class StudyConfig:
    """One swept quantity: the drive's override ``key``, its ``values``, how to show them."""

    name: str = "delay"
    key: str = "actuation.extra_delay_s"
    values: list[str] = field(default_factory=lambda: ["0.0", "0.05", "0.1", "0.15"])
    label_key: str = ""  # what label= interpolates; "" = key
    axis: str = "unmodelled actuation delay [s]"
    own_survey: bool = False  # each job surveys the track itself (the survey study)


def _default_studies() -> list[StudyConfig]:
    return [
        StudyConfig(),
        StudyConfig(
            name="gps_correlation",
            key="gps.gm_tau_s",
            values=["[1.0,1.0]", "[10.0,10.0]", "[30.0,30.0]", "[120.0,120.0]"],
            label_key="gps.gm_tau_s.0",
            axis="RTK error correlation time [s]",
        ),
        StudyConfig(
            name="model_mismatch",
            key="vehicle.yaw_inertia_kgm2",
            values=["0.6", "1.2", "2.4"],
            axis="true yaw inertia [kg m^2] (the car assumes 1.2)",
        ),
        StudyConfig(
            name="survey_wander",
            key="people.survey_lateral_sigma_m",
            values=["0.0", "0.15", "0.3"],
            axis="survey lap wander sigma [m]",
            own_survey=True,
        ),
    ]


@dataclass
class SensitivityConfig(WorldConfig):
    """``twopoint sensitivity``: the studies, in the world of ``world=`` (field by default)."""

    out: str = "sensitivity_out"
    track: str = "paper_oval"
    seed: int = 0
    laps: int = 5
    speed: float = 4.0
    n_jobs: int = 2  # joblib processes
    only: list[str] = field(default_factory=list)  # run only these studies (names)
    quick: bool = False  # first and last value of each study only
    studies: list[StudyConfig] = field(default_factory=_default_studies)
    progress: bool = True


@dataclass
class Row:
    study: str
    value: float
    compensation: str
    metrics: dict[str, Any]


def _survey(cfg: SensitivityConfig, out: Path, log: Path) -> Path:
    csv = out / "survey" / "centerline.csv"
    if csv.exists():
        return csv
    sim = out / "survey"
    common = [f"seed={cfg.seed}", f"track={cfg.track}", f"world={cfg.world_name}"]
    rc = run_logged(
        [
            "simulate",
            "scenario=survey",
            "laps=1",
            f"out={sim}",
            "camera.enabled=false",
            "progress=false",
            *common,
        ],
        log,
    ).returncode
    if rc == 0:
        rc = run_logged(["survey", f"bag={sim / 'survey.bag'}", f"out={csv}"], log).returncode
    if rc != 0:
        raise TwopointError(f"sensitivity: the survey failed (see {log})")
    return csv


def _drive_args(cfg: SensitivityConfig, world: str) -> list[str]:
    """The overrides every drive of a study shares."""
    return [
        f"world={world}",
        f"track={cfg.track}",
        f"seed={cfg.seed}",
        f"laps={cfg.laps}",
        f"speed={cfg.speed}",
        "write_bag=false",
        "fail_on_contact=false",
        "progress=false",
    ]


def run_study(
    cfg: SensitivityConfig, study: StudyConfig, centerline: Path, out: Path, log: Path
) -> None:
    """One multirun of ``twopoint drive`` over the study's values x compensation on/off."""
    values = [study.values[0], study.values[-1]] if cfg.quick else list(study.values)
    label = study.label_key or study.key
    args = [
        "drive",
        "-m",
        "hydra/launcher=joblib",
        f"hydra.launcher.n_jobs={cfg.n_jobs}",
        *_drive_args(cfg, cfg.world_name),
        f"centerline={'' if study.own_survey else centerline}",
        f"{study.key}={','.join(values)}",
        f"experiment={','.join(COMPENSATION)}",
        "label=${" + label + "}/${hydra:runtime.choices.experiment}",
        f"out={out / study.name}/job" + "${hydra:job.num}",
    ]
    if run_logged(args, log).returncode != 0:
        raise TwopointError(f"sensitivity: study {study.name} failed (see {log})")


def collect(out: Path, studies: list[StudyConfig]) -> list[Row]:
    """Every job's metrics.json under ``out/<study>/job*/``."""
    rows = []
    for st in studies:
        for m in sorted((out / st.name).glob("job*/metrics.json")):
            data = json.loads(m.read_text())
            value, _, comp = str(data.get("label", "")).partition("/")
            rows.append(Row(st.name, float(value), comp, data))
    return rows


def plot(path: Path, study: StudyConfig, rows: list[Row]) -> None:
    """Mean |lateral error| from the true centerline against the swept value, with/without."""
    fig, ax = plt.subplots(figsize=(6.0, 3.8))
    for comp, style in zip(COMPENSATION, ("o-", "s--"), strict=True):
        pts = sorted(
            (r.value, r.metrics["mean_abs_lateral_error_m"]) for r in rows if r.compensation == comp
        )
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], style, label=comp.replace("_", " "))
    ax.axhline(PAPER_MEAN_M, color="k", lw=0.8, ls=":", label=f"paper (real car) {PAPER_MEAN_M} m")
    ax.set_xlabel(study.axis)
    ax.set_ylabel("mean |lateral error| [m]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(study.name.replace("_", " "))
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _cell(r: Row) -> str:
    m = r.metrics
    e = m["mean_abs_lateral_error_m"]
    return (
        f"{e:.4f}"
        + (f" ({m['boundary_contacts']} contacts)" if m["boundary_contacts"] else "")
        + f", lock {100 * m.get('full_lock_fraction', math.nan):.1f}%"
    )


def _ideal_anchor(cfg: SensitivityConfig, out: Path, log: Path) -> dict[str, Any] | None:
    """The same drive in the ideal world (its own survey), for the report's first table."""
    d = out / "ideal"
    if not (d / "metrics.json").exists():
        run_logged(
            [
                "drive",
                *_drive_args(cfg, "ideal"),
                f"out={d}",
            ],
            log,
        )
    m = d / "metrics.json"
    return json.loads(m.read_text()) if m.exists() else None


def write_report(
    cfg: SensitivityConfig,
    out: Path,
    studies: list[StudyConfig],
    rows: list[Row],
    ideal: dict[str, Any] | None = None,
) -> Path:
    L = [
        "# Sensitivity: the sim-to-real gap",
        "",
        f"World `{cfg.world_name}`, track `{cfg.track}`, {cfg.laps} laps at {cfg.speed} m/s, seed "
        f"{cfg.seed}, TPVDCM (Table I). Mean absolute lateral error from the TRUE centerline [m], "
        "boundary contacts, ticks at full lock; `compensated` = the car-side latency compensation "
        "(online delay fit, servo pre-compensation, prediction through the commanded steering), "
        "`no_compensation` = Table I as the paper gives it. Paper, real car: "
        f"{PAPER_MEAN_M} m.",
        "",
        "## The gap in one table",
        "",
        "| | mean abs lateral error [m] | full lock |",
        "|---|---|---|",
        f"| paper, real AutoRally, ground-truth features | {PAPER_MEAN_M} | n/a |",
    ]
    if ideal:
        L.append(
            f"| ours, ideal world, compensated | {ideal['mean_abs_lateral_error_m']:.4f} | "
            f"{100 * ideal.get('full_lock_fraction', math.nan):.1f}% |"
        )
    base = [r for r in rows if r.study == "delay" and r.value == 0.0]
    for comp, what in zip(
        COMPENSATION, ("compensated", "Table I without any compensation"), strict=True
    ):
        hit = [r for r in base if r.compensation == comp]
        if hit:
            m = hit[0].metrics
            L.append(
                f"| ours, {cfg.world_name} world, {what} | {m['mean_abs_lateral_error_m']:.4f} | "
                f"{100 * m.get('full_lock_fraction', math.nan):.1f}% |"
            )
    for st in studies:
        mine = [r for r in rows if r.study == st.name]
        L += [
            "",
            f"## {st.name.replace('_', ' ')}: {st.axis}",
            "",
            "| value | compensated | no compensation |",
            "|---|---|---|",
        ]
        for v in sorted({r.value for r in mine}):
            cells = []
            for comp in COMPENSATION:
                hit = [r for r in mine if r.value == v and r.compensation == comp]
                cells.append(_cell(hit[0]) if hit else "n/a")
            L.append(f"| {v:g} | {cells[0]} | {cells[1]} |")
        L += ["", f"![{st.name}]({st.name}.png)"]
    path = out / "report.md"
    write_text(path, "\n".join(L) + "\n")
    return path


def run_sensitivity(cfg: SensitivityConfig) -> Path:
    """Run the studies (``only`` selects) and write the report; its path."""
    names = {s.name for s in cfg.studies}
    unknown = [n for n in cfg.only if n not in names]
    if unknown:
        raise TwopointError(f"only={unknown}: no such study; choose from {sorted(names)}")
    studies = [s for s in cfg.studies if not cfg.only or s.name in cfg.only]
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "sensitivity.log"
    centerline = _survey(cfg, out, log)
    for st in studies:
        print(f"[sensitivity] {st.name}: {st.key} = {', '.join(st.values)} ...", flush=True)
        run_study(cfg, st, centerline, out, log)
    ideal = _ideal_anchor(cfg, out, log)
    rows = collect(out, studies)
    for st in studies:
        plot(out / f"{st.name}.png", st, [r for r in rows if r.study == st.name])
    return write_report(cfg, out, studies, rows, ideal)
