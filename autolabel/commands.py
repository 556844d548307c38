"""The autolabel commands: ``twopoint autolabel``, ``autolabel preview``, ``autolabel export-mppi``."""

from __future__ import annotations

from twopoint.app import hydra_command
from twopoint.atomic import write_json
from twopoint.autolabel.compare import CompareConfig, compare_runs, table
from twopoint.autolabel.config import AutolabelConfig, ExportMppiConfig, PreviewConfig
from twopoint.autolabel.dataset import label_run
from twopoint.autolabel.mppi import export_mppi
from twopoint.autolabel.preview import contact_sheet


@hydra_command("autolabel", AutolabelConfig)
def autolabel_main(cfg: AutolabelConfig) -> None:
    """Label one run; print its counts (or that it was already labelled)."""
    res = label_run(cfg)
    c = res.counts
    if res.skipped:
        print(f"{res.out}: already labelled ({c.get('labelled', '?')} frames); force=true relabels")
        return
    line = (
        f"{res.out}: {c['labelled']} of {c['frames']} frames labelled, "
        f"{c['skipped_outside_poses']} outside the poses"
    )
    if c.get("damaged_frames"):
        line += f", {c['damaged_frames']} damaged (skipped)"
    if c["dropped_boxes"]:
        dropped = ", ".join(f"{k} {v}" for k, v in c["dropped_boxes"].items() if v)
        line += f"; {c['boxes']} boxes, dropped: {dropped or 'none'}"
    print(line)


@hydra_command("autolabel_preview", PreviewConfig)
def preview_main(cfg: PreviewConfig) -> None:
    """Contact sheet of frames beside their cost maps, with boxes and near/far points."""
    print(contact_sheet(cfg))


@hydra_command("autolabel_export_mppi", ExportMppiConfig)
def export_mppi_main(cfg: ExportMppiConfig) -> None:
    """The surveyed track as an AutoRally MPPI costmap (.npz)."""
    print(export_mppi(cfg))


@hydra_command("autolabel_compare", CompareConfig)
def compare_main(cfg: CompareConfig) -> None:
    """Agreement of two labellings of one run (cost-map row minima, box IoU)."""
    res = compare_runs(cfg)
    print(table(res))
    if cfg.out:
        write_json(cfg.out, res)
