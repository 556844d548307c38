"""Job states for Hydra's submitit launcher on a cluster without an accounting database.

submitit polls ``sacct`` for the state of the jobs it submitted. Where the cluster keeps no
accounting (``AccountingStorageType=accounting_storage/none``: small clusters, a workstation's
one-node SLURM) every poll fails, and submitit prints sacct's error and a warning ("Bypassing sacct
error ..., status may be inaccurate") each time while it falls back to its result files.
:func:`use_squeue_without_accounting` replaces the watcher of submitit's SLURM jobs with one that
asks ``sacct`` once and, if the cluster has no accounting, reads the states from ``squeue``
instead (the controller's own view: PENDING, RUNNING, COMPLETED, FAILED, ... while it remembers
the job, ``MinJobAge``; after that submitit's result file says how it ended). The states are real,
not silenced guesses; on a cluster with accounting nothing changes.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from typing import Any

_HEADER = "JobID|State|NodeList"


def accounting_available() -> bool:
    """Whether ``sacct`` answers on this cluster (False where accounting storage is disabled)."""
    if shutil.which("sacct") is None:
        return False
    res = subprocess.run(
        ["sacct", "--noheader", "-X", "-j", "1", "-o", "JobID"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    return res.returncode == 0


def use_squeue_without_accounting() -> None:
    """Make submitit's SLURM jobs read their states from squeue where sacct cannot answer
    (module docstring). Idempotent; a no-op where submitit is not installed."""
    try:
        from submitit.slurm import slurm
    except ImportError:
        return
    if isinstance(slurm.SlurmJob.watcher, _Watcher):
        return

    class Watcher(slurm.SlurmInfoWatcher, _Watcher):
        """sacct where the cluster has accounting, squeue where it has none."""

        use_squeue: bool | None = None

        def _make_command(self) -> list[str] | None:
            command = super()._make_command()
            if command is None:
                return None
            if self.use_squeue is None:
                self.use_squeue = not accounting_available()
                if self.use_squeue:
                    print(
                        "note: this SLURM cluster keeps no accounting (sacct): job states from squeue",
                        file=sys.stderr,
                    )
            if not self.use_squeue:
                return command
            return ["squeue", "--noheader", "--states=all", "--format=%i|%T|%N"]

        def read_info(self, string: bytes | str) -> dict[str, dict[str, str]]:
            if self.use_squeue:
                text = string.decode() if isinstance(string, bytes) else string
                string = f"{_HEADER}\n{text}"
            info: dict[str, dict[str, Any]] = super().read_info(string)
            return info

    slurm.SlurmJob.watcher = Watcher(delay_s=slurm.SlurmJob.watcher._delay_s)


class _Watcher:
    """Marks the installed watcher (so a second call leaves it)."""
