"""The SLURM requeue signal, arriving at the worst moment, does not hang ``twopoint train``.

A signal runs its handler wherever the main thread is. Lightning's SLURM handler flushed the
loggers inside the handler, and TensorBoard's writer takes a non-reentrant lock for every write:
a signal landing while the writer held it deadlocked the job (a CI run's requeue test, once). The
run here is made to look like a one-task SLURM job (Lightning reads the environment) and its
SIGUSR1 is raised from inside TensorBoard's write, under that lock. The run must end at its
``max_steps`` with an ``hpc_ckpt`` saved at the step after the signal; ``scontrol requeue`` has
no cluster here, so the requeue itself fails with a warning (tests/slurm requeues for real).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import torch
from cli_helpers import LANECOST_TINY

TINY = [*LANECOST_TINY, "data.eval_batch_size=8", "trainer.log_every_n_steps=1"]

# Runs twopoint.cli with SIGUSR1 raised once, on the WRITE_CALL-th check TensorBoard's writer
# makes of its worker while holding its lock (two checks per logged value).
DRIVER = """
import runpy, signal, sys
from tensorboard.summary.writer import event_file_writer as efw
calls, check, at = [0], efw._AsyncWriter._check_worker_status, int(sys.argv[1])
def check_and_signal(self):
    calls[0] += 1
    if calls[0] == at:
        signal.raise_signal(signal.SIGUSR1)  # the handler runs here, under the writer's lock
    check(self)
efw._AsyncWriter._check_worker_status = check_and_signal
sys.argv = ["twopoint", *sys.argv[2:]]
runpy.run_module("twopoint.cli", run_name="__main__")
"""


def test_requeue_signal_under_tensorboards_lock_saves_and_goes_on(
    lanecost_runs: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    (tmp_path / "empty-slurm.conf").write_text("")  # scontrol refuses it at once
    env = {
        **os.environ,
        "SLURM_NTASKS": "1",
        "SLURM_JOB_ID": "4242",
        "SLURM_JOB_NAME": "requeue-test",
        "SLURM_PROCID": "0",
        "SLURM_LOCALID": "0",
        "SLURM_NODEID": "0",
        "SLURM_CONF": str(tmp_path / "empty-slurm.conf"),
    }
    cmd = [sys.executable, "-c", DRIVER, "40", "train", f"data.dirs=[{lanecost_runs}]"]
    cmd += [f"out={out}", "trainer.max_steps=30", "trainer.val_check_interval=10", *TINY]
    try:
        res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"training hung after the signal: {exc.stderr!r:.2000}") from None
    assert res.returncode == 0, res.stderr
    assert "SLURM auto-requeueing enabled" in res.stderr  # the run took itself for a SLURM job
    (hpc,) = sorted(out.glob("hpc_ckpt_*.ckpt"))
    assert hpc.name == "hpc_ckpt_1.ckpt"
    step = torch.load(hpc, map_location="cpu", weights_only=True)["global_step"]
    assert 1 <= step < 30 and f"SIGUSR1 at step {step}: saved {hpc}" in res.stderr
    assert "requeueing SLURM job 4242 failed" in res.stderr
    assert json.loads((out / "train_summary.json").read_text())["global_step"] == 30
