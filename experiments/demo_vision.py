"""The demo's experiments 2 and 3: corpus -> both networks -> ONNX -> bundle -> vision drives.

Every stage is the public command it stands for (``twopoint corpus``, ``train``, ``export``,
``bundle build``, ``drive mode=lanecost|follow``), run in a subprocess with its output in
``demo.log``. Layout under the demo's ``out``: ``data/`` (the corpus: ``data/<track>/{survey,runs,
data}``), ``train/<model>/`` (checkpoints, logs), ``export/`` (the ONNX files), ``bundle/`` (what
the drives ran), ``drive_lanecost/``, ``drive_follow/``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from twopoint.errors import TwopointError
from twopoint.experiments.cli_runs import run_or_raise
from twopoint.experiments.demo_calibration import CarCalibration, calibrates

VISION_STAGES = (
    "corpus",
    "train lanecost",
    "train yolov2",
    "export",
    "bundle",
    "drive lanecost",
    "drive follow",
)


def _list(v: list[Any]) -> str:
    return "[" + ",".join(str(x) for x in v) + "]"


def _summary(train_dir: Path) -> dict[str, Any]:
    path = train_dir / "train_summary.json"
    if not path.is_file():
        raise TwopointError(f"{path}: the training run left no summary")
    return json.loads(path.read_text())


def run_vision_stages(
    cfg: Any, out: Path, runner: Any, centerline: Path, log: Path, cal: CarCalibration
) -> None:
    """Append the vision stages to ``runner`` (see the module docstring); ``cal``: the car's
    calibration (the labels', the bundle's camera and vehicle model), empty for the nominal car."""
    car = [f"car_id={cfg.car_id}"]
    labels_cam = [f"intrinsics={cal.camera_info}", f"extrinsics={cal.extrinsics}"]
    prog = "true" if cfg.progress else "false"
    data_root = out / "data"
    runs = data_root / cfg.track / "data"
    train = out / "train"
    export = out / "export"
    bundle = out / "bundle"
    w, h = (int(v) for v in cfg.yolov2_size)

    def corpus() -> dict[str, Any]:
        run_or_raise(
            [
                "corpus",
                f"out={data_root}",
                f"track={cfg.track}",
                f"seeds={_list(cfg.corpus_seeds)}",
                f"val_seeds={_list(cfg.corpus_val_seeds)}",
                f"scenarios={_list(cfg.corpus_scenarios)}",
                f"appearances={_list(cfg.corpus_appearances)}",
                f"laps={cfg.corpus_laps}",
                f"sim_world={cfg.world_name}",
                f"centerline={centerline.resolve()}",  # the demo's own survey, not a second one
                f"sim_overrides=['car_id={cfg.car_id}']",
                *(labels_cam if cal.camera_info else []),
            ],
            log,
        )
        dirs = sorted(p.name for p in runs.iterdir() if (p / "manifest.json").is_file())
        frames = sum(
            json.loads((runs / d / "manifest.json").read_text())["counts"]["labelled"] for d in dirs
        )
        return {"runs": dirs, "frames": frames}

    calibrated = calibrates(cfg)
    runner.run("corpus", corpus, needs=("calibrate camera",) if calibrated else ())

    def fit(model: str, steps: int, extra: list[str]) -> dict[str, Any]:
        d = train / model
        run_or_raise(
            [
                "train",
                f"model={model}",
                f"data.dirs=[{runs}]",
                f"trainer.max_steps={steps}",
                f"trainer.val_check_interval={steps}",
                "trainer.num_sanity_val_steps=0",
                f"threads={cfg.threads}",
                f"seed={cfg.seed}",
                f"out={d}",
                "force=true",  # a stage rerun starts over (train refuses a run already there)
                *extra,
            ],
            log,
        )
        s = _summary(d)
        return {
            "metrics": s["metrics"],
            "ckpt": s["checkpoints"].get("last") or s["checkpoints"]["best"],
            "fit_s": s["fit_s"],
            "data": s.get("data", {}),
        }

    runner.run("train lanecost", lambda: fit("lanecost", cfg.lanecost_steps, []), needs=("corpus",))
    size = [f"model.width={w}", f"model.height={h}", f"model.cfg={cfg.yolov2_cfg}"]
    runner.run("train yolov2", lambda: fit("yolov2", cfg.yolov2_steps, size), needs=("corpus",))

    def do_export() -> dict[str, Any]:
        export.mkdir(parents=True, exist_ok=True)
        done = sorted(p for p in runs.iterdir() if (p / "manifest.json").is_file())
        solo = [p for p in done if p.name.startswith("solo")]
        frames = [f"frames={(solo or done)[-1]}"] if done else []
        res = {}
        for model in ("lanecost", "yolov2"):  # each net as its checkpoint says (cfg, size)
            ckpt = runner.get(f"train {model}")["ckpt"]
            onnx = export / f"{model}.onnx"
            run_or_raise(["export", f"model={model}", f"ckpt={ckpt}", f"out={onnx}", *frames], log)
            res[model] = str(onnx)
        return res

    runner.run("export", do_export, needs=("train lanecost", "train yolov2"))

    def do_bundle() -> dict[str, Any]:
        ex = runner.get("export")
        scen = "solo" if "solo" in cfg.corpus_scenarios else "follow"
        bag = runs.parent / "runs" / f"{scen}_s{cfg.corpus_seeds[0]}" / f"{scen}.bag"
        # the camera the nets learnt (the corpus's: calibrated, or the bag's nominal one)
        camera = (
            [f"camera_info={cal.camera_info}", f"extrinsics={cal.extrinsics}", "trained_on=self"]
            if cal.camera_info
            else [f"bag={bag}"]
        )
        run_or_raise(
            [
                "bundle",
                "build",
                f"lanecost={ex['lanecost']}",
                f"detector={ex['yolov2']}",
                *camera,
                *([f"vehicle_file={cal.vehicle}"] if cal.vehicle else []),
                f"speed={cfg.speed}",
                f"out={bundle}",
                "tar=true",
                "force=true",
            ],
            log,
        )
        return {"bundle": str(bundle)}

    runner.run(
        "bundle", do_bundle, needs=("export", "calibrate vehicle") if calibrated else ("export",)
    )

    def drive(mode: str) -> dict[str, Any]:
        d = out / f"drive_{mode}"
        run_or_raise(
            [
                "drive",
                f"mode={mode}",
                f"bundle={bundle}",
                *car,
                f"laps={cfg.laps}",
                f"speed={cfg.speed}",
                f"track={cfg.track}",
                f"centerline={centerline}",
                f"seed={cfg.seed}",
                f"out={d}",
                f"world={cfg.world_name}",
                f"progress={prog}",
                *cfg.drive_overrides,
            ],
            log,
        )
        return json.loads((d / "metrics.json").read_text()) | {"dir": str(d)}

    runner.run("drive lanecost", lambda: drive("lanecost"), needs=("bundle", "survey"))
    runner.run("drive follow", lambda: drive("follow"), needs=("bundle", "survey"))
