"""``train`` and ``evaluate``: a composed training config (DictConfig) -> a Lightning run.

The config follows the lightning-hydra-template shape (configs/train.yaml, configs/eval.yaml):
``data``, ``model``, ``trainer``, ``callbacks``, ``logger`` are ``_target_`` nodes built with
``hydra.utils.instantiate``; ``seed``, ``ckpt_path`` (resume) and ``paths.output_dir`` are plain
values. Nothing here knows a particular model: a model's module saves ``model_name`` and its net
config as hyperparameters (checked on loading) and may offer ``save_examples(dataset, path, n)``
for the evaluation figure; its data module may offer ``use_for_test(split)`` and ``summary()``.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import lightning as L
import torch
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from lightning.pytorch.utilities.exceptions import SIGTERMException
from omegaconf import DictConfig, OmegaConf, open_dict

from twopoint.atomic import write_json
from twopoint.errors import TwopointError
from twopoint.models.common.checkpoints import (
    AtomicCheckpointIO,
    check_compatible,
    load_checkpoint,
)
from twopoint.models.common.preempt import (
    CheckpointOnSigterm,
    SignalsAtStepBoundary,
    TrainingInterrupted,
)


def build(node: DictConfig | None, what: str, **kwargs: Any) -> Any:
    """``instantiate(node, **kwargs)``; a bad value becomes a one-line TwopointError naming ``what``."""
    try:
        return instantiate(node, **kwargs)
    except InstantiationException as exc:
        cause = exc.__cause__
        if isinstance(cause, TwopointError):
            raise cause from None
        text = str(cause or exc).strip().splitlines()
        raise TwopointError(f"{what}: {text[0] if text else type(exc).__name__}") from None


def build_all(node: DictConfig | None, what: str) -> list[Any]:
    """Every ``_target_`` child of ``node`` (callbacks, loggers), in order; [] for null."""
    if not node:
        return []
    return [build(v, f"{what}.{k}") for k, v in node.items() if v is not None and "_target_" in v]


def _metrics(trainer: L.Trainer) -> dict[str, float]:
    return {
        k: float(v)
        for k, v in trainer.callback_metrics.items()
        if torch.is_tensor(v) or isinstance(v, float)
    }


def set_threads(cfg: DictConfig) -> None:
    """``torch.set_num_threads(cfg.threads)`` where given (null: torch's default, one per core)."""
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))


NET_KEYS = ("channels_last", "compile")  # keys of the trainer configs that are not Lightning's


def trainer_node(cfg: DictConfig) -> tuple[DictConfig, dict[str, Any]]:
    """``cfg.trainer`` without :data:`NET_KEYS` (for ``lightning.Trainer``), and those keys."""
    node = cfg.trainer.copy()
    opts = {}
    with open_dict(node):
        for k in NET_KEYS:
            if k in node:
                opts[k] = node.pop(k)
    return node, opts


def prepare_model(model: L.LightningModule, opts: dict[str, Any]) -> L.LightningModule:
    """``channels_last``: the net's weights and 4-d inputs in NHWC; ``compile``: the net
    compiled in place (``nn.Module.compile``, so the state dict keeps its keys)."""
    net = getattr(model, "net", model)
    if opts.get("channels_last"):
        net.to(memory_format=torch.channels_last)
        net.register_forward_pre_hook(_channels_last_inputs)
    if opts.get("compile"):
        net.compile()
    return model


def _channels_last_inputs(_: torch.nn.Module, args: tuple[Any, ...]) -> tuple[Any, ...]:
    return tuple(
        a.contiguous(memory_format=torch.channels_last)
        if torch.is_tensor(a) and a.dim() == 4
        else a
        for a in args
    )


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit ``cfg.model`` on ``cfg.data`` (resuming ``cfg.ckpt_path``); the summary, also written
    to ``<paths.output_dir>/train_summary.json``. On SIGTERM: ``<out>/checkpoints/last.ckpt``
    saved and :class:`TrainingInterrupted` raised; on a SLURM cluster the requeue signal saves an
    ``hpc_ckpt`` and requeues the job (``twopoint.models.common.preempt``)."""
    out = Path(cfg.paths.output_dir)
    set_threads(cfg)
    if cfg.get("seed") is not None:
        L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    datamodule = build(cfg.data, "data")
    trainer_cfg, net_opts = trainer_node(cfg)
    model = prepare_model(build(cfg.model, "model"), net_opts)
    if cfg.get("ckpt_path"):
        check_compatible(load_checkpoint(cfg.ckpt_path), model, cfg.ckpt_path)
    datamodule.setup("fit")  # a data mistake is reported before the Trainer starts (idempotent)
    on_term = CheckpointOnSigterm(out / "checkpoints" / "last.ckpt")
    on_signal = SignalsAtStepBoundary()
    callbacks = [*build_all(cfg.get("callbacks"), "callbacks"), on_term, on_signal]
    loggers = build_all(cfg.get("logger"), "logger")
    trainer: L.Trainer = build(
        trainer_cfg,
        "trainer",
        callbacks=callbacks,
        logger=loggers or False,
        plugins=[AtomicCheckpointIO()],
    )
    t0 = time.perf_counter()
    try:
        with on_signal.armed(trainer):
            trainer.fit(
                model, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"), weights_only=True
            )
    except SIGTERMException:
        raise TrainingInterrupted(trainer.global_step, on_term.saved, trainer.global_rank) from None
    fit_s = time.perf_counter() - t0
    summary: dict[str, Any] = {
        "model": model.hparams.get("model_name"),
        "global_step": trainer.global_step,
        "global_rank": trainer.global_rank,
        "world_size": trainer.world_size,
        "epochs": trainer.current_epoch,
        "fit_s": round(fit_s, 1),
        "metrics": _metrics(trainer),
        "checkpoints": {},
        "output_dir": str(out),
    }
    if hasattr(datamodule, "summary"):
        summary["data"] = datamodule.summary()
    for cb in trainer.checkpoint_callbacks:  # the best by a monitor; the latest without one
        if isinstance(cb, L.pytorch.callbacks.ModelCheckpoint) and cb.best_model_path:
            summary["checkpoints"]["best" if cb.monitor else "last"] = cb.best_model_path
    if cfg.get("test"):
        best = summary["checkpoints"].get("best") or None
        trainer.test(model, datamodule=datamodule, ckpt_path=best, weights_only=True, verbose=False)
        summary["test"] = dict(getattr(model, "last_metrics", {}))
    if trainer.is_global_zero:
        write_json(out / "train_summary.json", summary)
    return summary


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Score checkpoint ``cfg.ckpt`` on ``cfg.split`` of ``cfg.data``: the metrics, written to
    ``<out>/metrics.json``, and ``<out>/examples.png`` where the model draws one.

    Where the scored runs' manifests note their ``conditions`` (``autolabel conditions=``; the
    corpus notes each run's appearance family), each set of conditions is scored again on its
    own: ``by_conditions`` {conditions: {runs, metrics}} in the result. With
    ``cfg.corruptions`` (names of ``twopoint.models.common.corruptions``) also each corruption at
    each of ``cfg.severities``: ``<out>/robustness.json`` and ``robustness.png``
    (``twopoint.models.common.robustness``)."""
    from twopoint.models.common import robustness

    out = Path(cfg.paths.output_dir)
    names, severities = robustness.plan(cfg)  # a bad name is refused before any work
    set_threads(cfg)
    if cfg.get("seed") is not None:
        L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    model = build(cfg.model, "model")
    ckpt = load_checkpoint(cfg.ckpt)
    check_compatible(ckpt, model, cfg.ckpt)
    model.load_state_dict(ckpt["state_dict"])
    t0 = time.perf_counter()
    metrics, datamodule, trainer = _test(cfg, model, build(cfg.data, "data"), str(cfg.split))
    result: dict[str, Any] = {
        "model": model.hparams.get("model_name"),
        "ckpt": str(cfg.ckpt),
        "global_step": ckpt.get("global_step"),
        "split": cfg.split,
        "metrics": metrics,
        "eval_s": round(time.perf_counter() - t0, 1),
    }
    counts = getattr(model, "last_detection_metrics", None)  # the detector's: frames, boxes, TPs
    if counts is not None:
        result["counts"] = {
            k: int(getattr(counts, k)) for k in ("images", "truths", "detections", "true_positives")
        }
    if hasattr(datamodule, "summary"):
        result["data"] = datamodule.summary()
    groups = _runs_by_conditions(datamodule)
    if groups:
        result["by_conditions"] = {}
        for name, runs in groups.items():
            again = build(cfg.data, "data", **_only_runs(cfg.data, runs))
            result["by_conditions"][name] = {
                "runs": [r.name for r in runs],
                "metrics": _test(cfg, model, again, "all")[0],
            }
    if trainer.is_global_zero:
        if hasattr(model, "save_examples") and cfg.get("examples", 0):
            model.eval()
            path = out / "examples.png"
            model.save_examples(datamodule.datasets["test"], path, int(cfg.examples))
            result["examples_png"] = str(path)
        write_json(out / "metrics.json", result)
    if names:
        rob = robustness.run(
            trainer, model, datamodule, result["metrics"], names, severities, int(cfg.seed or 0)
        )
        rob.update({k: result[k] for k in ("model", "ckpt", "global_step", "split")})
        if trainer.is_global_zero:
            keys = robustness.headline(result["model"], result["metrics"])
            result["robustness_json"] = str(robustness.write(rob, out))
            title = f"{result['model']} {Path(str(cfg.ckpt)).name} on {cfg.split}"
            result["robustness_png"] = str(
                robustness.plot(rob, keys, out / "robustness.png", title)
            )
            result["robustness_table"] = robustness.table(rob, keys)
    return result


def _test(
    cfg: DictConfig, model: L.LightningModule, datamodule: Any, split: str
) -> tuple[dict[str, float], Any, L.Trainer]:
    """``model``'s test metrics on ``split`` of ``datamodule`` (set up here), the module and
    the trainer that scored it."""
    if hasattr(datamodule, "use_for_test"):
        datamodule.use_for_test(split)
    datamodule.setup("test")
    trainer: L.Trainer = build(
        trainer_node(cfg)[0], "trainer", callbacks=[], logger=False, enable_checkpointing=False
    )
    if hasattr(model, "last_metrics"):
        model.last_metrics = {}
    trainer.test(model, datamodule=datamodule, verbose=False)
    return dict(getattr(model, "last_metrics", {})) or _metrics(trainer), datamodule, trainer


def _runs_by_conditions(datamodule: Any) -> dict[str, list[Path]]:
    """The scored runs grouped by their manifests' ``conditions``, where any run notes some
    (sorted by name; runs noting none under ``""``); {} where none does or the module cannot
    name its test runs (a shard corpus)."""
    import json

    paths = getattr(datamodule, "test_run_paths", lambda: [])()
    groups: dict[str, list[Path]] = {}
    for p in paths:
        try:
            cond = json.loads((Path(p) / "manifest.json").read_text()).get("conditions") or ""
        except (OSError, ValueError, AttributeError):
            cond = ""
        groups.setdefault(str(cond), []).append(Path(p))
    if set(groups) <= {""}:
        return {}
    return dict(sorted(groups.items()))


def _only_runs(data: DictConfig, runs: list[Path]) -> dict[str, Any]:
    """Overrides of the data node that make it read just ``runs``."""
    over: dict[str, Any] = {"dirs": [str(r) for r in runs]}
    for key in ("train_runs", "val_runs", "test_runs"):
        if key in data:
            over[key] = None
    return over


def table(metrics: dict[str, float]) -> str:
    """The metrics as a two-column text table (median and mean side by side where both exist)."""
    rows: list[tuple[str, str, str]] = []
    seen = set()
    for k, v in metrics.items():
        base = k.removesuffix("_median").removesuffix("_mean")
        if base != k:
            if base in seen:
                continue
            seen.add(base)
            med = metrics.get(f"{base}_median", math.nan)
            mean = metrics.get(f"{base}_mean", math.nan)
            rows.append((base, f"{med:.4f}", f"{mean:.4f}"))
        else:
            rows.append((k, f"{v:.4f}", ""))
    w = max([len(r[0]) for r in rows] + [6])
    lines = [f"{'metric':<{w}}  {'value/median':>12}  {'mean':>10}", "-" * (w + 26)]
    lines += [f"{a:<{w}}  {b:>12}  {c:>10}" for a, b, c in rows]
    return "\n".join(lines)


CONDITION_COLUMNS = (
    "score",
    "theta_near_deg_median",
    "theta_far_deg_median",
    "recall",
    "precision",
    "iou",
    "ap50",
)


def conditions_table(by: dict[str, dict[str, Any]]) -> str:
    """``evaluate``'s ``by_conditions`` as one row per set of conditions (its runs and the
    headline metrics the model reports)."""
    cols = [c for c in CONDITION_COLUMNS if any(c in g["metrics"] for g in by.values())]
    w = max([len(k or "(none)") for k in by] + [10])
    widths = [max(len(c), 8) for c in cols]
    lines = [
        f"{'conditions':<{w}}  {'runs':>4}  "
        + "  ".join(f"{c:>{n}}" for c, n in zip(cols, widths, strict=True))
    ]
    lines.append("-" * len(lines[0]))
    for name, g in by.items():
        vals = "  ".join(
            f"{g['metrics'].get(c, math.nan):>{n}.4f}" for c, n in zip(cols, widths, strict=True)
        )
        lines.append(f"{name or '(none)':<{w}}  {len(g['runs']):>4}  {vals}")
    return "\n".join(lines)


def config_yaml(cfg: DictConfig) -> str:
    """The composed config as YAML (interpolations left as written)."""
    return OmegaConf.to_yaml(cfg)


EXPORT_FORMATS = {".onnx": "onnx", ".weights": "darknet"}


def export_format(cfg: DictConfig) -> str:
    """``cfg.format``, or the one ``cfg.out``'s suffix names (``.onnx``, ``.weights``)."""
    fmt = cfg.get("format")
    suffix = Path(str(cfg.out)).suffix
    if fmt:
        if fmt not in EXPORT_FORMATS.values():
            raise TwopointError(f"format={fmt}: expected onnx or darknet")
        if fmt == "onnx" and suffix != ".onnx":
            raise TwopointError(f"out={cfg.out}: an ONNX export is named <name>.onnx")
        return str(fmt)
    if suffix not in EXPORT_FORMATS:
        raise TwopointError(
            f"out={cfg.out}: cannot tell the format from the suffix {suffix or '(none)'}; "
            "name it <name>.onnx or <name>.weights, or give format=onnx|darknet"
        )
    return EXPORT_FORMATS[suffix]


def export(cfg: DictConfig) -> list[Path]:
    """Write checkpoint ``cfg.ckpt`` of ``cfg.model`` as ``cfg.format`` to ``cfg.out``; the files.

    The net is built as the checkpoint's hyperparameters say (a YOLOv2's cfg, classes and input
    size; the lane net's config), over the keys ``cfg.model`` has. ``format`` (default from the
    suffix of ``out``):

    - ``darknet`` (YOLOv2): ``<name>.weights`` and the re-headed ``<name>.cfg`` beside it;
    - ``onnx`` (both models): ``out`` (``twopoint.models.common.onnx_export``: parity with torch
      checked on frames of the autolabel run ``cfg.frames``, or seeded noise without one);
      ``quantize=int8`` also writes ``<stem>.int8.onnx`` calibrated on run ``cfg.calib``.
    """
    fmt = export_format(cfg)
    model = build(cfg.model, "model")
    ckpt = load_checkpoint(cfg.ckpt)
    hp = ckpt.get("hyper_parameters")
    if isinstance(hp, dict) and hp.get("model_name") == model.hparams.get("model_name"):
        shape = {
            k: v for k, v in hp.items() if k in cfg.model and k not in ("_target_", "_partial_")
        }
        if shape:
            model = build(cfg.model, "model", **shape)
    check_compatible(ckpt, model, cfg.ckpt)
    model.load_state_dict(ckpt["state_dict"])
    name = model.hparams.get("model_name")
    if fmt == "darknet":
        if name != "yolov2":
            raise TwopointError(f"format=darknet exports model=yolov2, not model={name}")
        from twopoint.models.yolov2.export import export_darknet

        res = export_darknet(model, cfg.out)
        return [res.weights, res.cfg]
    return _export_onnx(cfg, model, hp if isinstance(hp, dict) else None)


def _export_onnx(
    cfg: DictConfig, model: L.LightningModule, hparams: dict[str, Any] | None
) -> list[Path]:
    """``format=onnx``: the float32 file and, with ``quantize=int8``, the int8 one beside it."""
    from twopoint.models.common.onnx_export import export_onnx, read_run_frames

    quantize = cfg.get("quantize")
    if quantize not in (None, "int8"):
        raise TwopointError(f"quantize={quantize}: expected int8 (or leave it out)")
    if quantize and not cfg.get("calib"):
        raise TwopointError("quantize=int8 needs calib=<autolabel run dir> (calibration frames)")
    for key in ("frames", "calib"):
        if cfg.get(key) and not Path(str(cfg[key])).is_dir():
            raise TwopointError(f"{key}={cfg[key]}: no such autolabel run directory")
    frames = (
        read_run_frames(cfg.frames, int(cfg.get("parity_frames", 16)))
        if cfg.get("frames")
        else None
    )
    out = Path(str(cfg.out))
    res = export_onnx(model, out, frames, hparams=hparams)
    paths = [res.path]
    if quantize:
        from twopoint.models.common.onnx_quantize import quantize_int8

        q = out.with_name(f"{out.stem}.int8.onnx")
        quantize_int8(out, q, str(cfg.calib), int(cfg.get("calib_frames", 200)))
        paths.append(q)
    return paths
