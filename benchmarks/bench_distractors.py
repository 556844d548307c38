"""Issue 20's distractor acceptance: the detector beside parked vehicles, cones, people, barrels.

    python benchmarks/bench_distractors.py --ckpt <yolov2 .ckpt> --centerline <csv> \\
        [--work DIR] [--solo-laps 2] [--follow-laps 1] [--seed 21]
    python benchmarks/bench_distractors.py --render-cost \\
        --results benchmarks/results/distractors_render.json

Labelled runs through the corpus path (``twopoint corpus``: field world, simulate -> localize ->
autolabel, the test split), then ``twopoint eval model=yolov2`` on each (models/yolov2/metrics.py,
the paper's thresholds: confidence > 0.15, a true positive at IoU > 0.15):

- distractor-only frames: ``solo`` runs (no leading car: every detection is a false positive) in
  ``heldout_crowded`` (60 distractors / 100 m from 0.2 m beyond the edge, clean dirt) and in
  ``clean`` with the same seed (the same drive and light, no distractors): false positives per
  1000 frames;
- distractors in view of a following run: ``follow`` in the held-out families with distractors
  (``heldout_low_sun``, ``heldout_wet_shadows``; the seeds take turns), and the same runs with
  ``camera.appearance.distractors.per_100m=0`` (the same ground, light and drive): recall and
  precision.

Also how many distractors stand within the view per frame (from the runs' ``truth.json`` and
ground-truth poses: evaluation only). Table + JSON (``benchmarks/results/distractors.json``).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from twopoint.atomic import write_json
from twopoint.camera import CameraModel
from twopoint.experiments.cli_runs import run_or_raise
from twopoint.poses import read_ground_truth
from twopoint.sim.distractors import Distractor, DistractorScene
from twopoint.sim.lighting import Lighting
from twopoint.sim.render import frustum_planes

RESULTS = Path(__file__).resolve().parent / "results" / "distractors.json"
NO_DISTRACTORS = "camera.appearance.distractors.per_100m=0"


def corpus(
    out: Path,
    scenario: str,
    seeds: list[int],
    families: list[str],
    laps: float,
    args: argparse.Namespace,
    extra: list[str],
) -> None:
    """Labelled test runs of ``scenario`` in ``families`` (the seeds taking turns)."""
    if (out / "paper_oval" / "data").is_dir() and len(
        list((out / "paper_oval" / "data").iterdir())
    ) == len(seeds):
        return
    overrides = ["car_id=nominal", *extra]
    run_or_raise(
        [
            "corpus",
            "track=paper_oval",
            "seeds=[]",
            f"test_seeds=[{','.join(map(str, seeds))}]",
            f"scenarios=[{scenario}]",
            f"laps={laps}",
            "sim_world=field",
            f"centerline={args.centerline}",
            f"test_appearances=[{','.join(families)}]",
            f"sim_overrides=[{','.join(repr(o) for o in overrides)}]",
            "n_jobs=1",
            f"out={out}",
        ],
        out.with_suffix(".log"),
    )


def evaluate(data: Path, ckpt: str, out: Path) -> dict[str, float]:
    """``twopoint eval model=yolov2`` on every run under ``data`` (split test): its metrics."""
    if not (out / "metrics.json").exists():
        run_or_raise(
            [
                "eval",
                "model=yolov2",
                f"ckpt={ckpt}",
                f"data.dirs=[{data}]",
                "split=test",
                "model.width=160",
                "model.height=128",
                f"out={out}",
            ],
            out.with_suffix(".log"),
        )
    m = json.loads((out / "metrics.json").read_text())
    return {**m["metrics"], **m["counts"]}


def in_view(run: Path, rate_hz: float = 10.0) -> tuple[float, float]:
    """(mean distractors in view per frame, share of frames with one or more) of a run dir,
    ``rate_hz`` of its frames: the renderer's own culling (bounding sphere against the view
    frustum, 80 m) at the recorded car's true camera pose."""
    truth = json.loads((run / "truth.json").read_text())
    objs = [
        Distractor(**{**o, "colours_rgb": tuple(o["colours_rgb"])})
        for o in truth.get("distractors", [])
    ]
    if not objs:
        return 0.0, 0.0
    bag = next(p for p in run.glob("*.bag") if "lead" not in p.name and "poses" not in p.name)
    gt = read_ground_truth(bag)
    cam = CameraModel.autorally(640, 512)
    scene = DistractorScene(objs, Lighting(), 80.0)
    planes = frustum_planes(cam)
    t_s = (gt.t_ns - gt.t_ns[0]) * 1e-9
    picks = np.searchsorted(t_s, np.arange(0.0, t_s[-1], 1.0 / rate_hz))
    counts = np.array(
        [
            len(scene.visible(np.linalg.inv(gt.world_T_base[k] @ cam.base_T_cam), planes, 0.05))
            for k in picks
        ]
    )
    return float(counts.mean()), float((counts > 0).mean())


def _label(obj: Distractor) -> str:
    """The distractor's kind, ``(red)`` added where its main colour is the AutoRally's kind of
    red or orange (red channel over 1.5 times green and blue)."""
    r, g, b = (int(obj.colours_rgb[0][i : i + 2], 16) for i in (1, 3, 5))
    return obj.kind + (" (red)" if r > 1.5 * max(g, b, 1) else "")


def attribute(run: Path, data: Path, detector: str, every: int = 1) -> dict[str, object]:
    """The bundle's ONNX detector (deploy/onnx_models.py, the runtime's confidence 0.15 and NMS
    IoU 0.3) over a labelled run's frames: its false positives (boxes matching no label at IoU
    > 0.15) by what they lie on: the distractor kind whose projected box (its solids from the
    true camera pose at the frame's stamp) overlaps most, at IoU > 0.15, else ``background``
    (:func:`_label`: red ones apart)."""
    import cv2

    from twopoint.deploy.onnx_models import DetectorOnnx
    from twopoint.models.yolov2.metrics import IOU_TP

    det = DetectorOnnx(detector, conf_thresh=0.15, nms_iou=0.3)
    truth = json.loads((run / "truth.json").read_text())
    objs = [
        Distractor(**{**o, "colours_rgb": tuple(o["colours_rgb"])})
        for o in truth.get("distractors", [])
    ]
    scene = DistractorScene(objs, Lighting(), 80.0) if objs else None
    bag = next(p for p in run.glob("*.bag") if "lead" not in p.name and "poses" not in p.name)
    gt = read_ground_truth(bag)
    coco = json.loads((data / "boxes.json").read_text())
    labels: dict[int, list[list[float]]] = {}
    for a in coco["annotations"]:
        x, y, w, h = a["bbox"]
        labels.setdefault(a["image_id"], []).append([x, y, x + w, y + h])
    cam = CameraModel.autorally(640, 512)
    planes = frustum_planes(cam)

    def iou(a: list[float], b: np.ndarray) -> float:
        iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
        ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
        inter = iw * ih
        union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
        return inter / union if union > 0 else 0.0

    by_kind: dict[str, int] = {}
    frames = fps = 0
    for img in coco["images"][::every]:
        rgb = cv2.cvtColor(cv2.imread(str(data / img["file_name"])), cv2.COLOR_BGR2RGB)
        frames += 1
        boxes = [b for b, sc in det.detect(rgb) if sc > 0.15]
        truths = labels.get(img["id"], [])
        false = [
            list(b) for b in boxes if not any(iou(list(b), np.array(t)) > IOU_TP for t in truths)
        ]
        if not false:
            continue
        fps += len(false)
        proj: list[tuple[str, np.ndarray]] = []
        if scene is not None:
            k = int(np.clip(np.searchsorted(gt.t_ns, int(img["stamp_ns"])), 0, len(gt.t_ns) - 1))
            c_T_w = np.linalg.inv(gt.world_T_base[k] @ cam.base_T_cam)
            for i in scene.visible(c_T_w, planes, 0.05):
                pts = scene.solids[i].faces.reshape(-1, 3)
                pc = pts @ c_T_w[:3, :3].T + c_T_w[:3, 3]
                pc = pc[pc[:, 2] > 0.05]
                if len(pc):
                    uv = (pc @ cam.K.T)[:, :2] / pc[:, 2:3]
                    lo = np.clip(uv.min(axis=0), 0, [639, 511])
                    hi = np.clip(uv.max(axis=0), 0, [639, 511])
                    proj.append((_label(objs[i]), np.r_[lo, hi]))
        for b in false:
            best = max(proj, key=lambda kb: iou(b, kb[1]), default=None)
            kind = best[0] if best is not None and iou(b, best[1]) > IOU_TP else "background"
            by_kind[kind] = by_kind.get(kind, 0) + 1
    return {
        "frames": frames,
        "false_positives": fps,
        "fp_per_1000_frames": 1000.0 * fps / max(frames, 1),
        "by_kind": by_kind,
    }


def render_cost(families: list[str], frames: int, repeats: int) -> list[dict[str, object]]:
    """CPU ms per 640x512 frame (``CameraRenderer.render``, one OpenCV thread, noise on), a
    leading car 4 m ahead, ``frames`` poses round paper_oval, each family with its distractors
    and with ``per_100m=0`` (the same texture, light, poses), back to back per pose, each pose's
    fastest of ``repeats``, averaged over the poses; also the mean number of distractors the culling kept per frame."""
    import cv2

    from twopoint.poses import planar_matrix
    from twopoint.sim.appearance import apply_to_lighting, load_family
    from twopoint.sim.distractors import place
    from twopoint.sim.render import CameraRenderer
    from twopoint.sim.tracks import load_track

    cv2.setNumThreads(1)
    track = load_track("paper_oval")
    cam = CameraModel.autorally()
    s_m = np.linspace(0.0, track.length_m, frames, endpoint=False)

    def pose(s: float) -> np.ndarray:
        x, y = track.position(s)
        return planar_matrix(float(x), float(y), float(track.heading(s)))

    poses = [(pose(s), pose(s + 4.0)) for s in s_m]
    rows = []
    for name in families:
        cfg = load_family(name)
        rng = np.random.default_rng(0)
        g_light, g_sun, g_paint = rng.spawn(3)
        (g_place,) = rng.spawn(1)
        light = apply_to_lighting(Lighting.random(g_light), cfg, g_sun)
        objs = place(track, cfg.distractors, g_place) if cfg.distractors.per_100m > 0 else []
        rens = {}
        for key, o in (("with", objs), ("without", [])):
            rens[key] = CameraRenderer(
                track,
                cam,
                light,
                seed=0,
                appearance=cfg,
                appearance_rng=np.random.default_rng(1),
                distractors=o,
                distractor_range_m=cfg.distractors.max_range_m,
            )
        # per pose, without and with back to back, the fastest of the repeats each: the shared
        # cores' slow spells hit both alike
        best = {k: np.full(frames, np.inf) for k in ("with", "without")}
        for _ in range(repeats):
            g = {k: np.random.default_rng(0) for k in best}
            for j, (p, lead) in enumerate(poses):
                for key in ("without", "with"):
                    t0 = time.process_time()
                    rens[key].render(p, [lead], g[key])
                    best[key][j] = min(best[key][j], 1e3 * (time.process_time() - t0))
        planes = frustum_planes(cam)
        kept = 0.0
        if rens["with"]._scene is not None:  # noqa: SLF001
            sc = rens["with"]._scene  # noqa: SLF001
            kept = float(
                np.mean(
                    [
                        len(sc.visible(np.linalg.inv(p @ cam.base_T_cam), planes, 0.05))
                        for p, _ in poses
                    ]
                )
            )
        rows.append(
            {
                "family": name,
                "distractors": len(objs),
                "drawn_per_frame": kept,
                "frame_ms_without": round(float(best["without"].mean()), 2),
                "frame_ms_with": round(float(best["with"].mean()), 2),
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", default="", help="a yolov2 checkpoint (the detector runs)")
    ap.add_argument("--centerline", default="", help="the surveyed centerline CSV")
    ap.add_argument("--work", default="/tmp/bench_distractors")
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--solo-laps", type=float, default=2.0)
    ap.add_argument("--follow-laps", type=float, default=1.0)
    ap.add_argument("--results", default=str(RESULTS))
    ap.add_argument(
        "--render-cost", action="store_true", help="only the renderer's frame time per family"
    )
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument(
        "--detector", default="", help="a bundle's detector.onnx: false positives by kind"
    )
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    if args.render_cost:
        fams = [
            "train_worn",
            "train_shaded",
            "heldout_low_sun",
            "heldout_wet_shadows",
            "heldout_crowded",
        ]
        rows = render_cost(fams, args.frames, args.repeats)
        print("\n| family | distractors | drawn / frame | CPU ms / frame without | with |")
        print("|---|---|---|---|---|")
        for r in rows:
            print(
                f"| {r['family']} | {r['distractors']} | {r['drawn_per_frame']:.1f} "
                f"| {r['frame_ms_without']:.2f} | {r['frame_ms_with']:.2f} |"
            )
        write_json(
            Path(args.results),
            {
                "machine": platform.processor() or platform.machine(),
                "frames": args.frames,
                "render": rows,
            },
        )
        return
    if not args.ckpt or not args.centerline:
        ap.error("--ckpt and --centerline are needed (or --render-cost)")
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    s = args.seed
    cases = [
        ("solo heldout_crowded", "solo", [s], ["heldout_crowded"], args.solo_laps, []),
        ("solo clean (same seed)", "solo", [s], ["clean"], args.solo_laps, []),
        (
            "follow held-out, distractors",
            "follow",
            [s, s + 1],
            ["heldout_low_sun", "heldout_wet_shadows"],
            args.follow_laps,
            [],
        ),
        (
            "follow held-out, none",
            "follow",
            [s, s + 1],
            ["heldout_low_sun", "heldout_wet_shadows"],
            args.follow_laps,
            [NO_DISTRACTORS],
        ),
    ]
    rows = []
    for i, (name, scen, seeds, fams, laps, extra) in enumerate(cases):
        out = work / f"case{i}"
        corpus(out, scen, seeds, fams, laps, args, extra)
        m = evaluate(out / "paper_oval" / "data", args.ckpt, work / f"eval{i}")
        fp = int(m["detections"]) - int(m["true_positives"])
        runs = sorted((out / "paper_oval" / "runs").iterdir())
        views = [in_view(r) for r in runs]
        onnx = (
            [attribute(r, out / "paper_oval" / "data" / r.name, args.detector) for r in runs]
            if args.detector
            else []
        )
        rows.append(
            {
                "case": name,
                "scenario": scen,
                "seeds": seeds,
                "families": fams,
                "run_families": {
                    r.name: json.loads((r / "truth.json").read_text())["appearance"] for r in runs
                },
                "extra": extra,
                "frames": int(m["images"]),
                "cars": int(m["truths"]),
                "detections": int(m["detections"]),
                "false_positives": fp,
                "fp_per_1000_frames": 1000.0 * fp / max(int(m["images"]), 1),
                "recall": float(m["recall"]),
                "precision": float(m["precision"]),
                "iou": float(m["iou"]),
                "distractors_in_view_per_frame": float(np.mean([v[0] for v in views])),
                "frames_with_distractor_in_view": float(np.mean([v[1] for v in views])),
                "onnx_by_run": onnx,
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    print(
        "\n| case | frames | cars | detections | FP | FP / 1000 frames | recall | precision | in view / frame | frames with one |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['case']} | {r['frames']} | {r['cars']} | {r['detections']} | {r['false_positives']} "
            f"| {r['fp_per_1000_frames']:.1f} | {r['recall']:.3f} | {r['precision']:.3f} "
            f"| {r['distractors_in_view_per_frame']:.1f} | {r['frames_with_distractor_in_view']:.2f} |"
        )
    if args.detector:
        print(
            "\nthe bundle's ONNX detector (confidence 0.15, NMS 0.3): false positives by what they lie on"
        )
        print("| case | run | frames | FP | FP / 1000 frames | by kind |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            for run, a in zip(r["seeds"], r["onnx_by_run"], strict=True):
                kinds = ", ".join(f"{k} {v}" for k, v in sorted(a["by_kind"].items()))
                print(
                    f"| {r['case']} | seed {run} | {a['frames']} | {a['false_positives']} "
                    f"| {a['fp_per_1000_frames']:.1f} | {kinds} |"
                )
    write_json(
        Path(args.results),
        {
            "machine": platform.processor() or platform.machine(),
            "ckpt": args.ckpt,
            "conf_thresh": 0.15,
            "iou_tp": 0.15,
            "rows": rows,
        },
    )


if __name__ == "__main__":
    main()
