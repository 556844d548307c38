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

import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path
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


def _check(dcfg: DictConfig, require_values: bool, job: list[str], prog: str) -> None:
    """The check of a composed command line before Hydra runs: no key added that nobody reads
    (``+misspelt=1``), no ``???`` left (unless --cfg)."""
    _refuse_added_keys(dcfg, job, prog)
    if require_values:
        _require_values(dcfg)


def _refuse_added_keys(dcfg: DictConfig, job: list[str], prog: str) -> None:
    """TwopointError for a ``+key=value`` that adds a key outside a ``_target_`` node.

    A key added to a ``_target_`` node is an argument ``hydra.utils.instantiate`` passes on (the
    target refuses a wrong one, in one line); a whole ``_target_`` node may be added to a
    collection (``+callbacks.x={_target_: ...}``); anything else would land in the config unread.
    ``+group=option`` (a config group, e.g. ``+experiment=...``) is not a key of the config.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    for o in OverridesParser.create().parse_overrides(job):
        if not o.is_add() or o.key_or_group.startswith("hydra"):
            continue
        key = o.key_or_group
        node = OmegaConf.select(dcfg, key, default=_ABSENT, throw_on_missing=False)
        if node is _ABSENT:
            continue  # a config group: composed, not a key
        parent_key, _, leaf = key.rpartition(".")
        parent = OmegaConf.select(dcfg, parent_key) if parent_key else dcfg
        if isinstance(parent, DictConfig) and "_target_" in parent:
            continue
        if isinstance(node, DictConfig) and "_target_" in node and parent_key in _COLLECTIONS:
            continue
        raise TwopointError(
            f"unknown key {key}{_close(parent, leaf, parent_key)} (see {prog} --help)"
        )


_ABSENT = object()
_COLLECTIONS = ("callbacks", "logger")


def _close(parent: Any, leaf: str, parent_key: str) -> str:
    """``; did you mean <key>?`` for the closest existing key beside ``leaf`` ('' if none)."""
    import difflib

    if not isinstance(parent, DictConfig):
        return ""
    close = difflib.get_close_matches(leaf, [str(k) for k in parent.keys() if k != leaf], n=1)
    return f"; did you mean {parent_key + '.' if parent_key else ''}{close[0]}?" if close else ""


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

        prog = f"twopoint {name}"
        return hydra_app(
            name,
            prog,
            fn,
            run=run,
            check=lambda dcfg, require, job: _check(dcfg, require, job, prog),
            outputs=_OUTPUTS.get(name),
        )

    return decorate


def _pinned_out(dcfg: DictConfig) -> Path:
    """``out=`` resolved now; a value with interpolations (``${now:...}``) is pinned on the
    command line, so Hydra's run directory is the one checked and locked here."""
    raw = dcfg._get_node("out")._value()  # type: ignore[union-attr]
    out = str(OmegaConf.select(dcfg, "out"))
    if isinstance(raw, str) and "${" in raw:
        sys.argv.append(f"out='{out}'" if "'" not in out else f"out={out}")
    return Path(out)


def _train_outputs(dcfg: DictConfig) -> Any:
    """train's run directory: one job at a time; a finished (or unfinished) run of ours is
    replaced only with ``force=true`` (a checkpoint inside it in ``ckpt_path`` resumes it); a
    directory not ours never; a failed new run leaves nothing unless it saved a checkpoint."""
    from twopoint.outputs import marked_as, note, run_dir

    out = _pinned_out(dcfg)

    def ours(p: Path) -> bool:
        return marked_as(p, "train") or (p / "train_summary.json").is_file()

    def prepare(p: Path) -> None:
        if not p.is_dir() or not any(p.iterdir()):
            return
        if not ours(p):
            raise TwopointError(
                f"out={p}: a directory that is not a twopoint train run; not writing into it, "
                "with or without force=true: choose another out="
            )
        ckpt = dcfg.get("ckpt_path")
        if ckpt and Path(str(ckpt)).resolve().is_relative_to(p.resolve()):
            return  # resuming this run in place
        finished = (p / "train_summary.json").is_file()
        state = "a finished" if finished else "an unfinished"
        if not dcfg.get("force"):
            raise TwopointError(
                f"out={p}: holds {state} train run; force=true replaces it, "
                f"ckpt_path={p / 'checkpoints' / 'last.ckpt'} trains on from it"
            )
        shutil.rmtree(p)
        note(f"force=true: removed {state} train run in {p}")

    return run_dir(out, "train", keep=lambda p: any(p.rglob("*.ckpt")), prepare=prepare)


def _eval_outputs(dcfg: DictConfig) -> Any:
    """eval's run directory: one job at a time, ours only, nothing left by a failed new run."""
    from twopoint.outputs import marked_as, run_dir

    out = _pinned_out(dcfg)

    def prepare(p: Path) -> None:
        if p.is_dir() and any(p.iterdir()):
            if not (marked_as(p, "eval") or (p / "metrics.json").is_file()):
                raise TwopointError(
                    f"out={p}: a directory that is not a twopoint eval run; not writing into "
                    "it: choose another out="
                )

    return run_dir(out, "eval", keep=lambda p: (p / "metrics.json").is_file(), prepare=prepare)


def _export_outputs(dcfg: DictConfig) -> Any:
    """export's file: its directory must be one (or creatable); the file is not a directory."""
    import contextlib

    from twopoint.outputs import check_parent_writable

    out = Path(str(dcfg.out))
    check_parent_writable(out)
    if out.is_dir():
        raise TwopointError(
            f"out={out}: is a directory; name the file (<name>.onnx, <name>.weights)"
        )
    return contextlib.nullcontext()


_OUTPUTS = {"train": _train_outputs, "eval": _eval_outputs, "export": _export_outputs}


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
        if split == "skipped":  # frames left out as damaged (data.skip_damaged=true)
            n = {k: v for k, v in d.items() if isinstance(v, int) and v}
            if n:
                print("skipped: " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in n.items()))
        elif d["frames"] is not None:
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

    from twopoint.models.common.run import conditions_table, evaluate, table

    res = evaluate(cfg)
    test = (res.get("data") or {}).get("test") or {}
    print(
        f"{res['model']} step {res['global_step']} on {test.get('frames')} frames of {len(test.get('runs', []))} runs ({cfg.split})"
    )
    print(table(res["metrics"]))
    if res.get("by_conditions"):
        print("\nby the runs' conditions (autolabel conditions=):")
        print(conditions_table(res["by_conditions"]))
    out = Path(cfg.paths.output_dir)
    print(
        f"-> {out / 'metrics.json'}" + (f", {res['examples_png']}" if "examples_png" in res else "")
    )
    if "robustness_table" in res:
        print("\nunder corruptions (docs/robustness.md):")
        print(res["robustness_table"])
        print(f"-> {res['robustness_json']}, {res['robustness_png']}")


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
