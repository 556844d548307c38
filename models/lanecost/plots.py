"""The evaluation figure: input, label and prediction of a few frames, near and far points marked."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from twopoint.atomic import atomic_path
from twopoint.models.lanecost.features import FAR_ROWS_UP, NEAR_ROWS_UP, image_row, points


def save_examples(
    net: torch.nn.Module, dataset: torch.utils.data.Dataset, path: Path, n: int = 4
) -> None:
    """A PNG with ``n`` frames spread over ``dataset``: one row each of input (160x128), label and
    prediction cost maps; the label's near/far minima as white circles, the prediction's as red
    crosses, on both maps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    total = len(dataset)  # type: ignore[arg-type]
    idx = np.unique(np.linspace(0, total - 1, num=min(n, total)).round().astype(int))
    samples = [dataset[int(i)] for i in idx]
    images = torch.stack([s["image"] for s in samples])
    labels = torch.stack([s["cost"] for s in samples])
    device = next(net.parameters()).device
    with torch.no_grad():
        preds = net(images.to(device)).cpu()
    pl, pp = points(labels), points(preds)
    rows = {"near": image_row(NEAR_ROWS_UP), "far": image_row(FAR_ROWS_UP)}

    fig, axes = plt.subplots(len(idx), 3, figsize=(9.6, 2.7 * len(idx)), squeeze=False)
    for i, k in enumerate(idx):
        ax_in, ax_lab, ax_pred = axes[i]
        ax_in.imshow(images[i].permute(1, 2, 0).numpy())
        ax_in.set_title(f"frame {int(k)}", fontsize=8)
        for ax, cost, title in (
            (ax_lab, labels[i, 0], "label"),
            (ax_pred, preds[i, 0], "prediction"),
        ):
            ax.imshow(cost.numpy(), cmap="viridis", vmin=0.0, vmax=1.0)
            for name, r in rows.items():
                ax.axhline(r, color="w", lw=0.4, alpha=0.5)
                ax.plot(pl[f"{name}_col"][i], r, "o", mfc="none", mec="w", ms=7)
                ax.plot(pp[f"{name}_col"][i], r, "x", color="r", ms=7)
            err_f = np.degrees(float(pp["theta_far"][i] - pl["theta_far"][i]))
            err_n = np.degrees(float(pp["theta_near"][i] - pl["theta_near"][i]))
            extra = f" (dθn {err_n:+.2f}°, dθf {err_f:+.2f}°)" if title == "prediction" else ""
            ax.set_title(title + extra, fontsize=8)
        for ax in axes[i]:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
