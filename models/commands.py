"""The training commands: ``twopoint train`` and ``twopoint eval`` (thin Hydra mains).

Unlike the other commands these compose a plain DictConfig (configs/train.yaml, configs/eval.yaml:
``_target_`` nodes for ``hydra.utils.instantiate``, the lightning-hydra-template shape) rather than
a dataclass schema, so they get their own decorator, :func:`dict_command`, on the app every
command shares (``twopoint.app.hydra_app``): the overrides are composed before Hydra runs (an
unknown key, a bad value, a missing option, a missing ``???`` value end in one line), a
TwopointError or OSError raised by the run ends as ``twopoint <command>: error: <one line>`` and
exit 2, and under ``-m`` a failed job fails alone.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any

from omegaconf import DictConfig, OmegaConf

from twopoint.app import hydra_app, hydra_command
from twopoint.errors import TwopointError


def _missing(node: DictConfig, prefix: str = "") -> list[str]:
    """Keys left ``???`` (without resolving interpolations: ``${hydra:...}`` resolves only in a job)."""
    out = []
    for k in node.keys():
        full = f"{prefix}{k}"
        if OmegaConf.is_missing(node, k):
            out.append(full)
        elif OmegaConf.is_interpolation(node, k):
            continue
        else:
            child = node._get_node(k)
            if isinstance(child, DictConfig):
                out += _missing(child, f"{full}.")
    return out


def _require_values(dcfg: DictConfig) -> None:
    """TwopointError naming every key left ``???``."""
    missing = sorted(_missing(dcfg))
    if missing:
        names = " and ".join(f"{k}=" for k in missing)
        raise TwopointError(f"{names} {'is' if len(missing) == 1 else 'are'} required")


def _check(dcfg: DictConfig, require_values: bool) -> None:
    """The check of a composed command line before Hydra runs: no ``???`` left (unless --cfg)."""
    if require_values:
        _require_values(dcfg)


def _argv_for_ddp_children(word: str) -> None:
    """Let Lightning's DDP launcher re-run this command: it starts each extra process as
    ``python -m <__main__> <sys.argv[1:]>`` (or ``python <sys.argv[0]> ...``), so put the command
    word back, which ``twopoint.cli`` took out of ``sys.argv``."""
    import __main__

    if not sys.argv or sys.argv[0] != f"twopoint {word}":
        return  # not started by the twopoint console script (a test, a library caller)
    spec = getattr(__main__, "__spec__", None)
    script = sys.argv[0] if spec is not None else getattr(__main__, "__file__", sys.argv[0])
    sys.argv = [script, word, *sys.argv[1:]]


def dict_command(name: str) -> Any:
    """Turn ``fn(cfg: DictConfig)`` into the Hydra app of ``configs/<name>.yaml`` with the
    one-line error boundary (module docstring; ``twopoint.app.hydra_app``)."""

    def decorate(fn: Any) -> Any:
        def run(dcfg: DictConfig) -> Any:
            _require_values(dcfg)
            _argv_for_ddp_children(name)
            return fn(dcfg)

        return hydra_app(name, f"twopoint {name}", fn, run=run, check=_check)

    return decorate


@dict_command("train")
def train_main(cfg: DictConfig) -> None:
    """Train a model (``model=lanecost``) on autolabel runs; print where it went."""
    from twopoint.models.common.preempt import TrainingInterrupted
    from twopoint.models.common.run import table, train

    try:
        summary = train(cfg)
    except TrainingInterrupted as exc:  # SIGTERM: a resumable checkpoint, exit 128 + 15
        if exc.rank == 0:
            print(f"twopoint train: {exc}", file=sys.stderr, flush=True)
        raise SystemExit(143) from None
    if int(summary.get("global_rank", 0)) != 0:
        return
    data = summary.get("data") or {}
    for split, d in data.items():
        if d["frames"] is not None:
            print(f"{split}: {d['frames']} frames of {len(d['runs'])} runs")
    print(f"{summary['model']}: {summary['global_step']} steps in {summary['fit_s']} s")
    val = {k.removeprefix("val/"): v for k, v in summary["metrics"].items() if k.startswith("val/")}
    if val:
        print(table(val))
    for k, v in summary["checkpoints"].items():
        if v:
            print(f"{k} checkpoint: {v}")
    print(f"-> {summary['output_dir']}")


@dict_command("eval")
def eval_main(cfg: DictConfig) -> None:
    """Score a checkpoint on a split: a metrics table, metrics.json and examples.png."""
    from pathlib import Path

    from twopoint.models.common.run import evaluate, table

    res = evaluate(cfg)
    test = (res.get("data") or {}).get("test") or {}
    print(
        f"{res['model']} step {res['global_step']} on {test.get('frames')} frames of {len(test.get('runs', []))} runs ({cfg.split})"
    )
    print(table(res["metrics"]))
    out = Path(cfg.paths.output_dir)
    print(
        f"-> {out / 'metrics.json'}" + (f", {res['examples_png']}" if "examples_png" in res else "")
    )


@dict_command("export")
def export_main(cfg: DictConfig) -> None:
    """A trained checkpoint in another format: ``model=yolov2 format=darknet out=<name>.weights``."""
    from twopoint.models.common.run import export

    for path in export(cfg):
        print(path)


@dataclass
class PackConfig:
    """``twopoint corpus pack``: autolabel runs -> WebDataset-style tar shards and a manifest."""

    dirs: list[str] = field(default_factory=lambda: ["???"])  # runs or parents of runs
    out: str = "???"  # the shard directory (must not exist)
    shard_mb: float = 256.0  # a shard is closed past this size
    shard_samples: int = 10_000  # or past this many frames


@hydra_command("corpus_pack", PackConfig)
def pack_main(cfg: PackConfig) -> None:
    """Pack runs into shards; print the splits and where they went."""
    from twopoint.models.common.shards import pack

    if cfg.dirs == ["???"] or not cfg.dirs:
        raise TwopointError("dirs=[<run or parent>, ...] is required")
    if cfg.shard_mb <= 0 or cfg.shard_samples <= 0:
        raise TwopointError("shard_mb and shard_samples must be positive")
    m = pack(cfg.dirs, cfg.out, cfg.shard_mb, cfg.shard_samples)
    for split, d in m["splits"].items():
        print(
            f"{split}: {d['frames']} frames of {len(d['runs'])} runs in {len(d['shards'])} shards"
        )
    print(f"-> {cfg.out}")
