"""Multiruns through a real SLURM (``hydra/launcher=submitit_slurm``): the jobs go through sbatch
(seen in squeue, their submitit logs kept), a bad input fails its job alone, and the outputs equal
the joblib launcher's byte for byte."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import slurm_cluster
from cli_helpers import twopoint

TIMING_KEYS = ("run_time_s", "update_latency_ms", "gps_latency_ms")


def _watch_squeue(cluster: slurm_cluster.Cluster, seen: set[str], stop: threading.Event) -> None:
    while not stop.is_set():
        out = cluster.run("squeue", "--noheader", "--format=%i %j", check=False)
        seen.update(line.split()[0] for line in out.splitlines() if line.strip())
        time.sleep(0.3)


def _multirun(cluster: slurm_cluster.Cluster, cwd: Path, *args: str) -> tuple[int, str, set[str]]:
    """Run ``twopoint <args>`` watching squeue meanwhile: (exit code, stderr, job ids seen)."""
    seen: set[str] = set()
    stop = threading.Event()
    watcher = threading.Thread(target=_watch_squeue, args=(cluster, seen, stop), daemon=True)
    watcher.start()
    try:
        res = subprocess.run(
            [sys.executable, "-m", "twopoint.cli", *args],
            cwd=cwd,
            env=cluster.env,
            capture_output=True,
            text=True,
            timeout=300,
        )
    finally:
        stop.set()
        watcher.join()
    return res.returncode, res.stderr, seen


def _without_timing(path: Path) -> dict:
    return {k: v for k, v in json.loads(path.read_text()).items() if k not in TIMING_KEYS}


def test_localize_multirun_through_sbatch_equals_joblib(
    slurm: slurm_cluster.Cluster, sim_bag, tmp_path: Path
) -> None:
    for name, seed in (("a", 0), ("b", 1)):
        shutil.copy(sim_bag("solo", 8.0, seed, camera__enabled=False), tmp_path / f"{name}.bag")
    (tmp_path / "bad.bag").write_text("not a bag\n")
    joblib = twopoint(
        tmp_path,
        "localize",
        "-m",
        "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2",
        f"hydra.sweep.dir={tmp_path / 'sweep_joblib'}",
        "bag=a.bag,b.bag",
        "out=${bag}_joblib",
        "estimator.progress=false",
        timeout=300,
    )
    assert joblib.returncode == 0, joblib.stderr
    rc, err, seen = _multirun(
        slurm,
        tmp_path,
        "localize",
        "-m",
        "hydra/launcher=submitit_slurm",
        f"hydra.launcher.partition={slurm_cluster.PARTITION}",
        f"hydra.sweep.dir={tmp_path / 'sweep_slurm'}",
        "bag=a.bag,b.bag,bad.bag",
        "out=${bag}_slurm",
        "estimator.progress=false",
    )
    # the bad bag fails its own job, named in one line; the exit status counts the failures
    assert rc == 1, err
    failed = [ln for ln in err.splitlines() if "bad.bag: not a ROS1 bag" in ln]
    assert len(failed) == 1 and "job 2" in failed[0], err  # the summary (the job's own in its log)
    assert "Bypassing sacct error" not in err and "Traceback" not in err, err
    for name in ("a", "b"):
        for ext in (".tum", ".bag"):
            got = (tmp_path / f"{name}.bag_slurm{ext}").read_bytes()
            assert got == (tmp_path / f"{name}.bag_joblib{ext}").read_bytes(), (name, ext)
        assert _without_timing(tmp_path / f"{name}.bag_slurm.json") == _without_timing(
            tmp_path / f"{name}.bag_joblib.json"
        )
    assert not list(tmp_path.glob("bad.bag_slurm*"))
    # three sbatch jobs, seen in squeue while they ran, each with its submitit logs
    logs = sorted((tmp_path / "sweep_slurm" / ".submitit").glob("*/*_log.out"))
    job_ids = {p.parent.name for p in logs}  # array tasks <job>_<index>
    assert len(logs) == 3 and job_ids <= seen, (logs, seen)
    err_logs = sorted((tmp_path / "sweep_slurm" / ".submitit").glob("*/*_log.err"))
    assert any("not a ROS1 bag" in p.read_text() for p in err_logs)


def test_corpus_runs_through_sbatch_equal_joblib(
    slurm: slurm_cluster.Cluster, tmp_path: Path
) -> None:
    args = [
        "seeds=[3]",
        "val_seeds=[4]",
        "scenarios=[solo]",
        "laps=0.25",
        "sim_world=ideal",
        "survey_laps=1",
    ]
    joblib = twopoint(tmp_path, "corpus", f"out={tmp_path / 'joblib'}", *args, timeout=900)
    assert joblib.returncode == 0, joblib.stderr
    # the same survey (surveying is not what is compared): the runs alone go through sbatch
    shutil.copytree(
        tmp_path / "joblib" / "paper_oval" / "survey", tmp_path / "slurm" / "paper_oval" / "survey"
    )
    rc, err, seen = _multirun(
        slurm,
        tmp_path,
        "corpus",
        f"out={tmp_path / 'slurm'}",
        *args,
        "hydra/launcher=submitit_slurm",
        f"hydra.launcher.partition={slurm_cluster.PARTITION}",
    )
    assert rc == 0, err
    root = {k: tmp_path / k / "paper_oval" for k in ("joblib", "slurm")}
    logs = sorted((root["slurm"] / ".submitit").glob("*/*_log.out"))
    assert len(logs) == 2 and {p.parent.name for p in logs} <= seen, (logs, seen)  # train and val
    for run in ("solo_s3", "solo_s4"):
        a, b = root["joblib"] / "data" / run, root["slurm"] / "data" / run
        files = sorted(
            p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.suffix in (".jpg", ".png")
        )
        assert len(files) > 100
        for f in files:
            assert (a / f).read_bytes() == (b / f).read_bytes(), f
        boxes = [json.loads((d / "boxes.json").read_text()) for d in (a, b)]
        for key in ("images", "annotations", "categories"):  # "info" names the run's own path
            assert boxes[0][key] == boxes[1][key], key
        ma, mb = (json.loads((d / "manifest.json").read_text()) for d in (a, b))
        assert ma["counts"] == mb["counts"] and ma["split"] == mb["split"]
