"""`twopoint calibrate vehicle` against the drawn cars' truth.

``python benchmarks/bench_calibrate_vehicle.py --cars 1,2,3,4,5`` simulates one human-driven
calibration drive per car (``scenario=solo world=field car_id=<car>``, camera off, the speed
wandering widely: ``driver.human_speed_sigma_mps``), runs ``twopoint calibrate vehicle`` on its bag
and compares the result with the run's ``truth.json`` (evaluation only: the calibration never reads
it). Acceptance: steering offset within 0.005 rad, understeer gradient within 10 %, actuation
delay within 10 ms. Prints a table, writes ``benchmarks/results/bench_calibrate_vehicle.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

from twopoint.atomic import write_json
from twopoint.experiments.cli_runs import run_or_raise
from twopoint.experiments.demo_calibration import FLAT_LOT, VARIED_SPEED

RESULTS = Path(__file__).parent / "results" / "bench_calibrate_vehicle.json"
# the calibration drive: laps at speeds a human varies on purpose (2.4-5.2 m/s)
DRIVE = VARIED_SPEED
LIMITS = {"offset_rad": 0.005, "k_us_rel": 0.10, "delay_s": 0.010}
# where the calibration drive is done: the field track itself (its undulating ground and dirt
# patches), or a flat, even lot beside it (what a lab would use for steady-turn tests, as the
# SAE J266 constant-radius test is run on a level pad)
GROUNDS = {"track": [], "lot": FLAT_LOT}


def one(
    car: str, seed: int, duration_s: float, work: Path, ground: str = "track"
) -> dict[str, object]:
    out = work / f"car{car}"
    out.mkdir(parents=True, exist_ok=True)
    log = work / f"car{car}.log"
    t0 = time.perf_counter()
    run_or_raise(
        [
            "simulate",
            "scenario=solo",
            "world=field",
            f"car_id={car}",
            f"seed={seed}",
            f"duration_s={duration_s}",
            "camera.enabled=false",
            "progress=false",
            f"out={out}",
            *DRIVE,
            *GROUNDS[ground],
        ],
        log,
    )
    t_sim = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_or_raise(
        ["calibrate", "vehicle", f"bag={out / 'solo.bag'}", f"out={out / 'vehicle.yaml'}"], log
    )
    t_cal = time.perf_counter() - t0
    truth = json.loads((out / "truth.json").read_text())["vehicle"]
    fit = json.loads((out / "vehicle.json").read_text())
    f = fit["fit"]
    row = {
        "car": car,
        "seed": seed,
        "offset_true_rad": truth["steering_offset_rad"],
        "offset_fit_rad": f["steering_offset_rad"],
        "offset_se_rad": f["steering_offset_se_rad"],
        "gain_true": truth["steering_gain"],
        "gain_fit": f["steering_gain"],
        "k_us_true": truth["understeer_gradient_rad_per_mps2"],
        "k_us_fit": f["understeer_gradient_rad_per_mps2"],
        "k_us_se": f["understeer_gradient_se_rad_per_mps2"],
        "delay_true_s": truth["actuation_delay_s"],
        "delay_fit_s": fit["actuation_delay_s"],
        "tau_true_s": truth["servo_tau_s"],
        "tau_fit_s": fit["servo_tau_s"],
        "segments": fit["segments_used"],
        "simulate_s": t_sim,
        "calibrate_s": t_cal,
    }
    row["offset_err_rad"] = row["offset_fit_rad"] - row["offset_true_rad"]
    row["k_us_err_rel"] = row["k_us_fit"] / row["k_us_true"] - 1.0
    row["k_us_err"] = row["k_us_fit"] - row["k_us_true"]
    row["delay_err_s"] = row["delay_fit_s"] - row["delay_true_s"]
    row["pass"] = (
        abs(row["offset_err_rad"]) <= LIMITS["offset_rad"]
        and abs(row["k_us_err_rel"]) <= LIMITS["k_us_rel"]
        and abs(row["delay_err_s"]) <= LIMITS["delay_s"]
    )
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cars", default="1,2,3,4,5")
    ap.add_argument(
        "--seed",
        type=int,
        default=None,
        help="the runs' seed (the drive, the noise, the ground); default: the car's number, so "
        "that each car drives its own ground (one seed's dirt patches bias every car alike)",
    )
    ap.add_argument("--duration", type=float, default=90.0, help="drive length (s)")
    ap.add_argument("--work", type=Path, default=None, help="keep the runs here")
    ap.add_argument("--ground", choices=sorted(GROUNDS), default="track")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args()
    cars = [c.strip() for c in args.cars.split(",") if c.strip()]
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        rows = [
            one(c, int(c) if args.seed is None else args.seed, args.duration, work, args.ground)
            for c in cars
        ]
    head = (
        f"{'car':>4} {'seed':>4} {'offset true/fit mrad':>21} {'gain true/fit':>14} "
        f"{'K_us true/fit mrad/(m/s2)':>26} {'err':>6} {'abs':>6} {'delay true/fit ms':>18} "
        f"{'tau true/fit ms':>16} {'segs':>4} ok"
    )
    print(head)
    for r in rows:
        print(
            f"{r['car']:>4} {r['seed']:>4} {r['offset_true_rad'] * 1e3:+9.2f} / {r['offset_fit_rad'] * 1e3:+7.2f}  "
            f"{r['gain_true']:6.3f} / {r['gain_fit']:5.3f} "
            f"{r['k_us_true'] * 1e3:12.3f} / {r['k_us_fit'] * 1e3:6.3f} {r['k_us_err_rel'] * 100:+5.1f}% {r['k_us_err'] * 1e3:+6.3f} "
            f"{r['delay_true_s'] * 1e3:9.1f} / {r['delay_fit_s'] * 1e3:5.1f} "
            f"{r['tau_true_s'] * 1e3:8.1f} / {r['tau_fit_s'] * 1e3:5.1f} {r['segments']:4d} "
            f"{'yes' if r['pass'] else 'NO'}"
        )
    worst = {
        "offset_err_rad": max(abs(r["offset_err_rad"]) for r in rows),
        "k_us_err_rel": max(abs(r["k_us_err_rel"]) for r in rows),
        "delay_err_s": max(abs(r["delay_err_s"]) for r in rows),
    }
    print(
        f"worst: offset {worst['offset_err_rad'] * 1e3:.2f} mrad (limit 5), understeer "
        f"{worst['k_us_err_rel'] * 100:.1f} % (limit 10), delay {worst['delay_err_s'] * 1e3:.1f} ms (limit 10)"
    )
    write_json(
        args.out,
        {
            "command": " ".join(["python", *sys.argv]),
            "drive": [
                "scenario=solo",
                "world=field",
                f"duration_s={args.duration}",
                *DRIVE,
                *GROUNDS[args.ground],
            ],
            "ground": args.ground,
            "seeds": "the car's number" if args.seed is None else args.seed,
            "machine": platform.platform(),
            "limits": LIMITS,
            "rows": rows,
            "worst": worst,
            "all_pass": all(r["pass"] for r in rows),
        },
    )
    return 0 if all(r["pass"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
