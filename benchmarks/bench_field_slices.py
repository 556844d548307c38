"""Field-world acceptance of issue 17: bags sliced to start in motion, every mode, both cars.

For each track (paper_oval, tight_peanut) and seed: a field-world ``follow`` run at the default
4 m/s, both cars' bags sliced (:func:`twopoint.bags.slice_bag`, as ``twopoint bag slice``) to start
at a seeded random time in [10, 60] s and last ``--span`` s. The follower: batch and online
horizontal RMSE over the slice and the max in its first 2 s (against the ground truth, same ENU
frame); for both cars: the no-GPS batch and dead reckoning final error after mapping the first pose
(:func:`evaluate.first_pose_drift`), as % of the path, and the floor: fused <= DR + 10 % + 0.05 m.
Acceptance: batch <= 0.03 / 0.05 m, online <= 0.05 / 0.10 m, no-GPS <= 3 % (field).

``python benchmarks/bench_field_slices.py [--seeds 1,2,3] [--tracks paper_oval,tight_peanut]
[--span 30]`` prints a table and writes benchmarks/results/bench_field_slices.json.
"""

from __future__ import annotations

import argparse
import copy
import json
import tempfile
from pathlib import Path

import numpy as np

from twopoint.bags import slice_bag
from twopoint.config import compose
from twopoint.localization.dead_reckoning import dead_reckon
from twopoint.localization.evaluate import errors, first_pose_drift
from twopoint.localization.mounting import resolve_mounting
from twopoint.localization.pipeline import localize_samples, read_samples
from twopoint.poses import read_ground_truth
from twopoint.sim.simulate import simulate


def _loc(bag: Path, mode: str, *over: str):  # type: ignore[no-untyped-def]
    cfg = compose("localize", ["bag=x", "out=y", "estimator.progress=false", *over])
    samples, parser = read_samples(bag, cfg.sensors, progress=False)
    return localize_samples(samples, parser, cfg.sensors, cfg.estimator, mode), samples, cfg


def _accuracy(res, gt) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    tr = res.trajectory
    e_all = errors(tr.t_ns * 1e-9, tr.world_T_base, gt.t_ns * 1e-9, gt.world_T_base)
    t0 = (tr.t_ns[0] - gt.t_ns[0]) * 1e-9
    e2 = errors(
        tr.t_ns * 1e-9, tr.world_T_base, gt.t_ns * 1e-9, gt.world_T_base, window_s=(t0, t0 + 2.0)
    )
    return e_all["horizontal_rmse_m"], e2["horizontal_max_m"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--tracks", default="paper_oval,tight_peanut")
    ap.add_argument("--span", type=float, default=30.0)
    ap.add_argument("--out", default="benchmarks/results/bench_field_slices.json")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_slices_"))
    rows = []
    for track in args.tracks.split(","):
        for seed in [int(s) for s in args.seeds.split(",")]:
            cut = float(np.random.default_rng(seed).uniform(10.0, 60.0))
            d = tmp / f"{track}_{seed}"
            scfg = compose(
                "simulate",
                [
                    "scenario=follow",
                    "world=field",
                    f"track={track}",
                    f"seed={seed}",
                    f"duration_s={cut + args.span + 1.0}",
                    "camera.enabled=false",
                    f"out={d}",
                    "progress=false",
                ],
            )
            bags = simulate(scfg)
            row: dict = {"track": track, "seed": seed, "start_s": round(cut, 2)}
            for bag in bags:
                car = "lead" if "lead" in bag.name else "follower"
                cut_bag = d / f"sliced_{bag.name}"
                slice_bag(bag, cut_bag, cut, cut + args.span, overwrite=True)
                gt = read_ground_truth(cut_bag)
                if car == "follower":
                    for mode in ("batch", "online"):
                        res, _, _ = _loc(cut_bag, mode)
                        rmse, max2 = _accuracy(res, gt)
                        row[f"{mode}_rmse_m"], row[f"{mode}_max_first_2s_m"] = rmse, max2
                res, samples, cfg = _loc(cut_bag, "batch", "sensors.topics.gps=null")
                sensors, m = resolve_mounting(samples, copy.deepcopy(cfg.sensors))
                dr = dead_reckon(samples, sensors, m).trajectory
                f_fu, path = first_pose_drift(res.trajectory, gt)
                f_dr, _ = first_pose_drift(dr, gt)
                row[f"{car}_nogps_m"], row[f"{car}_dr_m"], row[f"{car}_path_m"] = f_fu, f_dr, path
            print(json.dumps(row), flush=True)
            rows.append(row)
    ok_all = True
    print(
        f"\n{'track':>12} {'seed':>4} {'start':>6} | {'batch':>6} {'2s max':>6} | {'online':>6} "
        f"{'2s max':>6} | {'nogps %':>7} {'DR %':>6} | {'lead nogps %':>12} {'DR %':>6}"
    )
    for r in rows:
        floor = all(r[f"{c}_nogps_m"] <= 1.1 * r[f"{c}_dr_m"] + 0.05 for c in ("follower", "lead"))
        pct = {c: 100 * r[f"{c}_nogps_m"] / r[f"{c}_path_m"] for c in ("follower", "lead")}
        r["pass"] = bool(
            r["batch_rmse_m"] <= 0.03
            and r["batch_max_first_2s_m"] <= 0.05
            and r["online_rmse_m"] <= 0.05
            and r["online_max_first_2s_m"] <= 0.10
            and max(pct.values()) <= 3.0
            and floor
        )
        ok_all &= r["pass"]
        print(
            f"{r['track']:>12} {r['seed']:>4} {r['start_s']:6.1f} | {r['batch_rmse_m']:6.3f} "
            f"{r['batch_max_first_2s_m']:6.3f} | {r['online_rmse_m']:6.3f} "
            f"{r['online_max_first_2s_m']:6.3f} | {pct['follower']:7.2f} "
            f"{100 * r['follower_dr_m'] / r['follower_path_m']:6.2f} | {pct['lead']:12.2f} "
            f"{100 * r['lead_dr_m'] / r['lead_path_m']:6.2f} {'ok' if r['pass'] else 'FAIL'}"
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(
        json.dumps({"span_s": args.span, "rows": rows, "all_pass": ok_all}, indent=2) + "\n"
    )
    print(f"all pass: {ok_all} -> {args.out}")


if __name__ == "__main__":
    main()
