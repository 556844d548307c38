"""Running ``twopoint <command>`` as a user would, from the harness's multi-stage jobs.

The demo, the sensitivity study and the field benchmark drive the public commands in
subprocesses, so what they measure is what a user runs; each command's output goes to a log.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from twopoint.errors import TwopointError

_HYDRA_HINT = "Set the environment variable HYDRA_FULL_ERROR"


def run_logged(args: Sequence[str], log: Path) -> subprocess.CompletedProcess[str]:
    """``twopoint <args>``; the command line, its stdout and then its stderr are appended to ``log``."""
    cmd = [sys.executable, "-m", "twopoint.cli", *args]
    with log.open("a") as fh:
        fh.write(f"$ twopoint {' '.join(args)}\n")
        fh.flush()
        r = subprocess.run(cmd, stdout=fh, stderr=subprocess.PIPE, text=True)
        fh.write(r.stderr)
    return r


def run_or_raise(args: Sequence[str], log: Path) -> None:
    """:func:`run_logged`; a failed command raises TwopointError with its last stderr line."""
    r = run_logged(args, log)
    if r.returncode != 0:
        lines = [
            ln for ln in r.stderr.strip().splitlines() if ln and not ln.startswith(_HYDRA_HINT)
        ]
        last = (lines or [f"exit {r.returncode}"])[-1]
        raise TwopointError(f"twopoint {args[0]} failed: {last}")
