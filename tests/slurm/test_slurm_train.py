"""Training through a real SLURM: ``trainer=slurm_cpu`` submits a 2-task DDP job (gloo) whose
losses and step count equal a local 2-process run's, and a 2-task job sent SIGUSR1 mid-run
checkpoints, is requeued, resumes and ends at the same step count."""

from __future__ import annotations

import csv
import importlib.util
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import slurm_cluster
import torch
from cli_helpers import LANECOST_TINY, twopoint

TINY = [*LANECOST_TINY, "data.eval_batch_size=3", "trainer.log_every_n_steps=1"]


def _write_run():
    """tests/models/conftest.py's ``write_run`` (a synthetic lane run), loaded by path."""
    path = Path(__file__).parents[1] / "models" / "conftest.py"
    spec = importlib.util.spec_from_file_location("lane_runs", path)
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.write_run


@pytest.fixture(scope="module")
def lane_runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("slurm_lane_runs")
    write_run = _write_run()
    write_run(root / "run_train", 12, 1, "train")
    write_run(root / "run_val", 7, 2, "val")
    return root


def _losses(out: Path) -> list[tuple[int, float]]:
    with open(out / "csv" / "metrics.csv") as f:
        return [(int(r["step"]), float(r["train/l1"])) for r in csv.DictReader(f) if r["train/l1"]]


def test_ddp_job_through_sbatch_equals_local_gloo_run(
    slurm: slurm_cluster.Cluster, lane_runs: Path, tmp_path: Path
) -> None:
    steps = ["trainer.max_steps=6", "trainer.val_check_interval=6"]
    local = twopoint(
        tmp_path,
        "train",
        f"data.dirs=[{lane_runs}]",
        f"out={tmp_path / 'local'}",
        "trainer=ddp",
        "trainer.accelerator=cpu",
        "trainer.devices=2",
        *steps,
        *TINY,
        timeout=600,
    )
    assert local.returncode == 0, local.stderr
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "twopoint.cli",
            "train",
            "-m",
            "trainer=slurm_cpu",
            "trainer.devices=2",
            f"hydra.launcher.partition={slurm_cluster.PARTITION}",
            f"data.dirs=[{lane_runs}]",
            f"out={tmp_path / 'slurm'}",
            *steps,
            *TINY,
        ],
        env=slurm.env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    got = json.loads((tmp_path / "slurm" / "0" / "train_summary.json").read_text())
    want = json.loads((tmp_path / "local" / "train_summary.json").read_text())
    assert got["world_size"] == 2 and got["global_step"] == want["global_step"] == 6
    assert _losses(tmp_path / "slurm" / "0") == _losses(tmp_path / "local")
    assert got["metrics"] == want["metrics"]
    (job,) = [p for p in (tmp_path / "slurm" / ".submitit").iterdir() if p.is_dir()]
    logs = sorted(p.name for p in job.glob("*_log.err"))
    assert logs == [f"{job.name}_0_log.err", f"{job.name}_1_log.err"]  # one per task
    assert not any("sync_dist=True" in (job / n).read_text() for n in logs)


def step_of(log: str) -> int:
    """The step the requeue signal was handled at, from rank 0's log."""
    (m,) = re.findall(r"SIGUSR1 at step (\d+):", log)
    return int(m)


def _not_requeued(slurm: slurm_cluster.Cluster, out: Path, job: str, seen: list[str]) -> str:
    """Why the job was not requeued, as far as its states, its log and slurmctld's log tell."""
    log = out / ".submitit" / job / f"{job}_0_log.err"
    tail = log.read_text().splitlines()[-15:] if log.exists() else [f"{log} missing"]
    ctld = (slurm.root / "slurmctld.log").read_text(errors="replace").splitlines()
    about = [ln for ln in ctld if f"JobId={job}" in ln or "equeue" in ln][-10:]
    return "\n".join(
        ["the job was not requeued; squeue states seen: " + " -> ".join(seen)]
        + ["job log: " + ln for ln in tail]
        + ["slurmctld: " + ln for ln in about]
    )


def test_sigusr1_checkpoints_requeues_and_resumes(
    slurm: slurm_cluster.Cluster, lane_runs: Path, tmp_path: Path
) -> None:
    out = tmp_path / "rq"
    launcher = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "twopoint.cli",
            "train",
            "-m",
            "trainer=slurm_cpu",
            "trainer.devices=2",
            f"hydra.launcher.partition={slurm_cluster.PARTITION}",
            f"data.dirs=[{lane_runs}]",
            f"out={out}",
            "trainer.max_steps=120",
            "trainer.val_check_interval=10",
            *TINY,
        ],
        env=slurm.env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        t0 = time.monotonic()
        while not (out / "0" / "checkpoints" / "last.ckpt").exists():  # step 10 reached
            assert launcher.poll() is None and time.monotonic() - t0 < 300
            time.sleep(0.1)
        (job,) = slurm.run("squeue", "--noheader", "--format=%i").split()
        slurm.run("scancel", "--signal=USR1", job)  # what a preempting scheduler sends
        t0, seen = time.monotonic(), []
        while "PENDING" not in (state := slurm.run("squeue", "-h", "-o", "%T", "-j", job)):
            seen += [state.strip()] if not seen or seen[-1] != state.strip() else []
            assert time.monotonic() - t0 < 120, _not_requeued(slurm, out, job, seen)
            time.sleep(0.2)
        # a requeued job waits out SLURM's requeue delay (2 minutes): let it start now
        slurm.run("scontrol", "update", f"JobId={job}", "StartTime=now")
        _, err = launcher.communicate(timeout=600)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert launcher.returncode == 0, err
    assert (out / "0" / "hpc_ckpt_1.ckpt").is_file()  # Lightning's preemption checkpoint
    summary = json.loads((out / "0" / "train_summary.json").read_text())
    assert summary["global_step"] == 120 and summary["world_size"] == 2
    log = (out / ".submitit" / job / f"{job}_0_log.err").read_text()
    step = step_of(log)
    assert f"SIGUSR1 at step {step}: saved {out / '0' / 'hpc_ckpt_1.ckpt'}" in log
    assert f"Requeued SLURM job {job}" in log
    hpc = torch.load(out / "0" / "hpc_ckpt_1.ckpt", map_location="cpu", weights_only=True)
    assert hpc["global_step"] == step
    assert "Restored all states from the checkpoint" in log and "hpc_ckpt_1.ckpt" in log
    assert "stopped by SIGTERM at step" in log  # the requeue's SIGTERM checkpointed too
