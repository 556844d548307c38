"""``twopoint train`` stopped by SIGTERM saves a resumable checkpoint, says so in one line and
exits 143 (no train_summary.json: ``train && export`` stops); resuming from it ends at max_steps."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import torch
from cli_helpers import LANECOST_TINY

TINY = [*LANECOST_TINY, "data.eval_batch_size=8"]


def test_sigterm_saves_a_checkpoint_and_exits_143(lanecost_runs: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = [
        f"data.dirs=[{lanecost_runs}]",
        "trainer.max_steps=120",
        "trainer.val_check_interval=10",
    ]
    proc = subprocess.Popen(
        [sys.executable, "-m", "twopoint.cli", "train", *args, f"out={out}", *TINY],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    t0 = time.monotonic()
    while not (out / "checkpoints" / "last.ckpt").exists():  # step 10 reached: mid-run
        assert proc.poll() is None and time.monotonic() - t0 < 300, proc.communicate()
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    lines = [ln for ln in err.splitlines() if ln.startswith("twopoint train:")]
    assert len(lines) == 1 and "stopped by SIGTERM at step" in lines[0], err
    assert "Traceback" not in err
    ckpt = out / "checkpoints" / "last.ckpt"
    assert f"ckpt_path={ckpt}" in lines[0]
    assert not (out / "train_summary.json").exists()
    step = torch.load(ckpt, map_location="cpu", weights_only=True)["global_step"]
    assert 10 <= step < 120 and f"step {step};" in lines[0]
    again = subprocess.run(
        [sys.executable, "-m", "twopoint.cli", "train", *args, f"out={tmp_path / 'resumed'}"]
        + [f"ckpt_path={ckpt}", *TINY],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert again.returncode == 0, again.stderr
    summary = json.loads((tmp_path / "resumed" / "train_summary.json").read_text())
    assert summary["global_step"] == 120


def test_sigterm_to_a_local_ddp_parent_stops_both_ranks_at_one_step(
    lanecost_runs: Path, tmp_path: Path
) -> None:
    """A 2-process gloo run (``trainer=ddp``): SIGTERM to the parent alone reaches the rank it
    started, both stop at the same step, and the checkpoint is that step's."""
    out = tmp_path / "ddp"
    proc = subprocess.Popen(
        [sys.executable, "-m", "twopoint.cli", "train", f"data.dirs=[{lanecost_runs}]"]
        + [f"out={out}", "trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2"]
        + ["trainer.max_steps=200", "trainer.val_check_interval=10", *TINY],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    t0 = time.monotonic()
    while not (out / "checkpoints" / "last.ckpt").exists():
        assert proc.poll() is None and time.monotonic() - t0 < 300, proc.communicate()
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "Traceback" not in err and "EnforceNotMet" not in err  # gloo: a collective mismatch
    (line,) = [ln for ln in err.splitlines() if ln.startswith("twopoint train:")]
    step = torch.load(out / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert f"stopped by SIGTERM at step {step['global_step']};" in line
    assert f"SIGTERM at step {step['global_step']}: stopping" in err
    assert not (out / "train_summary.json").exists()
