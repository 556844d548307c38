"""A labelled corpus from the simulator in one command: ``twopoint corpus``.

``twopoint corpus track=paper_oval seeds=[1,2,3] val_seeds=[4] test_seeds=[5] scenarios=[solo,follow]``
surveys the track once (a person's survey lap, ``twopoint survey``) and then runs one Hydra multirun
of ``twopoint corpus run`` on the joblib launcher (or, with ``hydra/launcher=submitit_slurm``,
through sbatch), one job per (seed, scenario): ``simulate`` ->
``localize`` (batch, each bag of the run) -> ``autolabel`` with the surveyed centerline. Each job
is idempotent (finished stages are kept), writes its own log, and a failed run fails alone.

Layout under ``out/<track>/``::

    survey/centerline.csv         the surveyed centerline every run is labelled against
    runs/<scenario>_s<seed>/       bags, poses (<bag>_poses.tum/.json/.bag), corpus.log
    data/<scenario>_s<seed>/       the autolabel dataset directory (manifest says the split)

Seeds draw everything a real run differs by (the car, the lighting, the GPS episodes, ...).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from twopoint.autolabel.dataset import MANIFEST, is_finished
from twopoint.errors import TwopointError
from twopoint.experiments.cli_runs import _HYDRA_HINT, run_logged, run_or_raise
from twopoint.sim.appearance import check_families, family_of_seed

SCENARIOS = ("solo", "follow")


@dataclass
class CorpusRunConfig:
    """``twopoint corpus run``: one simulated run, localized and labelled."""

    track: str = "paper_oval"
    seed: int = 1
    scenario: str = "solo"  # solo | follow
    laps: float = 5.0
    sim_world: str = "field"  # the simulator's world=<ideal|field>
    split: str = "train"
    centerline: str = "???"
    out: str = "corpus"  # the corpus root; this run goes to <out>/<track>/{runs,data}/<name>
    stride: int = 1  # label every n-th frame
    sim_overrides: list[str] = field(default_factory=list)  # more `twopoint simulate` overrides
    # the appearance families (configs/appearance/): this run's is the seed's turn among them
    appearances: list[str] = field(default_factory=lambda: ["clean"])
    # the car's calibration the labels use (twopoint calibrate camera's camera_info.yaml and
    # extrinsics.yaml); "": the bag's CameraInfo and the packaged AutoRally mount
    intrinsics: str = ""
    extrinsics: str = ""


@dataclass
class CorpusConfig:
    """``twopoint corpus``: survey once, then every (seed, scenario) run as one multirun."""

    track: str = "paper_oval"
    seeds: list[int] = field(default_factory=lambda: [1, 2])
    val_seeds: list[int] = field(default_factory=list)
    test_seeds: list[int] = field(default_factory=list)
    scenarios: list[str] = field(default_factory=lambda: ["solo", "follow"])
    laps: float = 5.0
    sim_world: str = "field"  # the simulator's world=<ideal|field>
    survey_seed: int = 0
    survey_laps: float = 5.0  # the person's survey laps, averaged by `twopoint survey`
    # a surveyed centerline CSV (`twopoint survey`'s) to label every run against: no survey is
    # run (`twopoint demo` passes the one it surveyed); empty: survey the track first
    centerline: str = ""
    out: str = "corpus"
    stride: int = 1
    n_jobs: int = 2  # joblib processes
    sim_overrides: list[str] = field(default_factory=list)  # e.g. ["car_id=3"]
    # the appearance families of the training and validation runs (training families only; the
    # seeds take turns among them), and of the test runs (empty: the same)
    appearances: list[str] = field(default_factory=lambda: ["clean"])
    test_appearances: list[str] = field(default_factory=list)
    # the labels' camera calibration (as corpus run's); "": the nominal AutoRally camera
    intrinsics: str = ""
    extrinsics: str = ""


def run_name(scenario: str, seed: int) -> str:
    return f"{scenario}_s{seed}"


def corpus_run(cfg: CorpusRunConfig) -> Path:
    """simulate -> localize -> autolabel of one run; the dataset directory."""
    if cfg.scenario not in SCENARIOS:
        raise TwopointError(
            f"scenario={cfg.scenario}: a corpus run is one of {', '.join(SCENARIOS)}"
        )
    check_families("appearances", list(cfg.appearances), training=cfg.split != "test")
    name = run_name(cfg.scenario, cfg.seed)
    family = family_of_seed(list(cfg.appearances), cfg.seed)
    root = Path(cfg.out) / cfg.track
    run_dir, data = root / "runs" / name, root / "data" / name
    if is_finished(data):
        _check_split(data, cfg.split)
        return data
    run_dir.mkdir(parents=True, exist_ok=True)
    log = run_dir / "corpus.log"
    bags = ["follow.bag", "follow_lead.bag"] if cfg.scenario == "follow" else ["solo.bag"]
    if not all((run_dir / b).is_file() for b in bags):
        run_or_raise(
            [
                "simulate",
                f"scenario={cfg.scenario}",
                f"track={cfg.track}",
                f"laps={cfg.laps}",
                f"seed={cfg.seed}",
                f"world={cfg.sim_world}",
                f"appearance={family}",
                f"out={run_dir}",
                "progress=false",
                *cfg.sim_overrides,
            ],
            log,
        )
    for b in bags:
        stem = run_dir / f"{Path(b).stem}_poses"
        if not stem.with_suffix(".tum").is_file():
            run_or_raise(
                [
                    "localize",
                    f"bag={run_dir / b}",
                    f"out={stem}",
                    "mode=batch",
                    "estimator.progress=false",
                ],
                log,
            )
    args = [
        "autolabel",
        f"bag={run_dir / bags[0]}",
        f"poses={run_dir / (Path(bags[0]).stem + '_poses.tum')}",
        f"centerline={cfg.centerline}",
        f"out={data}",
        f"split={cfg.split}",
        f"stride={cfg.stride}",
        f"conditions={family}",
        "progress=false",
    ]
    if cfg.scenario == "follow":
        args += [f"lead_bag={run_dir / bags[1]}", f"lead_poses={run_dir / 'follow_lead_poses.tum'}"]
    args += [
        f"{k}={v}" for k, v in (("intrinsics", cfg.intrinsics), ("extrinsics", cfg.extrinsics)) if v
    ]
    run_or_raise(args, log)
    return data


def _check_split(data: Path, split: str) -> None:
    """TwopointError unless the finished run ``data`` was labelled as ``split``."""
    try:
        have = json.loads((data / MANIFEST).read_text()).get("split")
    except (OSError, ValueError, AttributeError):
        have = None
    if have != split:
        raise TwopointError(
            f"{data}: a finished run labelled split={have}, this corpus asks for split={split} "
            "(seeds moved between seeds/val_seeds/test_seeds?); move it away or use another out="
        )


def _check_corpus(cfg: CorpusConfig) -> None:
    """Everything :func:`make_corpus` can refuse before its survey: scenarios, seeds that sit
    in two splits, the job count, finished runs of another split."""
    bad = [s for s in cfg.scenarios if s not in SCENARIOS]
    if bad:
        raise TwopointError(f"scenarios: {', '.join(bad)} not in {', '.join(SCENARIOS)}")
    lists = {"seeds": cfg.seeds, "val_seeds": cfg.val_seeds, "test_seeds": cfg.test_seeds}
    names = list(lists)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            both = sorted(set(lists[a]) & set(lists[b]))
            if both:
                raise TwopointError(f"seed {both[0]} is in {a} and {b}: a run belongs to one split")
    if cfg.n_jobs == 0:
        raise TwopointError("n_jobs=0: the joblib processes, at least 1 (or -1: one per core)")
    check_families("appearances", list(cfg.appearances), training=True)
    if cfg.test_appearances:
        check_families("test_appearances", list(cfg.test_appearances), training=False)
    root = Path(cfg.out) / cfg.track
    for seed in dict.fromkeys([*cfg.seeds, *cfg.val_seeds, *cfg.test_seeds]):
        for sc in cfg.scenarios:
            data = root / "data" / run_name(sc, seed)
            if is_finished(data):
                _check_split(data, _split_of(seed, cfg))


def _families(cfg: CorpusConfig, split: str) -> str:
    """The ``appearances=[...]`` of a split's runs."""
    names = cfg.test_appearances if split == "test" and cfg.test_appearances else cfg.appearances
    return "[" + ",".join(names) + "]"


def _split_of(seed: int, cfg: CorpusConfig) -> str:
    return "val" if seed in cfg.val_seeds else "test" if seed in cfg.test_seeds else "train"


def check_corpus(cfg: CorpusConfig) -> None:
    """Every value the survey and the runs will use, checked before the survey starts."""
    from twopoint.outputs import check_parent_writable
    from twopoint.sim.tracks import load_track

    for key in ("laps", "survey_laps"):
        if not getattr(cfg, key) > 0:
            raise TwopointError(f"{key}={getattr(cfg, key)}: must be positive")
    if cfg.stride < 1:
        raise TwopointError(f"stride={cfg.stride}: must be at least 1")
    if cfg.sim_world not in ("ideal", "field"):
        raise TwopointError(f"sim_world={cfg.sim_world}: choose ideal or field")
    load_track(cfg.track)  # a bad name or CSV, in one line
    if cfg.centerline:
        load_track(cfg.centerline)  # missing or malformed: one line naming it
    for key in ("intrinsics", "extrinsics"):
        if getattr(cfg, key) and not Path(getattr(cfg, key)).is_file():
            raise TwopointError(f"{key}={getattr(cfg, key)}: no such file")
    root = Path(cfg.out) / cfg.track
    check_parent_writable(root / "survey")
    if root.exists() and not root.is_dir():
        raise TwopointError(f"out={cfg.out}: {root} is a file, not a directory")
    _check_corpus(cfg)


def _launcher(n_jobs: int) -> list[str]:
    """The runs' launcher: ``twopoint corpus hydra/launcher=submitit_slurm hydra.launcher.<key>=...``
    sends them through sbatch with those settings; otherwise joblib with ``n_jobs`` processes."""
    from hydra.core.hydra_config import HydraConfig

    if HydraConfig.initialized():
        hc = HydraConfig.get()
        choice = hc.runtime.choices.get("hydra/launcher")
        if choice and choice.startswith("submitit"):
            given = [o for o in hc.overrides.hydra if o.startswith("hydra.launcher.")]
            return [f"hydra/launcher={choice}", *given]
    return ["hydra/launcher=joblib", f"hydra.launcher.n_jobs={n_jobs}"]


def make_corpus(cfg: CorpusConfig) -> list[Path]:
    """Survey the track, then label every (seed, scenario) run; the dataset directories."""
    check_corpus(cfg)
    seeds = list(dict.fromkeys([*cfg.seeds, *cfg.val_seeds, *cfg.test_seeds]))
    if not seeds or not cfg.scenarios:
        raise TwopointError("seeds= and scenarios= must not be empty")
    if cfg.survey_seed in seeds:
        raise TwopointError(f"survey_seed={cfg.survey_seed} is also a run seed; pick another")
    root = Path(cfg.out) / cfg.track
    survey = root / "survey"
    root.mkdir(parents=True, exist_ok=True)
    log = root / "corpus.log"
    centerline = Path(cfg.centerline) if cfg.centerline else survey / "centerline.csv"
    if not centerline.is_file():
        survey.mkdir(parents=True, exist_ok=True)
        if not (survey / "survey.bag").is_file():
            run_or_raise(
                [
                    "simulate",
                    "scenario=survey",
                    f"track={cfg.track}",
                    f"seed={cfg.survey_seed}",
                    f"laps={cfg.survey_laps}",
                    f"world={cfg.sim_world}",
                    "camera.enabled=false",  # the survey reads poses only
                    f"out={survey}",
                    "progress=false",
                    *cfg.sim_overrides,
                ],
                log,
            )
        run_or_raise(["survey", f"bag={survey / 'survey.bag'}", f"out={centerline}"], log)
    # one job per (seed, scenario); the split follows the seed
    jobs = [(seed, sc) for seed in seeds for sc in cfg.scenarios]
    for split in ("train", "val", "test"):
        these = [s for s in seeds if _split_of(s, cfg) == split]
        if not these:
            continue
        args = [
            "corpus run",
            "-m",
            f"seed={','.join(str(s) for s in these)}",
            f"scenario={','.join(cfg.scenarios)}",
            f"track={cfg.track}",
            f"laps={cfg.laps}",
            f"sim_world={cfg.sim_world}",
            f"split={split}",
            f"centerline={centerline.resolve()}",
            f"out={Path(cfg.out).resolve()}",
            f"stride={cfg.stride}",
            f"appearances={_families(cfg, split)}",
            *_launcher(cfg.n_jobs),
            f"hydra.sweep.dir={root.resolve()}",  # its multirun.yaml beside the runs
            "hydra.sweep.subdir=.",
        ]
        if cfg.sim_overrides:  # quoted: an element holds "=" (car_id=3)
            quoted = ",".join("'" + o.replace("'", "\\'") + "'" for o in cfg.sim_overrides)
            args.append(f"sim_overrides=[{quoted}]")
        for key in ("intrinsics", "extrinsics"):
            if getattr(cfg, key):
                args.append(f"{key}={Path(getattr(cfg, key)).resolve()}")
        r = run_logged(args[0].split() + args[1:], log)  # failed runs are found below, by name
        if r.returncode != 0 and not any(
            (root / "runs" / run_name(sc, s)).is_dir() for s in these for sc in cfg.scenarios
        ):  # the multirun itself failed (its launcher, its config): no run even started
            lines = [
                ln for ln in r.stderr.strip().splitlines() if ln and not ln.startswith(_HYDRA_HINT)
            ]
            why = lines[-1].strip() if lines else f"exit {r.returncode}"
            raise TwopointError(
                f"the multirun of the {split} runs failed to start: {why} (see {log})"
            )
    done = [root / "data" / run_name(sc, seed) for seed, sc in jobs]
    missing = [d for d in done if not is_finished(d)]
    if missing:
        raise TwopointError(
            f"{len(missing)} of {len(done)} corpus runs failed ({', '.join(d.name for d in missing)}); "
            f"see {log} and <run>/corpus.log"
        )
    return done
