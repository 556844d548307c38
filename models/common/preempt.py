"""Training that ends on a signal without losing its work.

SIGTERM (``kill``, ``scancel``, a SLURM time limit, a requeue): Lightning notes it and raises
``SIGTERMException`` at the next step boundary on every rank; :class:`CheckpointOnSigterm` then
saves a resumable checkpoint (model, optimizer, loops, step count) before the trainer tears
down, and :func:`twopoint.models.common.run.train` raises :class:`TrainingInterrupted`, which the
command reports in one line and exit status 143 (128 + SIGTERM): no ``train_summary.json`` is
written, so ``train && export`` stops.

SLURM preemption (``SIGUSR1``, e.g. ``#SBATCH --signal=USR1@90`` or ``scancel -s USR1``) is
Lightning's own: on a SLURM cluster (``SLURMEnvironment(auto_requeue=True)``, detected) the signal
saves ``<default_root_dir>/hpc_ckpt_<n>.ckpt`` and runs ``scontrol requeue``; the requeued job
starts again and Lightning resumes from the newest ``hpc_ckpt`` (``ckpt_path`` unset), so it ends
at the same ``max_steps``.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import lightning as L
from lightning.pytorch.utilities.exceptions import SIGTERMException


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


@contextlib.contextmanager
def deferred_sigterm() -> Iterator[None]:
    """While fitting, SIGTERM only sets Lightning's flag (its handler is installed by ``fit``
    and chains the one found here): a handler that raises at once (the command's) would stop a
    step half-done. The previous handler comes back afterwards."""
    previous: Any = signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGTERM, lambda signum, frame: None)
    except ValueError:  # not the main thread: leave the handlers alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
