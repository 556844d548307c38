"""Training that ends on a signal without losing its work.

Both signals are acted on by :class:`SignalsAtStepBoundary`: its handlers only set a flag, and at
each training step boundary the flags are reduced over the ranks (any rank), so every rank acts
at the same step.

SIGTERM (``kill``, ``scancel``, a SLURM time limit, a requeue): Lightning's loop raises
``SIGTERMException`` on every rank at the end of that step; :class:`CheckpointOnSigterm` then saves
a resumable checkpoint (model, optimizer, loops, step count) before the trainer tears down, and
:func:`twopoint.models.common.run.train` raises :class:`TrainingInterrupted`, which the command
reports in one line and exit status 143 (128 + SIGTERM): no ``train_summary.json`` is written, so
``train && export`` stops.

SLURM preemption (``SIGUSR1``, e.g. ``#SBATCH --signal=USR1@90`` or ``scancel -s USR1``), on a
SLURM cluster (``SLURMEnvironment(auto_requeue=True)``, detected): ``<default_root_dir>/
hpc_ckpt_<n>.ckpt`` is saved and ``scontrol requeue`` run; SLURM then stops the job with SIGTERM
(above), and the requeued job resumes from the newest ``hpc_ckpt`` (Lightning's, ``ckpt_path``
unset), so it ends at the same ``max_steps``.

Why not Lightning's own handlers: they do their work inside the handler, which runs wherever the
main thread was. The SLURM one flushes the loggers there, and TensorBoard's writer takes a
non-reentrant lock for every logged value, so a signal landing under that lock deadlocked the
job; the SIGTERM one broadcasts from rank 0 there, which meets another rank's gradient
all-reduce ("collective mismatch") and aborts it. The handlers here replace them for the fit.
A signal during validation is acted on at the first training step after it; one after the last
step is not acted on (the run ends anyway).
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.fabric.plugins.environments import SLURMEnvironment
from lightning.pytorch.utilities.exceptions import SIGTERMException
from lightning.pytorch.utilities.rank_zero import rank_zero_info, rank_zero_warn


class TrainingInterrupted(Exception):
    """Training stopped by SIGTERM; ``checkpoint`` resumes it (``ckpt_path=<checkpoint>``)."""

    def __init__(self, step: int, checkpoint: Path | None, rank: int = 0) -> None:
        self.step, self.checkpoint, self.rank = step, checkpoint, rank
        where = (
            f"saved {checkpoint} (resume with ckpt_path={checkpoint})"
            if checkpoint
            else "no checkpoint saved"
        )
        super().__init__(f"stopped by SIGTERM at step {step}; {where}")


class CheckpointOnSigterm(L.Callback):
    """Save ``path`` when the fit ends on SIGTERM (Lightning's ``SIGTERMException``)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.saved: Path | None = None

    def on_exception(
        self, trainer: L.Trainer, pl_module: L.LightningModule, exception: BaseException
    ) -> None:
        if isinstance(exception, SIGTERMException):
            trainer.save_checkpoint(self.path)  # every rank takes part; rank 0 writes
            self.saved = self.path


HPC_PREFIX = "hpc_ckpt_"  # Lightning resumes a SLURM job from the highest hpc_ckpt_<n>.ckpt


def next_hpc_path(folder: Path) -> Path:
    """``folder/hpc_ckpt_<n+1>.ckpt``, n the highest number there (0 for none)."""
    numbers = [
        int(m.group(1))
        for f in (folder.iterdir() if folder.is_dir() else ())
        if (m := re.fullmatch(rf"{HPC_PREFIX}(\d+)\.ckpt", f.name))
    ]
    return folder / f"{HPC_PREFIX}{max(numbers, default=0) + 1}.ckpt"


def slurm_job_id() -> str:
    """The job's id for ``scontrol``: ``<array job>_<task>`` in an array, else ``SLURM_JOB_ID``."""
    array = os.environ.get("SLURM_ARRAY_JOB_ID")
    if array is not None:
        return f"{array}_{os.environ['SLURM_ARRAY_TASK_ID']}"
    return os.environ["SLURM_JOB_ID"]


class SignalsAtStepBoundary(L.Callback):
    """SIGTERM and, on a SLURM cluster with ``auto_requeue``, its requeue signal (SIGUSR1 unless
    the environment says otherwise), acted on at the training step boundary after them: SIGTERM
    sets Lightning's own flag (its loop then raises ``SIGTERMException`` as the step ends); the
    requeue signal saves ``hpc_ckpt_<n>.ckpt`` and requeues.

    :meth:`armed` installs the flag-setting handlers around ``fit``; Lightning, finding one for
    the requeue signal, leaves it alone, but always installs its own SIGTERM handler, so
    ``on_train_start`` puts this one back over it (Lightning's teardown restores the handlers it
    found, these)."""

    def __init__(self) -> None:
        self.term = False
        self.requeue = False
        self.requeue_signum: int | None = None  # while armed on a SLURM cluster
        self._trainer: L.Trainer | None = None  # while armed

    @contextlib.contextmanager
    def armed(self, trainer: L.Trainer) -> Iterator[None]:
        """The flag-setting handlers while in the block (none off the main thread)."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        handlers: dict[int, Any] = {signal.SIGTERM: self._on_term}
        env = trainer._accelerator_connector.cluster_environment  # the one Lightning consults
        if isinstance(env, SLURMEnvironment) and env.auto_requeue and env.requeue_signal:
            self.requeue_signum = int(env.requeue_signal)
            handlers[self.requeue_signum] = self._on_requeue
        previous = {signum: signal.getsignal(signum) for signum in handlers}
        self._trainer = trainer
        try:
            for signum, handler in handlers.items():
                signal.signal(signum, handler)
            yield
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)
            self._trainer, self.requeue_signum = None, None

    # The handlers: flags only (the interrupted code may hold any lock or be mid-collective).
    def _on_term(self, signum: int, frame: Any) -> None:
        first, self.term = not self.term, True
        launcher = self._trainer.strategy.launcher if self._trainer is not None else None
        if first and launcher is not None:
            launcher.kill(signum)  # a local DDP run's parent passes it to the ranks it started

    def _on_requeue(self, signum: int, frame: Any) -> None:
        self.requeue = True

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self._trainer is trainer:
            signal.signal(signal.SIGTERM, self._on_term)

    def on_train_batch_end(
        self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any, idx: int
    ) -> None:
        if self._trainer is not trainer:
            return
        term, requeue = self.term, self.requeue
        if trainer.world_size > 1:  # every rank decides alike: any rank's signal counts
            flags = torch.tensor([int(term), int(requeue)], device=trainer.strategy.root_device)
            term, requeue = (bool(f) for f in trainer.strategy.reduce(flags, reduce_op="sum"))
        if requeue:
            self.requeue = False
            self._save_and_requeue(trainer)
        if term:  # Lightning's flag: its loop raises SIGTERMException where the step has ended
            self.term = False  # (after this step's validation and scheduler update, every rank)
            rank_zero_info(f"SIGTERM at step {trainer.global_step}: stopping")
            trainer._signal_connector.received_sigterm = True

    def _save_and_requeue(self, trainer: L.Trainer) -> None:
        assert self.requeue_signum is not None
        for logger in trainer.loggers:
            logger.save()
        path = next_hpc_path(Path(trainer.default_root_dir))
        trainer.save_checkpoint(path)  # every rank takes part; rank 0 writes
        name = signal.Signals(self.requeue_signum).name
        rank_zero_info(f"{name} at step {trainer.global_step}: saved {path}")
        if trainer.is_global_zero:
            _requeue(slurm_job_id())


def _requeue(job: str) -> None:
    """``scontrol requeue <job>``; a failure is a warning (the run goes on to its end)."""
    try:
        res = subprocess.run(
            ["scontrol", "requeue", job], capture_output=True, text=True, timeout=120
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        rank_zero_warn(f"requeueing SLURM job {job} failed: {exc}")
        return
    if res.returncode == 0:
        rank_zero_info(f"Requeued SLURM job {job}")
    else:
        why = res.stderr.strip().splitlines()
        rank_zero_warn(
            f"requeueing SLURM job {job} failed (scontrol rc={res.returncode}): "
            f"{why[-1] if why else ''}"
        )
