"""Fault injection for the CLI tests: a full disk, a signal at a chosen moment, a second job.

``full_disk(...)`` runs a command with its output on a small tmpfs (a private mount namespace,
``unshare -rm``), lists what the failure left there, then grows the tmpfs and runs the command
again. Where no mount namespace can be made, the same is done with ``RLIMIT_FSIZE`` (every write
past the limit fails with EFBIG, as a full disk fails with ENOSPC).
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

CLI = [sys.executable, "-m", "twopoint.cli"]


@dataclass
class Run:
    """One finished command: exit status and stderr's non-empty lines."""

    rc: int
    lines: list[str]


@dataclass
class FullDisk:
    """A command on a full disk, then again with room: what each left under the output folder."""

    first: Run
    left: list[str]  # files under the folder after the failure (relative)
    second: Run
    files: dict[str, str]  # sha256 of every file after the rerun


def _lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


def tree(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` (relative names)."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _mount_works() -> bool:
    if shutil.which("unshare") is None:
        return False
    probe = "d=$(mktemp -d) && mount -t tmpfs -o size=64k tmpfs $d && umount $d && rmdir $d"
    res = subprocess.run(["unshare", "-rm", "sh", "-c", probe], capture_output=True, timeout=30)
    return res.returncode == 0


_CHILD = r"""
import json, subprocess, sys, hashlib, pathlib
spec = json.loads(sys.argv[1])
d = pathlib.Path(spec["dir"])
subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={spec['small']}", "tmpfs", str(d)], check=True)
def run():
    r = subprocess.run(spec["cmd"], capture_output=True, text=True, cwd=spec["cwd"])
    return [r.returncode, r.stderr]
def listing():
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}
first = run()
left = listing()
subprocess.run(["mount", "-o", f"remount,size={spec['big']}", str(d)], check=True)
second = run()
print(json.dumps({"first": first, "left": sorted(left), "second": second, "files": listing()}))
"""


def full_disk(cmd: list[str], folder: Path, small: int, big: int = 256 << 20) -> FullDisk:
    """Run ``twopoint <cmd>`` (its outputs under ``folder``) with ``small`` bytes free, then with
    ``big``; the command line is run in ``folder``'s parent."""
    folder.mkdir(parents=True, exist_ok=True)
    argv = [*CLI, *cmd]
    if _mount_works():
        spec = {
            "dir": str(folder),
            "small": small,
            "big": big,
            "cmd": argv,
            "cwd": str(folder.parent),
        }
        res = subprocess.run(
            ["unshare", "-rm", sys.executable, "-c", _CHILD, json.dumps(spec)],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert res.returncode == 0, res.stderr[-3000:]
        got = json.loads(res.stdout.strip().splitlines()[-1])
        return FullDisk(
            Run(got["first"][0], _lines(got["first"][1])),
            got["left"],
            Run(got["second"][0], _lines(got["second"][1])),
            got["files"],
        )

    def limit() -> None:  # a file-size limit stands in for the full disk
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (small, small))

    r1 = subprocess.run(argv, capture_output=True, text=True, cwd=folder.parent, preexec_fn=limit)
    left = sorted(tree(folder))
    r2 = subprocess.run(argv, capture_output=True, text=True, cwd=folder.parent)
    return FullDisk(
        Run(r1.returncode, _lines(r1.stderr)),
        left,
        Run(r2.returncode, _lines(r2.stderr)),
        tree(folder),
    )


def start(cmd: list[str], cwd: Path) -> subprocess.Popen[str]:
    """``twopoint <cmd>`` started in the background."""
    return subprocess.Popen(
        [*CLI, *cmd], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def finish(p: subprocess.Popen[str], timeout: float = 600) -> Run:
    """Wait for ``p``; its exit status and stderr lines."""
    _, err = p.communicate(timeout=timeout)
    return Run(p.returncode, _lines(err))


def wait_for(path: Path, p: subprocess.Popen[str], timeout: float = 300) -> None:
    """Wait until ``path`` exists (the job took its lock) while ``p`` runs."""
    t0 = time.monotonic()
    while not path.exists():
        assert p.poll() is None, p.communicate()[1][-3000:]
        assert time.monotonic() - t0 < timeout, f"{path} never appeared"
        time.sleep(0.02)


def signal_after(
    cmd: list[str], cwd: Path, signum: int, delay_s: float, started: Path | None = None
) -> Run:
    """``twopoint <cmd>`` sent ``signum`` ``delay_s`` after it started (after ``started``
    appeared, if given: the job's lock, so the signal lands in its work), unless it finished."""
    p = start(cmd, cwd)
    if started is not None:
        t0 = time.monotonic()
        while not started.exists() and p.poll() is None and time.monotonic() - t0 < 300:
            time.sleep(0.01)
    try:
        p.wait(timeout=delay_s)
    except subprocess.TimeoutExpired:
        p.send_signal(signum)
    return finish(p)


def lock_file(out: Path) -> Path:
    """The lock ``twopoint.outputs`` keeps beside ``out``."""
    out = Path(os.path.abspath(out))
    return out.with_name(f".{out.name}.lock")


def stray(root: Path) -> list[str]:
    """Names under ``root`` that a finished or cleanly failed job must not leave."""
    return sorted(
        str(p.relative_to(root))
        for p in root.rglob("*")
        if p.name.endswith((".partial", ".lock", ".old")) or ".partial" in p.name
    )
