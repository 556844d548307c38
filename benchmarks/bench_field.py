"""The field world's acceptance figures in one run: drives and localization, as a table and JSON.

``python benchmarks/bench_field.py [--seeds 0,1,2] [--laps 5]`` runs, through the CLI a user runs:
- ``twopoint drive`` (TPVDCM, 4 m/s, each run surveying its own track in the field world) on
  paper_oval and tight_peanut for every seed, with and without 50 ms of actuation delay nobody is
  told of, as one joblib multirun; reports the mean |lateral error| from the surveyed and from the
  true centerline, contacts, the full-lock fraction, the drawn and the estimated delay;
- a 5-lap field solo run localised in batch mode: horizontal RMSE, roll, pitch, yaw RMSE, and the
  GPS counts by status and latency of the localizer's JSON.
Writes ``benchmarks/results/field.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

from twopoint.atomic import write_json
from twopoint.errors import TwopointError
from twopoint.experiments.cli_runs import run_or_raise

KEYS = (
    "mean_abs_lateral_error_surveyed_m",
    "mean_abs_lateral_error_m",
    "boundary_contacts",
    "full_lock_fraction",
    "actuation_delay_s",
    "estimated_actuation_delay_s",
    "pose_error_rms_m",
)


def cli(log: Path, *args: str) -> None:
    """``twopoint <args>`` (output to ``log``); a failure ends the benchmark with its error."""
    try:
        run_or_raise(args, log)
    except TwopointError as exc:
        raise SystemExit(f"{exc} (see {log})") from None


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--laps", type=int, default=5)
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        log = Path(tempfile.gettempdir()) / "bench_field.log"  # kept for a look after a failure
        log.write_text("")
        cli(
            log,
            "drive",
            "-m",
            "hydra/launcher=joblib",
            f"hydra.launcher.n_jobs={a.jobs}",
            "world=field",
            "track=paper_oval,tight_peanut",
            f"seed={a.seeds}",
            f"laps={a.laps}",
            "actuation.extra_delay_s=0.0,0.05",
            "fail_on_contact=false",
            "write_bag=false",
            "progress=false",
            f"out={d}/drive/" + "${track}_${seed}_${actuation.extra_delay_s}",
        )
        drives = []
        for m in sorted((d / "drive").glob("*/metrics.json")):
            track, seed, extra = m.parent.name.rsplit("_", 2)
            data = json.loads(m.read_text())
            drives.append(
                {
                    "track": track,
                    "seed": int(seed),
                    "extra_delay_s": float(extra),
                    **{k: data[k] for k in KEYS},
                }
            )
        cli(
            log,
            "simulate",
            "world=field",
            "scenario=solo",
            "laps=5",
            "seed=1",
            "camera.enabled=false",
            "progress=false",
            f"out={d}/loc",
        )
        cli(
            log, "localize", f"bag={d}/loc/solo.bag", f"out={d}/loc/est", "estimator.progress=false"
        )
        cli(
            log,
            "localize",
            "evaluate",
            f"est={d}/loc/est.tum",
            f"gt={d}/loc/solo.bag",
            f"json_out={d}/loc/eval.json",
        )
        ev = json.loads((d / "loc" / "eval.json").read_text())
        rep = json.loads((d / "loc" / "est.json").read_text())
    print(
        f"{'track':<13} {'seed':>4} {'+delay':>6} {'surveyed':>9} {'true':>7} {'cont':>4} "
        f"{'lock %':>6} {'drawn ms':>8} {'est ms':>6} {'pose m':>7}"
    )
    for r in drives:
        print(
            f"{r['track']:<13} {r['seed']:>4} {r['extra_delay_s']:>6.2f} "
            f"{r['mean_abs_lateral_error_surveyed_m']:>9.4f} {r['mean_abs_lateral_error_m']:>7.4f} "
            f"{r['boundary_contacts']:>4} {100 * r['full_lock_fraction']:>6.2f} "
            f"{1000 * r['actuation_delay_s']:>8.1f} {1000 * r['estimated_actuation_delay_s']:>6.1f} "
            f"{r['pose_error_rms_m']:>7.3f}"
        )
    loc = {
        k: ev[k]
        for k in ("horizontal_rmse_m", "roll_rmse_deg", "pitch_rmse_deg", "heading_rmse_deg")
    }
    loc |= {k: rep[k] for k in ("gps_fixes_by_status", "gps_latency_ms")}
    print("field localization, 5 laps seed 1, batch:", json.dumps(loc))
    out = Path(__file__).resolve().parent / "results" / "field.json"
    write_json(
        out,
        {
            "benchmark": "bench_field",
            "python": platform.python_version(),
            "laps": a.laps,
            "drives": drives,
            "localization": loc,
            "wall_s": time.perf_counter() - t0,
        },
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
