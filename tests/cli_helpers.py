"""Helpers of the CLI tests: run ``twopoint`` as a user would and read its one error line."""

from __future__ import annotations

import atexit
import multiprocessing
import os
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

import pytest

# The smallest lane-cost training a test can run: a 4-channel, depth-3 net on one thread, without
# the sanity check, progress bar or model summary (tests add their steps and batch sizes).
LANECOST_TINY = [
    "model.net.channels=4",
    "model.net.depth=3",
    "data.batch_size=4",
    "threads=1",
    "trainer.num_sanity_val_steps=0",
    "+trainer.enable_progress_bar=false",
    "+trainer.enable_model_summary=false",
    "~callbacks.progress_bar",
]

# What every `twopoint` command imports before it reads its first argument: torch and Lightning
# alone take 7-8 s per process on the 2-core machine, about a third of the suite's time when each
# of its ~150 commands paid for them (benchmarks/suite_durations.py, BENCHMARKS.md). A forkserver
# imports them once per worker; each command is a fresh fork of it that runs ``twopoint.cli``'s
# ``main`` with the test's argv, cwd and environment, its own fds 1 and 2 (C libraries' output
# included), and exits with main's status (a signal's -N, as subprocess reports it). Only
# libraries that start no threads and read no per-run environment at import are preloaded (not
# gtsam, whose TBB pool does not survive a fork, nor twopoint's own modules).
# TWOPOINT_TEST_FRESH_PROCESS=1 runs every command as a new interpreter instead.
PRELOAD = ["torch", "torchvision", "lightning", "onnx", "scipy.signal", "matplotlib", "hydra"]
_context: Any = None


def _forkserver() -> Any:
    global _context
    if _context is None:
        _context = multiprocessing.get_context("forkserver")
        _context.set_forkserver_preload(PRELOAD)
    return _context


def _run_cli(args: list[str], cwd: str, env: dict[str, str], out: str, err: str) -> None:
    """The forked child: ``python -m twopoint.cli <args>`` in all but the interpreter's start."""
    os.environ.clear()
    os.environ.update(env)
    os.chdir(cwd)
    for fd, path in ((1, out), (2, err)):
        f = os.open(path, os.O_WRONLY | os.O_TRUNC)
        os.dup2(f, fd)
        os.close(f)
    import twopoint.cli as cli

    # as under -m: Lightning's DDP launcher re-runs ``python -m <__main__.__spec__.name>``
    sys.modules["__main__"] = cli
    sys.argv = [cli.__file__, *args]
    try:
        cli.main()
    finally:
        # multiprocessing ends its children with os._exit: end as the interpreter would, the
        # non-daemon threads first (their exit hooks stop executors' workers: joblib's loky
        # pool), then atexit (multiprocessing's own joins the worker processes)
        threading._shutdown()  # type: ignore[attr-defined]
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()


def _forked(
    cmd: list[str], args: list[str], cwd: Path | None, timeout: float
) -> subprocess.CompletedProcess[str]:
    """``cmd`` (what a new interpreter would run) as a fork of the preloaded forkserver."""
    with tempfile.TemporaryDirectory(prefix="twopoint_cli_") as d:
        out, err = os.path.join(d, "stdout"), os.path.join(d, "stderr")
        for path in (out, err):
            Path(path).touch()
        where = str(cwd) if cwd is not None else os.getcwd()
        proc = _forkserver().Process(
            target=_run_cli, args=(args, where, dict(os.environ), out, err)
        )
        proc.start()
        proc.join(timeout)
        timed_out = proc.exitcode is None
        if timed_out:
            proc.kill()
            proc.join()
        stdout, stderr = (Path(p).read_text(errors="replace") for p in (out, err))
    if timed_out:
        raise subprocess.TimeoutExpired(cmd, timeout, stdout, stderr)
    return subprocess.CompletedProcess(cmd, int(proc.exitcode), stdout, stderr)


def twopoint(
    cwd: Path | None, *args: str, timeout: float = 120
) -> subprocess.CompletedProcess[str]:
    """Run ``twopoint <args>`` as a user would, in ``cwd`` (None: here), capturing its output
    (a fork of the preloaded interpreter above, or a new one)."""
    cmd = [sys.executable, "-m", "twopoint.cli", *args]
    if os.environ.get("TWOPOINT_TEST_FRESH_PROCESS") == "1":
        return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=timeout)
    return _forked(cmd, list(args), cwd, timeout)


def error_line(res: subprocess.CompletedProcess[str], command: str) -> str:
    """The single stderr line of a failed command, checked for the error format and exit code 2."""
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(f"twopoint {command}: error: "), lines[0]
    return lines[0]


def files_under(root: Path) -> list[Path]:
    """Every file under ``root`` (empty if it does not exist)."""
    return sorted(p for p in root.rglob("*") if p.is_file()) if root.exists() else []


def make_good_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real 5 s simulated bag without camera."""
    out = tmp_path_factory.mktemp("good")
    res = twopoint(
        out,
        "simulate",
        "scenario=solo",
        "duration_s=5",
        "seed=0",
        "camera.enabled=false",
        "progress=false",
        f"out={out}",
    )
    assert res.returncode == 0, res.stderr
    (bag,) = out.glob("*.bag")
    return bag
