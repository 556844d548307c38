"""``twopoint replay`` of human-driven field runs against the truth: the frame angles and the
steering (issue 18's first acceptance line).

``python benchmarks/bench_replay_human.py --bundle <dir> --bag <run.bag> --track paper_oval
[--labels <corpus>/data/<run>] [--bag ... --track ... [--labels ...]]
[--out benchmarks/results/replay_human.json]``

For each recorded run (a simulated human driver: the corpus's ``runs/solo_s<seed>/solo.bag``, or
``twopoint simulate scenario=solo world=field``):

1. ``twopoint replay`` of the bag with the bundle (lane-cost mode): the per-frame angles the lane
   net's cost map gives (``theta_near_frame_rad``, ``theta_far_frame_rad``) and the commands;
2. ``twopoint autolabel`` of the same bag from the simulator's ground-truth poses and the track's
   true centerline: the cost map the frame should have given;
3. the same angles from that map (``control.features.costmap_features`` with the bundle's rows),
   and each frame's |error| (degrees): the figure the lane net's validation reports
   (``val/theta_near_deg_median``, ``val/theta_far_deg_median``, against the labels it trained
   on);
4. with ``--labels`` (the run's autolabel directory in the corpus: the cost maps the lane net's
   validation compares with, drawn from the localised poses and the *surveyed* centerline), the
   replay's angles against those labels, and the labels' own against the truth: the first is the
   validation's figure read through the runtime, the second what the survey and the localisation
   cost before any net;
5. the steering of the commands while driving: the fraction of ticks at full lock, reversals from
   one lock to the other within ``--reversal-s`` (an oscillation between the locks), the steering
   rate RMS (1/s).

The ground truth is read here, in the benchmark, never by the runtime. Prints a table; writes JSON.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import platform
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from twopoint.autolabel.costmap import from_png16
from twopoint.autorally import command_topic
from twopoint.control.features import costmap_features
from twopoint.deploy.bundle import load_bundle
from twopoint.experiments.drive import FULL_LOCK
from twopoint.experiments.ros_procs import cli, commands
from twopoint.poses import read_ground_truth, write_tum
from twopoint.sim.tracks import load_track

RESULTS = Path(__file__).parent / "results"


def _run(args: list[str]) -> None:
    res = subprocess.run(cli(*args), capture_output=True, text=True)
    if res.returncode:
        raise SystemExit(f"twopoint {args[0]} failed: {res.stderr.strip()[-400:]}")


def _frame_angles(replay_csv: Path) -> dict[int, tuple[float, float]]:
    with replay_csv.open() as fh:
        return {
            int(r["stamp_ns"]): (
                float(r["theta_near_frame_rad"] or "nan"),
                float(r["theta_far_frame_rad"] or "nan"),
            )
            for r in csv.DictReader(fh)
        }


def _map_angles(costmaps: Path, rows: Any) -> dict[int, tuple[float, float]]:
    """(near, far) angles (rad; nan where a row is unclear) of each cost-map PNG, by stamp."""
    from twopoint.models.lanecost.data import decode_costmap

    out = {}
    for p in sorted(costmaps.glob("*.png")):
        cost = from_png16(decode_costmap(p))
        near, far = costmap_features(cost, rows)
        out[int(p.stem)] = (
            near.theta_rad if near.valid else math.nan,
            far.theta_rad if far.valid else math.nan,
        )
    return out


def steering_figures(t_ns: np.ndarray, steer: np.ndarray, reversal_s: float) -> dict[str, Any]:
    """Full-lock fraction, lock-to-lock reversals within ``reversal_s``, steering rate RMS (1/s)."""
    at = np.where(steer >= FULL_LOCK, 1, np.where(steer <= -FULL_LOCK, -1, 0))
    reversals, last_side, last_t = 0, 0, -math.inf
    for t, side in zip(t_ns * 1e-9, at, strict=True):
        if side == 0:
            continue
        if last_side and side != last_side and t - last_t <= reversal_s:
            reversals += 1
        last_side, last_t = side, t
    rate = np.diff(steer) / np.maximum(np.diff(t_ns) * 1e-9, 1e-6)
    return {
        "ticks": int(steer.size),
        "full_lock_fraction": float(np.mean(np.abs(steer) >= FULL_LOCK)),
        "lock_reversals": reversals,
        "steering_rate_rms_per_s": float(np.sqrt(np.mean(rate**2))) if rate.size else math.nan,
        "steering_abs_max": float(np.abs(steer).max()),
    }


def error_figures(err_deg: np.ndarray) -> dict[str, Any]:
    """n, median, mean and p90 of the finite |errors| (deg)."""
    e = err_deg[np.isfinite(err_deg)]
    return {
        "n": int(e.size),
        "median": float(np.median(e)) if e.size else math.nan,
        "mean": float(np.mean(e)) if e.size else math.nan,
        "p90": float(np.percentile(e, 90)) if e.size else math.nan,
    }


def _errors(
    got: dict[int, tuple[float, float]], want: dict[int, tuple[float, float]]
) -> np.ndarray:
    """(n, 2) |near|, |far| differences (deg) over the frames both have."""
    both = sorted(got.keys() & want.keys())
    return np.degrees(np.abs(np.array([got[s] for s in both]) - np.array([want[s] for s in both])))


SUFFIX = {"truth": "", "labels": "_vs_labels", "labels_vs_truth": "_labels_vs_truth"}


def angle_figures(errs: dict[str, np.ndarray]) -> dict[str, Any]:
    """``theta_<near|far>_deg<suffix>`` error figures of each comparison (``SUFFIX``)."""
    return {
        f"theta_{name}_deg{SUFFIX[key]}": error_figures(err[:, i])
        for key, err in errs.items()
        for i, name in enumerate(("near", "far"))
    }


def one_run(
    bundle: Path, bag: Path, track: str, work: Path, reversal_s: float, labels: Path | None = None
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The run's figures, and its frames' (near, far) |errors| (deg, (n, 2)) for pooling: the
    replay against the truth, and with ``labels`` (the run's autolabel directory, the frames the
    lane net's validation reads) the replay against the labels and the labels against the truth."""
    b = load_bundle(bundle)
    rows = b.vehicle.runtime.costmap
    _run(["replay", f"bag={bag}", f"bundle={bundle}", "mode=lanecost", f"out={work / 'replay'}",
          "progress=false"])  # fmt: skip
    gt, centerline = work / "gt.tum", work / "centerline.csv"
    write_tum(gt, read_ground_truth(bag))
    load_track(track).to_csv(centerline)
    _run(["autolabel", f"bag={bag}", f"poses={gt}", f"centerline={centerline}",
          f"out={work / 'truth'}", "progress=false"])  # fmt: skip
    got = _frame_angles(work / "replay" / "replay.csv")
    want = _map_angles(work / "truth" / "costmaps", rows)
    errs = {"truth": _errors(got, want)}
    figures: dict[str, Any] = {
        "frames": len(got),
        "labelled": len(want),
        "compared": len(errs["truth"]),
    }
    if labels is not None:
        lab = _map_angles(labels / "costmaps", rows)
        errs["labels"], errs["labels_vs_truth"] = _errors(got, lab), _errors(lab, want)
    figures.update(angle_figures(errs))
    t, steer, brake = commands(work / "replay" / "replay.bag", command_topic("tpvdcm"))
    driving = brake < 1.0
    figures["steering"] = steering_figures(t[driving], steer[driving], reversal_s)
    return figures, errs


def _medians(fig: dict[str, Any], suffix: str) -> str:
    n, f = fig.get(f"theta_near_deg{suffix}"), fig.get(f"theta_far_deg{suffix}")
    return "" if n is None or f is None else f"{n['median']:.2f} / {f['median']:.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bundle", type=Path, required=True)
    ap.add_argument("--bag", type=Path, action="append", required=True)
    ap.add_argument("--track", action="append", required=True, help="one per --bag")
    ap.add_argument(
        "--labels",
        type=Path,
        action="append",
        help="one per --bag: the run's autolabel directory (the corpus's data/<run>), whose cost "
        "maps the lane net trained or was validated on",
    )
    ap.add_argument("--train-summary", type=Path, help="the lane net's train_summary.json")
    ap.add_argument("--reversal-s", type=float, default=1.0)
    ap.add_argument("--out", type=Path, default=RESULTS / "replay_human.json")
    a = ap.parse_args()
    if len(a.track) != len(a.bag) or (a.labels is not None and len(a.labels) != len(a.bag)):
        raise SystemExit("give one --track (and, if any, one --labels) per --bag")
    val: dict[str, float] = {}
    if a.train_summary is not None:
        m = json.loads(a.train_summary.read_text())["metrics"]
        val = {k: float(m[k]) for k in m if k.startswith("val/theta_")}
    runs, errors = [], []
    for k, (bag, track) in enumerate(zip(a.bag, a.track, strict=True)):
        labels = None if a.labels is None else a.labels[k]
        with tempfile.TemporaryDirectory(prefix="replay-human-") as tmp:
            r, err = one_run(a.bundle, bag, track, Path(tmp), a.reversal_s, labels)
        runs.append({"bag": str(bag), "track": track, **r})
        errors.append(err)
    print(
        "| run | frames compared | theta_near |err| median / p90 deg | theta_far |err| median / "
        "p90 deg | near / far median vs labels | labels vs truth | full lock | lock reversals | "
        "steering rate RMS 1/s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in runs:
        n, f, s = r["theta_near_deg"], r["theta_far_deg"], r["steering"]
        print(
            f"| {Path(r['bag']).parent.name} ({r['track']}) | {r['compared']} | "
            f"{n['median']:.2f} / {n['p90']:.2f} | {f['median']:.2f} / {f['p90']:.2f} | "
            f"{_medians(r, SUFFIX['labels'])} | {_medians(r, SUFFIX['labels_vs_truth'])} | "
            f"{s['full_lock_fraction']:.3f} | {s['lock_reversals']} | "
            f"{s['steering_rate_rms_per_s']:.2f} |"
        )
    pooled: dict[str, Any] = {}
    if len(runs) > 1:  # every run's frames together, as the validation pools its runs
        pooled = angle_figures({key: np.concatenate([e[key] for e in errors]) for key in errors[0]})
        n, f = pooled["theta_near_deg"], pooled["theta_far_deg"]
        print(
            f"| all runs pooled | {n['n']} | {n['median']:.2f} / {n['p90']:.2f} | "
            f"{f['median']:.2f} / {f['p90']:.2f} | {_medians(pooled, SUFFIX['labels'])} | "
            f"{_medians(pooled, SUFFIX['labels_vs_truth'])} | | | |"
        )
    if val:
        print(
            f"lane net validation: theta_near median {val.get('val/theta_near_deg_median', math.nan):.2f} "
            f"deg, theta_far median {val.get('val/theta_far_deg_median', math.nan):.2f} deg"
        )
    a.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = a.out.with_suffix(".json.partial")
    payload = {"machine": platform.processor() or platform.machine(), "bundle": str(a.bundle),
               "validation": val, "runs": runs, "pooled": pooled}  # fmt: skip
    tmp.write_text(json.dumps(payload, indent=2))
    tmp.replace(a.out)
    print(f"-> {a.out}")


if __name__ == "__main__":
    main()
