"""``twopoint eval corruptions=[...] severities=[...]``: a checkpoint scored under corruptions.

The clean split is scored first (``metrics.json``, as without corruptions); then, for each
corruption and severity, the same test loader with ``datamodule.corrupt_test(Corruption(...))``
(``twopoint.models.common.corruptions``: the frame corrupted as uint8 RGB at the net's input size,
before it becomes floats). Written: ``<out>/robustness.json`` (the clean row and every corruption x
severity -> the model's metrics, the parameters used), ``<out>/robustness.png`` (one panel per
headline metric, score against severity, one line per corruption, clean dashed); printed: the
table at severity 3 (docs/robustness.md).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from twopoint.atomic import write_json
from twopoint.errors import TwopointError
from twopoint.models.common.corruptions import LADDER, Corruption, check, parameters

# the headline metrics of each model (robustness.png's panels and the printed table)
HEADLINE = {
    "lanecost": ("score", "theta_near_deg_median", "theta_far_deg_median"),
    "yolov2": ("recall", "precision", "iou"),
}
TABLE_SEVERITY = 3  # the acceptance's


def plan(cfg: Any) -> tuple[list[str], list[int]]:
    """``cfg.corruptions`` and ``cfg.severities`` checked (one-line TwopointError on a bad one)."""
    names = [str(n) for n in _as_list(cfg.get("corruptions"))]
    raw = _as_list(cfg.get("severities"))
    sev = []
    for s in raw:
        if isinstance(s, bool) or not isinstance(s, int):
            raise TwopointError(f"severities: {s!r} is not a severity (expected 1, 2, 3, 4 or 5)")
        sev.append(int(s))
    if len(set(names)) != len(names):
        raise TwopointError(f"corruptions: {names}: a corruption named twice")
    check(names, sev)
    return names, sorted(set(sev))


def _as_list(v: Any) -> list[Any]:
    """A config value as a list: None -> [], a scalar (``corruptions=fog``) -> [it]."""
    if v is None:
        return []
    if isinstance(v, str | int | float | bool):
        return [v]
    return list(v)


def run(
    trainer: Any,
    model: Any,
    datamodule: Any,
    clean: dict[str, float],
    names: list[str],
    severities: list[int],
    seed: int,
) -> dict[str, Any]:
    """Score every corruption x severity (module docstring); the robustness.json content."""
    if not hasattr(datamodule, "corrupt_test"):
        raise TwopointError(f"corruptions: the data module {type(datamodule).__name__} cannot")
    rows: dict[str, dict[str, dict[str, float]]] = {}
    try:
        for name in names:
            rows[name] = {}
            for s in severities:
                datamodule.corrupt_test(Corruption(name, s, seed))
                trainer.test(model, datamodule=datamodule, verbose=False)
                rows[name][str(s)] = dict(getattr(model, "last_metrics", {}))
    finally:
        datamodule.corrupt_test(None)
    return {
        "seed": seed,
        "severities": severities,
        "where": "uint8 RGB frame at the net's input size, before scaling to [0, 1]",
        "parameters": {n: {str(s): _plain(parameters(n, s)) for s in severities} for n in names},
        "clean": clean,
        "corruptions": rows,
    }


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def headline(model_name: str | None, metrics: dict[str, float]) -> tuple[str, ...]:
    """The metrics to tabulate and plot: the model's headline ones, else all."""
    keys = HEADLINE.get(str(model_name), ())
    return tuple(k for k in keys if k in metrics) or tuple(metrics)


def table(res: dict[str, Any], keys: tuple[str, ...], severity: int = TABLE_SEVERITY) -> str:
    """Text table: the clean row, then each corruption at ``severity`` (else its largest)."""
    sev = severity if severity in res["severities"] else max(res["severities"])
    w = max([len(n) for n in res["corruptions"]] + [len("corruption"), 5])
    head = f"{'corruption':<{w}}  sev  " + "  ".join(f"{k:>{max(len(k), 8)}}" for k in keys)
    lines = [head, "-" * len(head)]

    def row(name: str, s: str, m: dict[str, float]) -> str:
        vals = "  ".join(f"{m.get(k, math.nan):>{max(len(k), 8)}.4f}" for k in keys)
        return f"{name:<{w}}  {s:>3}  {vals}"

    lines.append(row("clean", "-", res["clean"]))
    for name, by_sev in res["corruptions"].items():
        lines.append(row(name, str(sev), by_sev[str(sev)]))
    return "\n".join(lines)


def plot(res: dict[str, Any], keys: tuple[str, ...], path: Path, title: str) -> Path:
    """robustness.png: a panel per metric, value against severity, a line per corruption."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(keys)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.6), squeeze=False)
    sev = res["severities"]
    for ax, k in zip(axes[0], keys, strict=True):
        for name, by_sev in res["corruptions"].items():
            ax.plot(sev, [by_sev[str(s)].get(k, math.nan) for s in sev], marker="o", label=name)
        ax.axhline(res["clean"].get(k, math.nan), color="k", ls="--", lw=1, label="clean")
        ax.set_xlabel("severity")
        ax.set_xticks(sev)
        ax.set_title(k)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write(res: dict[str, Any], out: Path) -> Path:
    path = out / "robustness.json"
    write_json(path, res)
    return path


__all__ = ["HEADLINE", "LADDER", "headline", "plan", "plot", "run", "table", "write"]
