"""PNG figures of a drive, in the manner of the paper's Figs. 8-9 (matplotlib, Agg backend)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from twopoint.atomic import atomic_path  # noqa: E402
from twopoint.track import Track  # noqa: E402


def _save(fig: plt.Figure, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def plot_trajectory(
    path: str | os.PathLike[str],
    track: Track,
    x_m: np.ndarray,
    y_m: np.ndarray,
    surveyed: Track | None = None,
    title: str = "",
    lead: np.ndarray | None = None,
) -> None:
    """Trajectory over the true track (boundaries, centerline), the surveyed centerline and, when
    following, the leading car's path (``lead``: (N, 2) x, y in m)."""
    fig, ax = plt.subplots(figsize=(7.0, 5.5))
    left, right = track.boundaries()
    for b in (left, right):
        ax.plot(np.r_[b[:, 0], b[:1, 0]], np.r_[b[:, 1], b[:1, 1]], "k-", lw=1.2)
    ax.plot(track.xy_m[:, 0], track.xy_m[:, 1], "k--", lw=0.8, label="true centerline")
    if surveyed is not None:
        ax.plot(
            surveyed.xy_m[:, 0],
            surveyed.xy_m[:, 1],
            ":",
            color="tab:green",
            lw=1.0,
            label="surveyed centerline",
        )
    if lead is not None:
        ax.plot(lead[:, 0], lead[:, 1], "-", color="tab:blue", lw=0.7, label="leading car")
    ax.plot(x_m, y_m, "-", color="tab:red", lw=0.9, label="vehicle (ground truth)")
    ax.plot(x_m[:1], y_m[:1], "o", color="tab:red")
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(title or "Vehicle trajectory (counter-clockwise)")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, Path(path))


def plot_signals(
    path: str | os.PathLike[str],
    t_s: np.ndarray,
    theta_near_rad: np.ndarray,
    theta_far_rad: np.ndarray,
    steering: np.ndarray,
    lateral_m: np.ndarray | None = None,
    frame_angles: dict[str, Any] | None = None,
) -> None:
    """theta_near, theta_far (deg) and the steering command over time (and the lateral error).

    ``frame_angles`` (vision drives): ``{"t_s", "raw": (near, far), "track": (near, far)}`` per
    frame, each frame's own angles and the tracks', drawn in place of the per-tick ones."""
    rows = 3 if lateral_m is None else 4
    fig, axes = plt.subplots(rows, 1, figsize=(8.0, 1.9 * rows + 0.6), sharex=True)
    if frame_angles is None:
        axes[0].plot(t_s, np.degrees(theta_near_rad), lw=0.8)
        axes[1].plot(t_s, np.degrees(theta_far_rad), lw=0.8, color="tab:orange")
    else:
        ft = frame_angles["t_s"]
        for i, colour in ((0, "tab:blue"), (1, "tab:orange")):
            axes[i].plot(ft, np.degrees(frame_angles["raw"][i]), lw=0.6, color="0.6", label="raw")
            axes[i].plot(
                ft, np.degrees(frame_angles["track"][i]), lw=0.9, color=colour, label="track"
            )
            axes[i].legend(loc="upper right", fontsize=7, ncol=2)
    axes[0].set_ylabel("θ_near [deg]")
    axes[1].set_ylabel("θ_far [deg]")
    axes[2].plot(t_s, steering, lw=0.8, color="tab:green")
    axes[2].set_ylabel("steering [-1, 1]\n(+1 right)")
    if lateral_m is not None:
        axes[3].plot(t_s, lateral_m, lw=0.8, color="tab:red")
        axes[3].set_ylabel("lateral err [m]")
    axes[-1].set_xlabel("time [s]")
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, Path(path))
